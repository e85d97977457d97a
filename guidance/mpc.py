"""The docking OCP: multiple-shooting MPC on the crawler model, built once as a CasADi ``nlpsol``.

Stage k = 0..N-1 holds the state ``X_k = (x, y, yaw, uL_prev, uR_prev)`` (world pose m, m, rad,
and the track speeds m/s applied during the previous step, so rate limits are stage-wise) and the
control ``U_k = (uL, uR, s)``: the left/right track speed commands (m/s) and the corridor slack
``s >= 0`` (m). The terminal stage holds ``X_N``. Decision variables are ordered stage by stage
``[X_0, U_0, X_1, U_1, ..., X_N]`` and each stage's constraints start with its dynamics
``X_{k+1} - F(X_k, U_k) = 0`` followed by its path constraints, which is the layout fatrop's
structure detection needs.

Constraints (k = 0..N-1): ``X_0 = x_init``; ``|uL|, |uR| <= speed_max``; rate limits
``|U_k - X_k[3:5]| <= accel_max * dt``; the corridor, for each footprint corner c of ``X_k``:
``gate_k * (|x_c| - w(y_c)) <= s_k`` with ``w(y) = rail + a max(0, y - y_edge)
+ b max(0, y - y_mouth)`` (the corridor's widening, then a steep opening beyond the mouth, so
corners outside the corridor's span are effectively free); ``gate_k`` (0 or 1, a parameter) turns
the corridor on when the reference is in it. Slacks make every problem feasible; they are
penalised linearly and quadratically.

Cost: per stage k >= 1 and, weighted by ``terminal_factor``, at N: lateral and longitudinal error
to the stage's reference point in the reference's own axes (lateral weight >> longitudinal: a
tracked vehicle cannot move sideways, so lateral error must be corrected early through heading),
heading error ``2 (1 - cos(yaw - yaw_ref))``; per stage k: track-speed deviation from the
reference feed-forward, track-speed change (smoothness) and the slack.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from guidance.frame import FrameGeometry
from guidance.kinematics import TrackLimits, TrackParams, forward_axis, starboard_axis, step_pose

NX = 5  # x, y, yaw, uL_prev, uR_prev
NU = 3  # uL, uR, slack
NR = 6  # reference per stage: x, y, yaw, uL_ref, uR_ref, corridor gate
SOLVERS = ("fatrop", "ipopt", "sqpmethod", "rti")


@dataclass(frozen=True)
class MpcWeights:
    """Cost weights (dimensionless multipliers of m^2, rad-like and (m/s)^2 terms)."""

    lateral: float = 100.0
    longitudinal: float = 10.0
    heading: float = 40.0
    input_ref: float = 0.5
    input_rate: float = 150.0
    terminal_factor: float = 5.0
    slack_linear: float = 1.0e2
    slack_quadratic: float = 1.0e4

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"MpcWeights.{name} must be a finite value >= 0, got {value}")


@dataclass(frozen=True)
class MpcParams:
    """Horizon ``horizon_steps`` x ``dt`` s, solver name, its iteration cap and tolerance,
    integrator substeps, corridor opening slope beyond the mouth (m/m), and ``jit``: compile the
    problem's functions with the system C compiler (about 2x faster evaluation; the build then
    takes tens of seconds)."""

    horizon_steps: int = 25
    dt: float = 0.1
    solver: str = "fatrop"
    max_iter: int = 100
    tol: float = 1e-4
    substeps: int = 1
    mouth_opening_slope: float = 20.0
    weights: MpcWeights = MpcWeights()
    jit: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tol) and self.tol > 0):
            raise ValueError(f"MpcParams.tol must be a finite value > 0, got {self.tol}")
        if self.horizon_steps < 2:
            raise ValueError(f"MpcParams.horizon_steps must be >= 2, got {self.horizon_steps}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"MpcParams.dt must be a finite value > 0 s, got {self.dt}")
        if self.solver not in SOLVERS:
            raise ValueError(f"MpcParams.solver must be one of {SOLVERS}, got {self.solver!r}")
        if self.max_iter < 1:
            raise ValueError(f"MpcParams.max_iter must be >= 1, got {self.max_iter}")
        if self.substeps < 1:
            raise ValueError(f"MpcParams.substeps must be >= 1, got {self.substeps}")


@dataclass(frozen=True)
class MpcSolution:
    """One solve: ``success`` (solver converged and all numbers finite), the state trajectory
    ``states`` (N+1, 5), the controls ``controls`` (N, 3: uL, uR, slack), solver ``status`` text,
    ``iterations``, wall time ``solve_s`` (s) and process CPU time ``cpu_s`` (s)."""

    success: bool
    states: np.ndarray
    controls: np.ndarray
    status: str
    iterations: int
    solve_s: float
    cpu_s: float = 0.0


class DockingOcp:
    """Builds the NLP once; :meth:`solve` fills parameters, bounds and the warm start."""

    def __init__(self, frame: FrameGeometry, track: TrackParams, limits: TrackLimits,
                 params: MpcParams) -> None:
        import casadi as ca

        self.frame, self.track, self.limits, self.params = frame, track, limits, params
        n, dt, w = params.horizon_steps, params.dt, params.weights
        X = [ca.SX.sym(f"X{k}", NX) for k in range(n + 1)]
        U = [ca.SX.sym(f"U{k}", NU) for k in range(n)]
        x_init = ca.SX.sym("x_init", NX)
        R = [ca.SX.sym(f"R{k}", NR) for k in range(n + 1)]

        def tracking(xk, rk):
            ex, ey = xk[0] - rk[0], xk[1] - rk[1]
            tx, ty = forward_axis(rk[2])
            nx_, ny_ = starboard_axis(rk[2])
            e_lon = tx * ex + ty * ey
            e_lat = nx_ * ex + ny_ * ey
            return (w.lateral * e_lat**2 + w.longitudinal * e_lon**2
                    + w.heading * 2 * (1 - ca.cos(xk[2] - rk[2])))

        rail, y_edge, y_mouth = frame.rail_x, frame.entry_edge_y, frame.mouth_y
        flare = frame.mouth_widening / frame.corridor_length
        slope = params.mouth_opening_slope

        def half_width(yc):
            return rail + flare * ca.fmax(0, yc - y_edge) + slope * ca.fmax(0, yc - y_mouth)

        variables, g, lbg, ubg, equality = [], [], [], [], []
        cost = 0
        rate = limits.accel_max * dt

        def add(expr, lo, hi, eq):
            g.append(expr)
            lbg.extend(lo)
            ubg.extend(hi)
            equality.extend([eq] * len(lo))

        for k in range(n):
            xk, uk, rk = X[k], U[k], R[k]
            variables += [xk, uk]
            # dynamics first (fatrop), then the stage's path constraints
            nxt = step_pose(xk[0], xk[1], xk[2], uk[0], uk[1], dt, track, params.substeps)
            f = ca.vertcat(nxt[0], nxt[1], nxt[2], uk[0], uk[1])
            add(X[k + 1] - f, [0.0] * NX, [0.0] * NX, True)
            if k == 0:
                add(xk - x_init, [0.0] * NX, [0.0] * NX, True)
            add(uk[0:2] - xk[3:5], [-rate, -rate], [rate, rate], False)
            cxs, cys = frame.corners(xk[0], xk[1], xk[2])
            for cx, cy in zip(cxs, cys, strict=True):
                hw = half_width(cy)
                add(rk[5] * (cx - hw) - uk[2], [-ca.inf], [0.0], False)
                add(rk[5] * (-cx - hw) - uk[2], [-ca.inf], [0.0], False)
            if k >= 1:
                cost += tracking(xk, rk)
            cost += w.input_ref * ((uk[0] - rk[3]) ** 2 + (uk[1] - rk[4]) ** 2)
            cost += w.input_rate * ((uk[0] - xk[3]) ** 2 + (uk[1] - xk[4]) ** 2)
            cost += w.slack_linear * uk[2] + w.slack_quadratic * uk[2] ** 2
        variables.append(X[n])
        cost += w.terminal_factor * tracking(X[n], R[n])

        nlp = {"x": ca.vertcat(*variables), "p": ca.vertcat(x_init, *R), "f": cost,
               "g": ca.vertcat(*g)}
        self._lbg = np.array(lbg, dtype=float)
        self._ubg = np.array(ubg, dtype=float)
        vmax = limits.speed_max
        lbx_stage = [-np.inf, -np.inf, -np.inf, -vmax, -vmax]
        ubx_stage = [np.inf, np.inf, np.inf, vmax, vmax]
        lbx, ubx = [], []
        for _ in range(n):
            lbx += lbx_stage + [-vmax, -vmax, 0.0]
            ubx += ubx_stage + [vmax, vmax, 10.0]
        lbx += lbx_stage
        ubx += ubx_stage
        self._lbx = np.array(lbx, dtype=float)
        self._ubx = np.array(ubx, dtype=float)
        self.n_var = len(lbx)
        self._solver = ca.nlpsol("docking_mpc", *self._plugin(params, equality), nlp,
                                 self._options(params, equality))
        self._last_lam_x: np.ndarray | None = None
        self._last_lam_g: np.ndarray | None = None

    @staticmethod
    def _plugin(params: MpcParams, equality: list[bool]) -> tuple[str]:
        return ("sqpmethod",) if params.solver in ("sqpmethod", "rti") else (params.solver,)

    @staticmethod
    def _options(params: MpcParams, equality: list[bool]) -> dict:
        common: dict = {"print_time": False, "expand": True, "error_on_fail": False}
        if params.jit:
            common.update({"jit": True, "compiler": "shell",
                           "jit_options": {"flags": ["-O2"], "verbose": False}})
        if params.solver == "fatrop":
            return {**common, "structure_detection": "auto", "equality": equality,
                    "debug": False,
                    "fatrop": {"print_level": 0, "max_iter": params.max_iter, "tol": params.tol,
                               "mu_init": 1e-3}}
        if params.solver == "ipopt":
            return {**common, "ipopt": {"print_level": 0, "sb": "yes", "max_iter": params.max_iter,
                                        "tol": params.tol, "mu_init": 1e-2,
                                        "warm_start_init_point": "yes"}}
        qp = {"print_iter": False, "print_header": False, "print_info": False,
              "error_on_fail": False}
        return {**common, "qpsol": "qrqp", "qpsol_options": qp, "print_header": False,
                "print_iteration": False, "print_status": False,
                "max_iter": 1 if params.solver == "rti" else params.max_iter,
                "hessian_approximation": "exact"}

    # ----------------------------------------------------------------- layout
    def pack(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """(N+1, 5) states and (N, 3) controls into the stage-ordered decision vector."""
        n = self.params.horizon_steps
        out = np.empty(self.n_var)
        stride = NX + NU
        for k in range(n):
            out[k * stride:k * stride + NX] = states[k]
            out[k * stride + NX:(k + 1) * stride] = controls[k]
        out[n * stride:] = states[n]
        return out

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of :meth:`pack`."""
        n = self.params.horizon_steps
        stride = NX + NU
        body = w[: n * stride].reshape(n, stride)
        states = np.vstack([body[:, :NX], w[n * stride:][None, :]])
        return states, body[:, NX:].copy()

    def rollout(self, x_init: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """States (N+1, 5) from ``x_init`` under ``controls`` (N, >= 2) with the model."""
        states = [np.asarray(x_init, dtype=float)]
        for u in controls:
            s = states[-1]
            nxt = step_pose(s[0], s[1], s[2], u[0], u[1], self.params.dt, self.track,
                            self.params.substeps)
            states.append(np.array([nxt[0], nxt[1], nxt[2], u[0], u[1]], dtype=float))
        return np.vstack(states)

    # ------------------------------------------------------------------ solve
    def solve(self, x_init: np.ndarray, refs: np.ndarray, guess: np.ndarray) -> MpcSolution:
        """Solve for ``x_init`` (5,), per-stage references ``refs`` (N+1, 6) and the initial guess
        ``guess`` (decision vector). Never raises on solver failure; check ``success``."""
        x_init = np.asarray(x_init, dtype=float)
        refs = np.asarray(refs, dtype=float)
        n = self.params.horizon_steps
        if x_init.shape != (NX,) or refs.shape != (n + 1, NR) or guess.shape != (self.n_var,):
            raise ValueError(f"DockingOcp.solve: want x_init (5,), refs ({n + 1}, {NR}), guess "
                             f"({self.n_var},); got {x_init.shape}, {refs.shape}, {guess.shape}")
        p = np.concatenate([x_init, refs.ravel()])
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(guess))):
            raise ValueError("DockingOcp.solve: non-finite initial state, reference or guess")
        guess = np.clip(guess, self._lbx, self._ubx)
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            sol = self._solver(x0=guess, p=p, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg,
                               ubg=self._ubg)
            stats = self._solver.stats()
            w = np.asarray(sol["x"], dtype=float).ravel()
            status = str(stats.get("return_status", stats.get("success", "")))
            ok = bool(stats.get("success", False))
            iters = int(stats.get("iter_count", 0) or 0)
        except RuntimeError as exc:  # casadi raises on evaluation errors (NaN in the functions)
            w = guess.copy()
            status, ok, iters = f"exception: {exc}", False, 0
        solve_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
        if self.params.solver == "rti":
            ok = bool(np.all(np.isfinite(w)))  # one SQP step by design: finite is success
        if not np.all(np.isfinite(w)):
            ok = False
            w = guess.copy()
        states, controls = self.unpack(w)
        return MpcSolution(ok, states, controls, status, iters, solve_s, cpu_s)
