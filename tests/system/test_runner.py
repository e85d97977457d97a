"""The threaded runner: camera, perception and control at their own rates."""

import threading
import time

import numpy as np

from hil.render import SimulatedCamera
from recovery.config import load_config
from recovery.geometry import Scene
from recovery.runner import ThreadedRunner
from recovery.system import RecoverySystem

#: Generous bound for a condition that any machine reaches; the tests never count what happened
#: in a fixed time (that depends on the machine's speed).
PATIENCE_S = 120.0


def _wait_until(condition, timeout: float = PATIENCE_S, poll: float = 0.01) -> bool:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            return False
        time.sleep(poll)
    return True


def test_control_runs_at_its_own_rate_and_stops_the_vehicle():
    config = load_config()
    scene = Scene.from_config(config)
    camera = SimulatedCamera(scene, seed=1)
    frame = camera.capture(scene.ugv_pose(0.3, 2.0, 0.4)).image
    system = RecoverySystem(config)
    sent, lock = [], threading.Lock()
    start = time.monotonic()

    def grab():
        return frame, time.monotonic() - start

    def send(cmd):
        with lock:
            sent.append(cmd)

    runner = ThreadedRunner(system, grab, send, control_period=0.02,
                            clock=lambda: time.monotonic() - start)
    # The network is made slow on purpose, not by the machine: each perceive returns only once
    # control has sent 2 more commands and the camera has delivered 2 more frames. So whatever
    # the machine's speed, perception is busy while frames arrive and control runs.
    done = threading.Event()
    perceive = system.perceive

    def slow_perceive(image, t):
        commands, frames = runner.commands_sent, runner.frames_seen
        result = perceive(image, t)
        _wait_until(lambda: done.is_set() or (runner.commands_sent >= commands + 2
                                              and runner.frames_seen >= frames + 2))
        return result

    system.perceive = slow_perceive
    seen: dict[str, int] = {}

    def progressed() -> bool:
        if runner.error is not None:
            return True
        if runner.frames_processed >= 2:
            seen.update(processed=runner.frames_processed, frames=runner.frames_seen,
                        commands=runner.commands_sent)
            return True
        return False

    with runner:
        ok = _wait_until(progressed)
        done.set()
    assert ok, "the runner made no progress"
    assert runner.error is None
    assert seen["processed"] >= 2
    # Frames came faster than the network ran: most were dropped, never queued.
    assert seen["frames"] > seen["processed"]
    # Control kept its own rate while perception was busy.
    assert seen["commands"] > seen["processed"]
    assert sent[-1].mode == "stop" and sent[-1].v_left == 0.0 == sent[-1].v_right
    assert all(np.isfinite([c.v_left, c.v_right]).all() for c in sent)


def test_a_failing_camera_stops_the_runner():
    system = RecoverySystem(load_config())
    sent = []

    def grab():
        raise OSError("camera unplugged")

    runner = ThreadedRunner(system, grab, sent.append, control_period=0.01).start()
    assert _wait_until(lambda: runner.error is not None)
    runner.stop()
    assert isinstance(runner.error, OSError)
    assert sent[-1].mode == "stop"


def test_roi_prediction_follows_the_track():
    from recovery.calibration import Calibration
    from recovery.geometry import invert_transform
    from recovery.keypoints.types import UgvDetection

    config = load_config()
    scene = Scene.from_config(config)
    system = RecoverySystem(config, calibration=Calibration(invert_transform(scene.T_cam_world),
                                                            0.0, 0))
    assert system.predicted_corners(0.0) is None  # no track yet
    for i in range(5):
        px, _ = scene.project_corners(scene.ugv_pose(0.5, 3.0, 0.3))
        det = UgvDetection(corners=px, present=np.ones(4, bool), inferred=np.zeros(4, bool),
                           scores=np.ones(4), score=1.0)
        system.observe(det, 0.1 * i)
    predicted = system.predicted_corners(0.5)
    np.testing.assert_allclose(predicted, px, atol=3.0)
