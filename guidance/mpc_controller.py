"""The MPC docking controller: reference path -> per-stage references -> :class:`DockingOcp`.

Per step: validate the state, predict it over the actuation delay, keep (or re-plan) the reference
path, sample N+1 references at the path's own timing from the projected progress, warm-start from
the previous solution shifted by one stage (a fresh roll-out of the reference feed-forward after a
re-plan), solve, and send the first control. A warm-started solve that fails is retried once from
the cold roll-out (a bad warm start must not cost the step).

Failures: a solve that fails, returns non-finite numbers or exceeds ``deadline_s`` sends the
previous plan's control for this time instead (status "fallback"; a late but converged solve is
used when there is no earlier plan, and with no usable plan at all the tracks brake towards rest);
after ``max_failures`` consecutive failures the controller ramps the tracks to zero at the
acceleration limit (status "stop") and stays stopped until :meth:`reset`.
"""

from __future__ import annotations

import math

import numpy as np

from guidance.controller import ControllerBase, ControllerParams, TrackCommand
from guidance.frame import FrameGeometry
from guidance.kinematics import TrackLimits, TrackParams, track_speeds
from guidance.mpc import NR, DockingOcp, MpcParams, MpcSolution
from guidance.path import PathParams


class MpcController(ControllerBase):
    """CasADi MPC docking controller (solver built once in the constructor).

    Args: frame geometry, model track parameters, track limits, path parameters, controller
    parameters, MPC parameters, ``max_failures`` consecutive failed/late solves before a stop,
    ``deadline_s`` (s) after which a solve counts as late (None: no deadline).
    """

    def __init__(self, frame: FrameGeometry, track: TrackParams, limits: TrackLimits,
                 path_params: PathParams, params: ControllerParams, mpc: MpcParams,
                 max_failures: int = 3, deadline_s: float | None = 0.05) -> None:
        if max_failures < 1:
            raise ValueError(f"MpcController.max_failures must be >= 1, got {max_failures}")
        if deadline_s is not None and not deadline_s > 0:
            raise ValueError(f"MpcController.deadline_s must be > 0 s or None, got {deadline_s}")
        self.mpc = mpc
        self.max_failures = max_failures
        self.deadline_s = deadline_s
        self.ocp = DockingOcp(frame, track, limits, mpc)
        super().__init__(frame, track, limits, path_params, params)

    def reset(self) -> None:
        super().reset()
        self._plan: MpcSolution | None = None
        self._plan_t = 0.0
        self._failures = 0
        self.last_solution: MpcSolution | None = None
        self.n_solves = 0
        self.n_failures = 0

    # ------------------------------------------------------------------ API
    def predicted_trajectory(self) -> np.ndarray:
        """(N+1, 3) predicted x, y, yaw of the plan in force (empty (0, 3) before the first)."""
        if self._plan is None:
            return np.zeros((0, 3))
        return self._plan.states[:, :3].copy()

    def step(self, t: float, state) -> TrackCommand:
        """One control step at time ``t`` (s) for ``state = (x, y, yaw, v, omega)`` in F^W."""
        common = self._common_step(t, state)
        if isinstance(common, TrackCommand):
            return common
        s, pose, u_prev = common
        replanned = self._ensure_path(t, pose, s)
        x_init = np.array([pose[0], pose[1], pose[2], u_prev[0], u_prev[1]])
        refs = self.references(x_init)
        guess, warm = self._guess(x_init, refs, replanned, t)
        sol = self.ocp.solve(x_init, refs, guess)
        if not sol.success and warm:
            # a bad warm start: try once more from the roll-out of the reference feed-forward
            first = sol
            sol = self.ocp.solve(x_init, refs, self._cold_guess(x_init, refs))
            sol = MpcSolution(sol.success, sol.states, sol.controls, sol.status, sol.iterations,
                              sol.solve_s + first.solve_s, sol.cpu_s + first.cpu_s)
        self.n_solves += 1
        self.last_solution = sol
        late = self.deadline_s is not None and sol.solve_s > self.deadline_s
        solve_ms = sol.solve_s * 1e3
        if sol.success and not late:
            self._failures = 0
            self._plan, self._plan_t = sol, float(t)
            # the OCP limits the rate per dt; the command also respects it per control period
            u = self.limits.rate_limit(sol.controls[0, :2], u_prev, self.params.period)
            return self._emit(t, u, "ok", solve_ms)
        self._failures += 1
        self.n_failures += 1
        if self._failures >= self.max_failures:
            self._stopped = True
            return self._emit(t, self._stop_command(t, u_prev), "stop", solve_ms)
        if sol.success and self._plan is None:
            # late but valid, and nothing older to fall back on: better than no plan at all
            self._plan, self._plan_t = sol, float(t)
            u = self.limits.rate_limit(sol.controls[0, :2], u_prev, self.params.period)
            return self._emit(t, u, "fallback", solve_ms)
        k = int(round((t - self._plan_t) / self.mpc.dt)) if self._plan is not None else -1
        if 0 <= k < len(self._plan.controls if self._plan is not None else ()):
            u = self.limits.rate_limit(self._plan.controls[k, :2], u_prev, self.params.period)
        else:  # no usable plan: brake towards rest, not latched
            u = self._stop_command(t, u_prev)
        return self._emit(t, u, "fallback", solve_ms)

    # -------------------------------------------------------------- helpers
    def references(self, x_init: np.ndarray) -> np.ndarray:
        """Per-stage references (N+1, 6): x, y, yaw (unwrapped to the state's yaw), uL_ref,
        uR_ref (feed-forward track speeds, m/s) and the corridor gate (0/1)."""
        n, dt = self.mpc.horizon_steps, self.mpc.dt
        assert self._path is not None
        ref = self._path.sample(self._progress + dt * np.arange(n + 1))
        out = np.empty((n + 1, NR))
        out[:, 0:2] = ref[:, 0:2]
        shift = 2 * math.pi * round((x_init[2] - ref[0, 2]) / (2 * math.pi))
        out[:, 2] = ref[:, 2] + shift
        ul, ur = track_speeds(ref[:, 3], ref[:, 4], self.track)
        out[:, 3] = np.clip(ul, -self.limits.speed_max, self.limits.speed_max)
        out[:, 4] = np.clip(ur, -self.limits.speed_max, self.limits.speed_max)
        f = self.frame
        near = (np.abs(ref[:, 0]) <= f.rail_x) & (ref[:, 1] <= f.mouth_y + f.ugv_length / 2 + 0.1)
        out[:, 5] = near.astype(float)
        return out

    def _guess(self, x_init: np.ndarray, refs: np.ndarray, replanned: bool,
               t: float) -> tuple[np.ndarray, bool]:
        """Initial guess and whether it is a warm start (the previous solution, shifted by the
        time elapsed, its tail held) rather than the cold roll-out."""
        n = self.mpc.horizon_steps
        shift_k = int(round((t - self._plan_t) / self.mpc.dt)) if self._plan is not None else 0
        usable = (self._plan is not None and np.all(np.isfinite(self._plan.states))
                  and np.all(np.isfinite(self._plan.controls)))
        if usable and not replanned and 0 <= shift_k < n:
            states = np.vstack([self._plan.states[shift_k:]]
                               + [self._plan.states[-1:]] * shift_k)
            controls = np.vstack([self._plan.controls[shift_k:]]
                                 + [self._plan.controls[-1:]] * shift_k)
            # (shift_k = 0 when stepped faster than dt: the same plan, re-anchored)
            states[0] = x_init
            shift = 2 * math.pi * round((x_init[2] - states[1, 2]) / (2 * math.pi))
            states[1:, 2] += shift
            return self.ocp.pack(states, controls), True
        return self._cold_guess(x_init, refs), False

    def _cold_guess(self, x_init: np.ndarray, refs: np.ndarray) -> np.ndarray:
        """Roll the reference feed-forward out from the state, rate-limited."""
        n = self.mpc.horizon_steps
        controls = np.zeros((n, 3))
        u = x_init[3:5].copy()
        for k in range(n):
            u = self.limits.rate_limit(refs[k, 3:5], u, self.mpc.dt)
            controls[k, :2] = u
        states = self.ocp.rollout(x_init, controls)
        return self.ocp.pack(states, controls)

    def set_warm_start(self, states: np.ndarray, controls: np.ndarray, t: float) -> None:
        """Replace the plan used as the next warm start (tests use it to inject a bad guess)."""
        n = self.mpc.horizon_steps
        states = np.asarray(states, dtype=float)
        controls = np.asarray(controls, dtype=float)
        if states.shape != (n + 1, 5) or controls.shape != (n, 3):
            raise ValueError(f"set_warm_start: want states ({n + 1}, 5), controls ({n}, 3)")
        self._plan = MpcSolution(True, states, controls, "injected", 0, 0.0)
        self._plan_t = float(t)
