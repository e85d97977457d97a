"""The confirmation of a new track through the whole system (frame intake -> supervisor): an
intermittent detector still gets the UGV moving (M-of-N, shipped 5 of 8), scattered
detections do not, and an acquisition broken off starts again from nothing."""

from __future__ import annotations

import dataclasses

import numpy as np

from recovery.calibration import Calibration
from recovery.config import load_config
from recovery.geometry import Scene, invert_transform
from recovery.keypoints.types import UgvDetection
from recovery.supervisor import State
from recovery.system import RecoverySystem

POSE = (0.4, 3.0, 0.3)   # a UGV standing in view, m / rad in F^W
RATE = 0.1               # camera and control period, s


def make_system(max_misses: int | None = None) -> RecoverySystem:
    config = load_config()
    if max_misses is not None:
        config = dataclasses.replace(config, supervisor=dataclasses.replace(
            config.supervisor, acquire_max_misses=max_misses))
    scene = Scene.from_config(config)
    cal = Calibration(invert_transform(scene.T_cam_world), 0.0, 0)
    system = RecoverySystem(config, calibration=cal, controller="baseline",
                            solver_deadline_s=None)
    assert system.step_detection(None, 0.0).state is State.WAIT   # calibrated: CALIBRATE -> WAIT
    return system


def detection(system: RecoverySystem) -> UgvDetection:
    px, _ = system.scene.project_corners(system.scene.ugv_pose(*POSE))
    return UgvDetection(corners=px, present=np.ones(4, bool), inferred=np.zeros(4, bool),
                        scores=np.ones(4), score=1.0)


def run(system: RecoverySystem, pattern, t0: float = RATE, **kw) -> list[State]:
    """One frame per RATE from ``t0``: a detection where ``pattern`` is 1, none where 0."""
    det = detection(system)
    return [system.step_detection(det if seen else None, t0 + RATE * k, **kw).state
            for k, seen in enumerate(pattern)]


def test_an_intermittent_detector_gets_the_ugv_moving():
    pattern = [1, 1, 0, 1, 0, 1, 1]               # 5 detections in 7 frames
    system = make_system()
    states = run(system, pattern)
    assert states[-1] is State.APPROACH and State.APPROACH not in states[:-1]
    assert "5 of the last 8 frames" in system.supervisor.transitions[-1].reason
    # the rule before 2026-12-25 (in a row): the same frames leave it acquiring
    assert run(make_system(max_misses=0), pattern)[-1] is State.ACQUIRE


def test_scattered_detections_never_confirm():
    states = run(make_system(), [1, 0, 0] * 20)   # 1 frame in 3, for 6 s
    assert State.APPROACH not in states and states[-1] is State.ACQUIRE


def test_a_broken_off_acquisition_starts_again_from_nothing():
    system = make_system()
    assert run(system, [1, 1, 1, 1])[-1] is State.ACQUIRE
    det = detection(system)
    assert system.step_detection(det, 0.5, link_ok=False).state is State.WAIT
    states = run(system, [1, 1, 1, 1, 1], t0=0.6)
    assert states[:4] == [State.ACQUIRE] * 4      # the 4 detections before WAIT do not count
    assert states[4] is State.APPROACH
