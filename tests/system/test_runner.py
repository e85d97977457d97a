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
    system = RecoverySystem(config, solver_deadline_s=None)  # no wall-clock deadline in tests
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
    system = RecoverySystem(load_config(), solver_deadline_s=None)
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


def _tracking_system():
    """A calibrated system whose detector always sees the UGV standing at (0.4, 3.0, 0.3), and
    whose only way to lose the track is the supervisor's lost_timeout_s (a position-std limit
    far out of reach)."""
    import dataclasses

    from recovery.calibration import Calibration
    from recovery.config import replace
    from recovery.geometry import invert_transform
    from recovery.keypoints.types import DetectionResult, UgvDetection

    config = load_config()
    config = replace(config, supervisor=dataclasses.replace(config.supervisor,
                                                            max_position_std=1e6))
    scene = Scene.from_config(config)
    px, _ = scene.project_corners(scene.ugv_pose(0.4, 3.0, 0.3))
    det = UgvDetection(corners=px, present=np.ones(4, bool), inferred=np.zeros(4, bool),
                       scores=np.ones(4), score=1.0)

    class SeesTheUgv:
        def detect(self, image, roi=None):
            return DetectionResult(ugvs=(det,), image_size=(image.shape[1], image.shape[0]))

    cal = Calibration(invert_transform(scene.T_cam_world), 0.0, 0)
    system = RecoverySystem(config, calibration=cal, controller="baseline",
                            solver_deadline_s=None, detector=SeesTheUgv())
    return system, det


def test_a_camera_that_stops_loses_the_track_at_the_runners_rates():
    """Issue 14, finding 5, on the runner's call pattern in simulated time: frames at 5 Hz,
    control at 20 Hz; the camera stops and the supervisor holds after lost_timeout_s."""
    from recovery.supervisor import State

    system, det = _tracking_system()
    lost = system.config.supervisor.lost_timeout_s
    t_stop, states = 2.0, []
    for k in range(120):                       # 6 s of 20 Hz control ticks
        t = 0.05 * k
        if k % 4 == 0 and t < t_stop:
            system.observe(det, t - 0.01)      # a frame taken just before this tick
        state, command, _, _ = system.control(t)
        states.append((t, state, command))
    moving = [t for t, s, _ in states if s is State.APPROACH]
    assert moving and min(moving) < t_stop, "never left ACQUIRE at the runner's rates"
    held = [t for t, s, _ in states if t > t_stop and not s.moving]
    assert held, "the vehicle never stopped after the camera stopped"
    assert held[0] <= t_stop + lost + 0.15
    assert all(c.mode == "stop" for t, _, c in states if t >= held[0])
    assert "track lost" in system.supervisor.transitions[-1].reason


def test_threaded_runner_holds_when_the_camera_stops():
    """Issue 14, finding 5, through ThreadedRunner's threads: generous waits, no timing
    assumptions beyond 'eventually'."""
    from recovery.supervisor import State

    system, _ = _tracking_system()
    image = np.zeros((360, 640, 3), np.uint8)
    camera_on = threading.Event()
    camera_on.set()
    sent, lock = [], threading.Lock()

    def grab():
        if not camera_on.is_set():
            return None
        time.sleep(0.03)
        return image, time.monotonic()

    def send(cmd):
        with lock:
            sent.append(cmd)

    def wait_for(condition, timeout=60.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not condition():
            time.sleep(0.02)
        return condition()

    with ThreadedRunner(system, grab, send, control_period=0.05) as runner:
        assert wait_for(lambda: system.supervisor.state is State.APPROACH), \
            system.supervisor.transitions
        camera_on.clear()
        assert wait_for(lambda: not system.supervisor.state.moving), "never stopped"
        with lock:
            n = len(sent)
        assert wait_for(lambda: len(sent) > n + 2)     # a few more control ticks
    assert runner.error is None
    assert "track lost" in system.supervisor.transitions[-1].reason
    with lock:
        assert sent[-1].mode == "stop" and sent[-2].mode == "stop"
