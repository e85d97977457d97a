"""``ugv-recovery bench tracker``: accuracy, consistency and speed of the pose trackers.

Simulated drives (seeded) of the configured UGV and camera: from ``--start-distance`` m out
towards the hanging frame with random weaving manoeuvres (|v| <= 0.5 m/s, |omega| <= 1 rad/s),
camera frames at ``--rate`` Hz, corner pixels projected by :class:`recovery.geometry.Scene`
(OpenCV, independent of the trackers' own camera model) with ``--sigma`` px Gaussian noise,
``--outliers`` of the visible corners moved 15-60 px, ``--drop`` of the frames dropped, and near
the frame (within ``--near`` m of its centre) half of the frames showing only 2-3 corners.

Methods, all on the same frames:
- ``pnp6``: raw 6-DoF LM PnP per frame (4 corners only), :func:`recovery.pose.solve_lm`;
- ``ground``: raw ground-plane solve per frame (2-4 corners), :func:`recovery.pose.solve_ground`;
- ``ekf_pose``: the EKF fed LM PnP poses with their full (x, y, yaw) covariance; once the EKF
  runs, the PnP solve gets its estimate as the prior that picks the IPPE solution (as the system
  would do); before that it is pnp6's solve;
- ``ekf_corners``: the EKF on the corner pixels (tightly coupled);
- ``smoother_corners``: the GTSAM fixed-lag smoother on the corner pixels (its newest state);
- ``smoother_lagged``: the same smoother's smoothed estimate ``--lagged`` s in the past (what the
  window adds; not what the guidance uses).

Figures per method: position RMSE (cm) and yaw RMSE (deg) over the frames it gave a pose for,
mean 3-DoF NEES with its own covariance, the RMS per-frame Cramer-Rao bound of the ground
constrained pose on the same frames (sqrt of the trace of the (x, y) block of
sigma^2 (J^T J)^-1 at the true pose, cm), the median wall time per update, the median and 99th
percentile CPU time of this process per update (us, this machine; for ekf_pose the filter update
only, PnP is pnp6's; the speed targets are checked on the CPU-time median, which a busy shared
machine inflates less than wall time), the trackers' rejected corners and measurements beside
the planted outliers, and how many planted outliers and inliers the single-corner gate rejected.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from recovery.tracking import tracker_kwargs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--drives", type=int, default=8,
                        help="simulated drives (default 8, ~30-40 s here; --drives 40 for more)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate", type=float, default=30.0, help="camera rate, Hz")
    parser.add_argument("--duration", type=float, default=30.0, help="longest drive, s")
    parser.add_argument("--start-distance", type=float, default=8.0, help="m from the frame")
    parser.add_argument("--sigma", type=float, default=2.2, help="corner pixel noise, px")
    parser.add_argument("--outliers", type=float, default=0.05, help="share of outlier corners")
    parser.add_argument("--drop", type=float, default=0.10, help="share of dropped frames")
    parser.add_argument("--near", type=float, default=1.5,
                        help="within this distance of the frame centre (m), half the frames "
                             "show only 2-3 corners")
    parser.add_argument("--lagged", type=float, default=0.5,
                        help="smoother_lagged: the smoothed state this many s back")
    parser.add_argument("--methods", default="pnp6,ground,ekf_pose,ekf_corners,smoother_corners,"
                        "smoother_lagged", help="comma list of methods")


def _frames(scene, camera, rng, args):
    """One drive: truth (times, states) and the measured frames."""
    from estimators.simulate import approach_drive
    times, states = approach_drive(rng, duration=args.duration, rate_hz=args.rate,
                                   start_distance=args.start_distance)
    frames = []
    for t, s in zip(times, states, strict=True):
        if rng.random() < args.drop:
            continue
        px, front = scene.project_corners(scene.ugv_pose(float(s[0]), float(s[1]), float(s[2])))
        vis = front & scene.camera.in_image(px, 2.0)
        if math.hypot(s[0], s[1]) < args.near and vis.sum() >= 3 and rng.random() < 0.5:
            hide = rng.choice(np.flatnonzero(vis), size=int(rng.integers(1, 3)), replace=False)
            vis[hide] = False
        if not vis.any():
            continue
        noisy = np.where(vis[:, None], px + args.sigma * rng.standard_normal((4, 2)), np.nan)
        out = vis & (rng.random(4) < args.outliers)
        for j in np.flatnonzero(out):
            ang = rng.uniform(0, 2 * math.pi)
            noisy[j] += rng.uniform(15.0, 60.0) * np.array([math.cos(ang), math.sin(ang)])
        frames.append((float(t), s, noisy, vis, out))
    return frames


class _Scores:
    def __init__(self) -> None:
        self.pos2: list[float] = []
        self.yaw2: list[float] = []
        self.nees: list[float] = []
        self.crb2: list[float] = []
        self.us: list[float] = []
        self.cpu_us: list[float] = []

    def add(self, truth, pose, cov, crb) -> None:
        from estimators.consistency import nees, state_error
        e = state_error(truth[:3], pose)
        self.pos2.append(float(e[0] ** 2 + e[1] ** 2))
        self.yaw2.append(float(e[2] ** 2))
        if cov is not None and np.all(np.isfinite(cov)):
            try:
                self.nees.append(nees(e, cov))
            except np.linalg.LinAlgError:
                pass
        if crb is not None:
            self.crb2.append(float(crb[0, 0] + crb[1, 1]))

    def figures(self) -> dict:
        """The figures; None where a method gave nothing to measure (JSON has no NaN)."""
        def rms(v):
            return float(math.sqrt(np.mean(v))) if v else float("nan")
        median = 100 * math.sqrt(float(np.median(self.pos2))) if self.pos2 else math.nan
        out = {"pos_rmse_cm": 100 * rms(self.pos2), "pos_median_cm": median,
               "yaw_rmse_deg": math.degrees(rms(self.yaw2)),
               "nees_mean": float(np.mean(self.nees)) if self.nees else float("nan"),
               "crb_cm": 100 * rms(self.crb2),
               "us_per_update_median": float(np.median(self.us)) * 1e6 if self.us
               else float("nan"),
               "cpu_us_per_update_median": float(np.median(self.cpu_us)) * 1e6 if self.cpu_us
               else float("nan"),
               "cpu_us_per_update_p99": float(np.percentile(self.cpu_us, 99)) * 1e6
               if self.cpu_us else float("nan"),
               "frames": len(self.pos2)}
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in out.items()}


def run(args: argparse.Namespace) -> dict:
    from estimators import EkfTracker
    from estimators.simulate import ground_crb
    from estimators.smoother import FixedLagSmootherTracker
    from recovery.config import load_config
    from recovery.geometry import Scene
    from recovery.pose import PoseError, solve_ground, solve_lm

    config = load_config()
    scene = Scene.from_config(config)
    camera = scene.corner_camera
    kwargs = tracker_kwargs(config)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    known = {"pnp6", "ground", "ekf_pose", "ekf_corners", "smoother_corners", "smoother_lagged"}
    if not set(methods) <= known:
        raise SystemExit(f"--methods: unknown {sorted(set(methods) - known)}")
    scores = {m: _Scores() for m in methods}
    rejected = {m: [0, 0] for m in ("ekf_pose", "ekf_corners", "smoother_corners")}
    planted = 0
    caught = {m: [0, 0] for m in ("ekf_corners", "smoother_corners")}  # outliers, inliers out
    rng = np.random.default_rng(args.seed)
    for _ in range(args.drives):
        frames = _frames(scene, camera, rng, args)
        trackers = {"ekf_pose": EkfTracker(camera, **kwargs),
                    "ekf_corners": EkfTracker(camera, **kwargs),
                    "smoother_corners": FixedLagSmootherTracker(camera, lag_s=config.tracker.lag_s,
                                                                **kwargs)}
        history: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        for t, s, px, vis, outl in frames:
            planted += int(outl.sum())
            history.append((t, s, vis, px))
            if len(history) > 4 * args.rate * (args.lagged + 1.0):
                del history[0]
            crb = ground_crb(camera, float(s[0]), float(s[1]), float(s[2]), vis, args.sigma)
            lm = None
            if vis.all() and ("pnp6" in methods or "ekf_pose" in methods):
                t0, c0 = time.perf_counter(), time.process_time()
                try:
                    lm = solve_lm(px, scene, sigma_px=args.sigma)
                except PoseError:
                    lm = None
                dt, dc = time.perf_counter() - t0, time.process_time() - c0
                if lm is not None and lm.ok and "pnp6" in methods:
                    scores["pnp6"].us.append(dt)
                    scores["pnp6"].cpu_us.append(dc)
                    scores["pnp6"].add(s, lm.pose_xy_yaw, lm.cov_xy_yaw, crb)
            if "ground" in methods and vis.sum() >= 2:
                t0, c0 = time.perf_counter(), time.process_time()
                try:
                    g = solve_ground(px, vis, scene, sigma_px=args.sigma)
                except PoseError:
                    g = None
                dt, dc = time.perf_counter() - t0, time.process_time() - c0
                if g is not None and g.ok:
                    scores["ground"].us.append(dt)
                    scores["ground"].cpu_us.append(dc)
                    scores["ground"].add(s, g.pose_xy_yaw, g.cov_xy_yaw, crb)
            for name, tr in trackers.items():
                if name not in methods and not (name == "smoother_corners"
                                                and "smoother_lagged" in methods):
                    continue
                tr.predict(t)
                meas = lm
                if name == "ekf_pose" and lm is not None and tr.initialised:
                    e = tr.estimate(t)
                    try:
                        prior = scene.ugv_pose(e.x, e.y, e.yaw)
                        meas = solve_lm(px, scene, prior_T_world_ugv=prior, sigma_px=args.sigma)
                    except PoseError:
                        meas = None
                t0, c0 = time.perf_counter(), time.process_time()
                if name == "ekf_pose":
                    if meas is None or not meas.ok:
                        continue
                    out = tr.update_pose(t, meas.pose_xy_yaw, meas.cov_xy_yaw)
                else:
                    out = tr.update_corners(t, px, vis, args.sigma)
                    if out.corners_used is not None:
                        used = np.array(out.corners_used)
                        caught[name][0] += int((outl & ~used).sum())
                        caught[name][1] += int((vis & ~outl & ~used).sum())
                dt, dc = time.perf_counter() - t0, time.process_time() - c0
                if out.reason not in ("initialised", "not initialised"):
                    scores[name].us.append(dt)
                    scores[name].cpu_us.append(dc)
                if tr.initialised and name in methods:
                    e = tr.estimate(t)
                    scores[name].add(s, e.pose_xy_yaw, e.cov[:3, :3], crb)
            sm = trackers["smoother_corners"]
            if "smoother_lagged" in methods and sm.initialised:
                past = [h for h in history if abs(h[0] - (t - args.lagged)) < 0.5 / args.rate]
                if past and past[0][0] >= sm.window_start:
                    tp, sp, vp, _ = past[0]
                    e = sm.estimate(tp)
                    crbp = ground_crb(camera, float(sp[0]), float(sp[1]), float(sp[2]), vp,
                                      args.sigma)
                    scores["smoother_lagged"].add(sp, e.pose_xy_yaw, e.cov[:3, :3], crbp)
        for name, tr in trackers.items():
            if name in methods:
                rejected[name][0] += tr.stats.rejected_corners
                rejected[name][1] += tr.stats.rejected_measurements

    figures = {m: scores[m].figures() for m in methods}
    for m in methods:
        if m in rejected:
            figures[m]["rejected_corners"] = rejected[m][0]
            figures[m]["rejected_measurements"] = rejected[m][1]
        figures[m]["planted_outlier_corners"] = planted
        if m in caught:
            figures[m]["outliers_rejected"] = caught[m][0]
            figures[m]["inliers_rejected"] = caught[m][1]
    print(f"tracker benchmark: {args.drives} drives from {args.start_distance} m, {args.rate} Hz, "
          f"sigma {args.sigma} px, {100 * args.outliers:.0f} % outlier corners, "
          f"{100 * args.drop:.0f} % dropped frames, seed {args.seed}")
    head = (f"{'method':<17}{'frames':>7}{'pos cm':>9}{'med cm':>8}{'CRB cm':>9}{'yaw deg':>9}"
            f"{'NEES':>8}{'us/upd':>9}{'cpu us':>8}{'cpu p99':>8}{'rej c/m':>10}")
    print(head)
    print("-" * len(head))
    def num(v, width, digits):
        return f"{'-':>{width}}" if v is None else f"{v:>{width}.{digits}f}"

    for m in methods:
        f = figures[m]
        rej = f"{f['rejected_corners']}/{f['rejected_measurements']}" if m in rejected else "-"
        print(f"{m:<17}{f['frames']:>7}{num(f['pos_rmse_cm'], 9, 2)}"
              f"{num(f['pos_median_cm'], 8, 2)}{num(f['crb_cm'], 9, 2)}"
              f"{num(f['yaw_rmse_deg'], 9, 2)}{num(f['nees_mean'], 8, 2)}"
              f"{num(f['us_per_update_median'], 9, 0)}{num(f['cpu_us_per_update_median'], 8, 0)}"
              f"{num(f['cpu_us_per_update_p99'], 8, 0)}{rej:>10}")
    print(f"planted outlier corners: {planted}; rejected of them / inliers rejected: "
          + ", ".join(f"{m} {caught[m][0]} / {caught[m][1]}" for m in caught if m in methods))
    if "smoother_lagged" in methods:
        print(f"smoother_lagged: estimates {args.lagged} s in the past (no update timing)")
    if {"ekf_corners", "ground", "pnp6", "smoother_corners"} <= set(methods):
        ek, gr, p6, sm = (figures[m]["pos_rmse_cm"] or math.inf for m in
                          ("ekf_corners", "ground", "pnp6", "smoother_corners"))
        checks = {
            "ekf_corners <= ground / 2": ek <= gr / 2,
            "ekf_corners <= pnp6 / 8": ek <= p6 / 8,
            "ekf_corners < per-frame CRB": ek < figures["ekf_corners"]["crb_cm"],
            "smoother_corners <= ekf_corners": sm <= ek,
            "ekf update <= 300 us (CPU time)":
                (figures["ekf_corners"]["cpu_us_per_update_median"] or math.inf) <= 300,
            "smoother update <= 1000 us (CPU time)":
                (figures["smoother_corners"]["cpu_us_per_update_median"] or math.inf) <= 1000,
        }
        notes = {"smoother_corners <= ekf_corners":
                 f" (smoother {100 * (sm / ek - 1):+.2f} % against the EKF)"}
        for name, ok in checks.items():
            print(f"  target {name}: {'met' if ok else 'NOT met'}{notes.get(name, '')}")
    return figures
