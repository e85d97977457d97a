"""``ugv-recovery bench pnp``: accuracy and speed of EPnP, LM and the ground-constrained solve.

Seeded synthetic projections of the default UGV and camera: the UGV stands level on the ground at
a horizontal distance of 2-8 m from the camera with a random yaw, all 4 corners in the image (with
the shipped mount, 1.6 m up and pitched 24 deg down, a UGV nearer than about 1.9 m leaves the view);
Gaussian pixel noise of 1.0 and 2.2 px, and a second table where 5 % of the corners are gross
outliers (displaced 15-40 px). Errors are of the UGV centre's horizontal position (cm) and yaw (deg)
in F^W, reprojection RMS (px) and wall time per solve (us).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numpy as np

from estimators.angles import wrap_angle
from recovery.config import load_config
from recovery.geometry import Scene
from recovery.pose import PnpResult, PoseError, solve_epnp, solve_ground, solve_lm

DISTANCE_BINS_M = (2.0, 3.0, 5.0, 8.0)
NOISES_PX = (1.0, 2.2)
OUTLIER_RATE = 0.05


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=int, default=300, help="poses per distance bin (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", default=None, help="configuration file (default: shipped)")


def _sample_poses(scene: Scene, rng: np.random.Generator, distance: float, n: int) -> list:
    """Level poses at ``distance`` m (horizontal) from the camera with all corners in view."""
    T_world_cam = np.linalg.inv(scene.T_cam_world)
    cam_xy = T_world_cam[:2, 3]
    poses = []
    for _ in range(200 * n):
        if len(poses) == n:
            break
        bearing = rng.uniform(-0.6, 0.6)  # radians off the optical axis (+Y)
        d = distance * rng.uniform(0.97, 1.03)
        x, y = cam_xy[0] - d * math.sin(bearing), cam_xy[1] + d * math.cos(bearing)
        T = scene.ugv_pose(x, y, rng.uniform(-math.pi, math.pi))
        px, front = scene.project_corners(T)
        if front.all() and scene.camera.in_image(px, margin=2).all():
            poses.append((T, px))
    if len(poses) < n:
        raise RuntimeError(f"the UGV is never fully in view at {distance} m from the camera")
    return poses


def _solvers(scene: Scene) -> dict[str, Callable[[np.ndarray], PnpResult]]:
    return {
        "epnp": lambda px: solve_epnp(px, scene),
        "lm": lambda px: solve_lm(px, scene),
        "ground": lambda px: solve_ground(px, None, scene),
    }


def _summary(pos_cm: list, yaw_deg: list, reproj: list, us: list, failures: int) -> dict:
    pos, yaw = np.asarray(pos_cm), np.asarray(yaw_deg)
    return {
        "pos_err_cm_median": round(float(np.median(pos)), 3),
        "pos_err_cm_p95": round(float(np.percentile(pos, 95)), 3),
        "yaw_err_deg_median": round(float(np.median(yaw)), 3),
        "reproj_px_median": round(float(np.median(reproj)), 3),
        "us_per_solve_median": round(float(np.median(us)), 1),
        "failures": failures,
    }


def run(args: argparse.Namespace) -> dict:
    scene = Scene.from_config(load_config(args.config))
    rng = np.random.default_rng(args.seed)
    poses = {d: _sample_poses(scene, rng, d, args.n) for d in DISTANCE_BINS_M}
    figures: dict[str, dict] = {name: {} for name in _solvers(scene)}
    for noise in NOISES_PX:
        for outliers in (False, True):
            key = f"noise_{noise}px" + ("_outliers5pct" if outliers else "")
            noise_rng = np.random.default_rng([args.seed, int(noise * 10), int(outliers)])
            noisy = []
            for d in DISTANCE_BINS_M:
                for T, px in poses[d]:
                    measured = px + noise_rng.normal(0.0, noise, px.shape)
                    if outliers:
                        hit = noise_rng.random(4) < OUTLIER_RATE
                        angle = noise_rng.uniform(0, 2 * math.pi, 4)
                        size = noise_rng.uniform(15, 40, 4)
                        measured[hit] += (np.column_stack([np.cos(angle), np.sin(angle)])
                                          * size[:, None])[hit]
                    noisy.append((d, T, measured))
            for name, solve in _solvers(scene).items():
                pos, yaw, reproj, us = [], [], [], []
                by_distance: dict[float, list] = {d: [] for d in DISTANCE_BINS_M}
                failures = 0
                for d, T, measured in noisy:
                    start = time.perf_counter()
                    try:
                        result = solve(measured)
                    except PoseError:
                        result = None
                    us.append((time.perf_counter() - start) * 1e6)
                    if result is None or not result.ok:
                        failures += 1
                        continue
                    err = 100 * float(np.hypot(*(result.T_world_ugv[:2, 3] - T[:2, 3])))
                    true_yaw = math.atan2(T[1, 0], T[0, 0])
                    pos.append(err)
                    by_distance[d].append(err)
                    yaw.append(abs(math.degrees(wrap_angle(result.pose_xy_yaw[2] - true_yaw))))
                    reproj.append(result.reproj_px)
                row = _summary(pos, yaw, reproj, us, failures)
                row["pos_err_cm_median_by_distance_m"] = {
                    str(d): round(float(np.median(v)), 3) for d, v in by_distance.items() if v}
                figures[name][key] = row
    _print_tables(figures)
    return {"pnp": figures}


def _print_tables(figures: dict) -> None:
    keys = list(next(iter(figures.values())).keys())
    for key in keys:
        print(f"\n{key}  (median / p95 position error over 2-8 m; per-distance medians)")
        print(f"{'method':8s} {'pos med cm':>10s} {'pos p95 cm':>10s} {'yaw med deg':>11s} "
              f"{'reproj px':>9s} {'us/solve':>8s}   " +
              "  ".join(f"{d:>5}m" for d in DISTANCE_BINS_M))
        for name, rows in figures.items():
            r = rows[key]
            by_d = r["pos_err_cm_median_by_distance_m"]
            print(f"{name:8s} {r['pos_err_cm_median']:10.2f} {r['pos_err_cm_p95']:10.2f} "
                  f"{r['yaw_err_deg_median']:11.2f} {r['reproj_px_median']:9.2f} "
                  f"{r['us_per_solve_median']:8.0f}   " +
                  "  ".join(f"{by_d.get(str(d), float('nan')):6.1f}" for d in DISTANCE_BINS_M))
