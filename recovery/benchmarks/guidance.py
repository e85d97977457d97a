"""``ugv-recovery bench guidance``: closed-loop docking, MPC vs the graceful baseline.

Closed loop on the kinematic crawler model (no perception), seeded: random starts 1-8 m from the
frame centre (bearing within +-60 deg of the frame axis, |x| <= 4 m, any heading; starts whose
footprint is in the corridor or within 0.3 m of it are re-drawn), a plant whose effective track
gauge differs from the model's by up to +-``slip`` (uniform) and whose track efficiency is up to
``slip``/3 lower, white state noise (``pos_noise`` m, ``yaw_noise_deg``), actuation delay
``delay`` s. Both controllers see the same starts, plants and noise streams.

Success: docked (the controller says so) with the true pose within 3 cm lateral, 5 cm along the
axis and 2 deg of the docked pose, and no footprint corner ever across a rail in the corridor.
Path length ratio: driven length over ``|start - staging| + staging distance`` (a lower bound on
the shortest feasible path). Solve times: wall time of each MPC solve (ms), and its process CPU
time (ms), which is the fairer figure on a shared, loaded machine.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=int, default=60, help="episodes per controller (issue: 500)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--solver", default="fatrop",
                        choices=("fatrop", "ipopt", "sqpmethod", "rti"), help="MPC NLP solver")
    parser.add_argument("--compare-solvers", type=int, default=0, metavar="K",
                        help="also run K episodes with each solver and report their solve times")
    parser.add_argument("--horizon", type=int, default=None, help="MPC steps (default: config)")
    parser.add_argument("--dt", type=float, default=None, help="MPC step, s (default: config)")
    parser.add_argument("--period", type=float, default=0.1, help="control period, s")
    parser.add_argument("--slip", type=float, default=0.3, help="model/plant slip mismatch")
    parser.add_argument("--delay", type=float, default=0.05, help="actuation delay, s")
    parser.add_argument("--pos-noise", type=float, default=0.02, help="state noise, m")
    parser.add_argument("--yaw-noise-deg", type=float, default=1.0, help="state noise, deg")
    parser.add_argument("--deadline-ms", type=float, default=50.0,
                        help="a slower MPC solve counts as failed (fallback)")
    parser.add_argument("--blend", type=float, default=0.4,
                        help="controllers' measurement blend (1 = raw noisy state)")
    parser.add_argument("--t-max", type=float, default=90.0, help="episode time limit, s")
    parser.add_argument("--jit", action="store_true",
                        help="compile the MPC's functions with the C compiler (slow build)")
    parser.add_argument("--controllers", default="mpc,baseline",
                        help="comma list of mpc, baseline")


def start_poses(n: int, seed: int, frame) -> list[tuple[float, float, float]]:
    """The bench's ``n`` seeded start poses (x, y m, yaw rad in F^W): 1-8 m from the frame's
    centre within +-60 deg of world +Y, |x| <= 4 m, any heading; none between the rails, within
    0.3 m of the entry corridor's mouth, or behind the frame."""
    rng = np.random.default_rng([seed, 1])
    out = []
    while len(out) < n:
        r = rng.uniform(1.0, 8.0)
        phi = rng.uniform(-math.radians(60), math.radians(60))
        x, y = r * math.sin(phi), r * math.cos(phi)
        yaw = rng.uniform(-math.pi, math.pi)
        if abs(x) > 4.0:
            continue
        if np.any(np.isfinite(frame.rail_margins(x, y, yaw))):
            continue
        c = frame.corner_array(x, y, yaw)
        near = ((c[:, 1] <= frame.mouth_y + 0.3)
                & (np.abs(c[:, 0]) <= frame.half_width(c[:, 1]) + 0.3))
        if np.any(near) or np.any(c[:, 1] < -frame.frame_length / 2):
            continue
        out.append((x, y, yaw))
    return out


def _plants(n: int, seed: int, base, slip: float, delay: float, pos: float, yaw_deg: float):
    from guidance.kinematics import TrackParams
    from guidance.sim import PlantParams

    rng = np.random.default_rng([seed, 2])
    plants = []
    for _ in range(n):
        gauge = base.gauge * (1.0 + slip * rng.uniform(-1.0, 1.0))
        eta = base.eta * (1.0 - slip / 3.0 * rng.uniform(0.0, 1.0))
        plants.append(PlantParams(track=TrackParams(gauge=gauge, eta=eta), delay=delay,
                                  pos_sigma=pos, yaw_sigma=math.radians(yaw_deg)))
    return plants


def _summary(episodes, starts, frame, wall_s: float) -> dict:
    success = np.array([e.success for e in episodes])
    docked = np.array([e.docked for e in episodes])
    viol = int(sum(e.rail_violation for e in episodes))
    ttd = np.array([e.time_to_dock for e in episodes if e.success])
    stage = frame.staging_pose()
    ratio = np.array([e.path_length / (math.hypot(s[0] - stage[0], s[1] - stage[1])
                                       + frame.staging_distance)
                      for e, s in zip(episodes, starts, strict=True) if e.success])
    lat = np.array([abs(e.final_pose[0]) for e in episodes if e.docked]) * 1e3
    yaw = np.array([abs(frame.dock_errors(*e.final_pose)[2]) for e in episodes if e.docked])
    solve = np.concatenate([np.asarray(e.solve_ms) for e in episodes]) if episodes else np.zeros(0)
    cpu = (np.concatenate([np.asarray(e.solve_cpu_ms) for e in episodes]) if episodes
           else np.zeros(0))
    fallback = int(sum(e.statuses.get("fallback", 0) for e in episodes))

    def q(a: np.ndarray, p: float) -> float | None:
        return round(float(np.percentile(a, p)), 3) if len(a) else None

    out = {
        "episodes": len(episodes),
        "success_rate": round(float(np.mean(success)), 4) if len(episodes) else 0.0,
        "docked_rate": round(float(np.mean(docked)), 4) if len(episodes) else 0.0,
        "rail_violations": viol,
        "time_to_dock_s_median": q(ttd, 50),
        "path_length_ratio_median": q(ratio, 50),
        "lateral_mm_p95": q(lat, 95),
        "yaw_deg_p95": q(np.degrees(yaw), 95),
        "fallback_steps": fallback,
        "failed_episodes": [i for i, e in enumerate(episodes) if not e.success][:20],
        "wall_s": round(wall_s, 1),
    }
    if len(solve):
        out.update({"solve_ms_median": q(solve, 50), "solve_ms_p99": q(solve, 99),
                    "solve_ms_max": round(float(np.max(solve)), 3), "solves": int(len(solve)),
                    "solve_cpu_ms_median": q(cpu, 50), "solve_cpu_ms_p99": q(cpu, 99)})
    else:
        out.update({"solve_ms_median": 0.0, "solve_ms_p99": 0.0})
    return out


def _run_controller(make, starts, plants, frame, limits, period, t_max, seed):
    from guidance.sim import run_episode

    ctrl = make()
    episodes = []
    t0 = time.perf_counter()
    for i, (start, plant) in enumerate(zip(starts, plants, strict=True)):
        rng = np.random.default_rng([seed, 3, i])
        episodes.append(run_episode(ctrl, frame, limits, plant, start, rng, period=period,
                                    t_max=t_max))
    return episodes, time.perf_counter() - t0


def run(args: argparse.Namespace) -> dict:
    from recovery.components import frame_geometry, make_controller, track_model
    from recovery.config import load_config

    if args.n < 1:
        raise SystemExit("bench guidance: --n must be >= 1")
    cfg = load_config()
    frame = frame_geometry(cfg)
    track, limits = track_model(cfg)
    horizon = args.horizon or cfg.guidance.horizon_steps
    dt = args.dt or cfg.guidance.dt
    deadline = args.deadline_ms / 1e3 if args.deadline_ms > 0 else None
    common = dict(period=args.period, delay=args.delay, measurement_blend=args.blend)

    def make_mpc(solver: str):
        return lambda: make_controller(cfg, "mpc", horizon_steps=horizon, dt=dt, solver=solver,
                                       deadline_s=deadline, jit=args.jit, **common)

    def make_baseline():
        return make_controller(cfg, "baseline", **common)

    starts = start_poses(args.n, args.seed, frame)
    plants = _plants(args.n, args.seed, track, args.slip, args.delay, args.pos_noise,
                     args.yaw_noise_deg)
    wanted = [c.strip() for c in args.controllers.split(",") if c.strip()]
    figures: dict = {}
    makers = {"mpc": make_mpc(args.solver), "baseline": make_baseline}
    for name in wanted:
        if name not in makers:
            raise SystemExit(f"bench guidance: unknown controller {name!r} (mpc, baseline)")
        eps, wall = _run_controller(makers[name], starts, plants, frame, limits, args.period,
                                    args.t_max, args.seed)
        figures[name] = _summary(eps, starts, frame, wall)
    if "mpc" in figures:
        figures["mpc"]["solver"] = args.solver
        figures["mpc"]["horizon"] = [horizon, dt]
    if args.compare_solvers > 0:
        k = min(args.compare_solvers, args.n)
        comp = {}
        for solver in ("fatrop", "ipopt", "sqpmethod", "rti"):
            eps, wall = _run_controller(make_mpc(solver), starts[:k], plants[:k], frame, limits,
                                        args.period, args.t_max, args.seed)
            s = _summary(eps, starts[:k], frame, wall)
            comp[solver] = {key: s.get(key) for key in ("success_rate", "solve_ms_median",
                                                        "solve_ms_p99", "solve_cpu_ms_median",
                                                        "solve_cpu_ms_p99", "fallback_steps",
                                                        "rail_violations", "wall_s")}
        figures["solvers"] = comp
    figures["setup"] = {"n": args.n, "seed": args.seed, "slip": args.slip, "delay_s": args.delay,
                        "pos_noise_m": args.pos_noise, "yaw_noise_deg": args.yaw_noise_deg,
                        "period_s": args.period, "entry": frame.entry, "blend": args.blend}
    _print_table(figures)
    return figures


def _print_table(figures: dict) -> None:
    keys = ("success_rate", "rail_violations", "time_to_dock_s_median", "path_length_ratio_median",
            "lateral_mm_p95", "yaw_deg_p95", "solve_ms_median", "solve_ms_p99",
            "solve_cpu_ms_median", "solve_cpu_ms_p99", "fallback_steps",
            "wall_s")
    names = [n for n in ("mpc", "baseline") if n in figures]
    print(f"{'metric':28s}" + "".join(f"{n:>12s}" for n in names))
    for key in keys:
        print(f"{key:28s}" + "".join(f"{str(figures[n].get(key)):>12s}" for n in names))
    if "solvers" in figures:
        print("\nsolver comparison (same starts):")
        cols = ("success_rate", "solve_ms_median", "solve_ms_p99", "solve_cpu_ms_median",
                "solve_cpu_ms_p99", "fallback_steps")
        print(f"{'solver':12s}" + "".join(f"{c:>18s}" for c in cols))
        for solver, row in figures["solvers"].items():
            print(f"{solver:12s}" + "".join(f"{str(row[c]):>18s}" for c in cols))
