"""Probe: how well do CALIBRATE's corners fit the UGV's rectangle in each run of the rendered
sweep? Not library code::

    python tools/probes/calibration_fit.py [CONFIG] [--runs FIRST LAST] [--seed S]

For each run of ``sweep --perception rendered --n 40 --seed S`` (its camera with the mount
error, scene and lighting, :func:`hil.sweep.sample_params`) it renders the docked UGV 10 times,
detects it as CALIBRATE does (the region around the configured mount's docked corners, the 40 px
gate, >= 3 found corners), and prints one JSON line: the corners' mean heatmap scores, the
calibration with ``calibration_max_residual_px`` off (corners used, RMS residual px, camera
position error cm against the true camera) and the corner the check would leave out with its
error, and for the shipped checks' calibration (``calibration_max_residual_px`` as configured)
its camera position error and how far it lies from the configured mount (shift cm, turn deg:
what ``calibration_max_mount_shift_m`` / ``_turn_deg`` compare).
"""

from __future__ import annotations

import argparse
import json
import logging

import numpy as np

from hil.render import SimulatedCamera, jitter_camera
from hil.sweep import SweepSpec, sample_params
from recovery.calibration import CalibrationError, calibrate, mount_offset
from recovery.components import make_detector
from recovery.config import load_config
from recovery.geometry import Scene, invert_transform
from recovery.system import RecoverySystem

FRAMES = 10


def position_error_cm(T_world_cam: np.ndarray, truth: np.ndarray) -> float:
    return round(100.0 * float(np.linalg.norm(T_world_cam[:3, 3] - truth[:3, 3])), 1)


def probe_run(index: int, config, detector, sweep_seed: int = 0) -> dict:
    params = sample_params(SweepSpec(n=40, seed=sweep_seed, perception="rendered"), index)
    rng = np.random.default_rng([params.seed, 0x5CE])       # as hil.scenario draws the mount
    mount = Scene.from_config(config)
    T_true = jitter_camera(invert_transform(mount.T_cam_world), rng, 1.0, 0.5, 0.5, 0.02)
    camera = SimulatedCamera(Scene.from_config(config, T_world_cam=T_true), seed=params.seed,
                             kind=params.kind)
    system = RecoverySystem(config, detector=detector)
    expected = system.expected_docked_corners()
    gate = config.supervisor.calibration_gate_px
    frames, scores = [], []
    for _ in range(FRAMES):
        image = camera.capture(np.eye(4)).image
        found = detector.detect(image, system.detection_roi(0.0, image.shape[1], image.shape[0]))
        if not found.ugvs:
            continue
        ugv = found.ugvs[0]
        seen = ugv.visible_mask()
        if seen.sum() < 3 or np.any(np.linalg.norm(ugv.corners - expected, axis=1)[seen] > gate):
            continue
        frames.append(np.where(seen[:, None], ugv.corners, np.nan))
        scores.append(np.where(seen, ugv.scores, np.nan))
    row: dict = {"run": index, "frames": len(frames)}
    if not frames:
        return row
    px, sc = np.stack(frames), np.stack(scores)
    with np.errstate(invalid="ignore"):
        mean_scores = np.nanmean(np.where(np.isfinite(sc), sc, np.nan), axis=0)
    row["scores"] = [None if not np.isfinite(v) else round(float(v), 2) for v in mean_scores]
    try:
        plain = calibrate(px, mount, min_corners=3)
    except CalibrationError as exc:
        return {**row, "error": str(exc)}
    row.update(corners=plain.n_corners, residual_px=round(plain.reproj_px, 2),
               error_cm=position_error_cm(plain.T_world_cam, T_true))
    s = config.supervisor
    try:
        shipped = calibrate(px, mount, min_corners=3, scores=sc,
                            max_residual_px=s.calibration_max_residual_px)
        shift, turn = mount_offset(shipped.T_world_cam, invert_transform(mount.T_cam_world))
        refused = ((s.calibration_max_mount_shift_m and shift > s.calibration_max_mount_shift_m)
                   or (s.calibration_max_mount_turn_deg
                       and turn > s.calibration_max_mount_turn_deg))
        row.update(shipped_error_cm=position_error_cm(shipped.T_world_cam, T_true),
                   mount_shift_cm=round(100.0 * shift, 1), mount_turn_deg=round(turn, 2),
                   refused_by_mount_check=bool(refused))
        if plain.n_corners == 4:
            worst = int(np.nanargmin(mean_scores))
            without = px.copy()
            without[:, worst] = np.nan
            three = calibrate(without, mount, min_corners=3)
            row.update(least_sure=f"k{worst + 1}",
                       error_without_cm=position_error_cm(three.T_world_cam, T_true))
    except CalibrationError as exc:
        row["error"] = str(exc)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", help="configuration TOML (default: shipped)")
    parser.add_argument("--runs", nargs=2, type=int, default=(0, 40), metavar=("FIRST", "LAST"),
                        help="sweep run indices FIRST..LAST-1 (default 0 40)")
    parser.add_argument("--seed", type=int, default=0, help="sweep seed (default 0)")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    config = load_config(args.config)
    detector = make_detector(config)
    for index in range(*args.runs):
        print(json.dumps(probe_run(index, config, detector, args.seed)), flush=True)


if __name__ == "__main__":
    main()
