"""Perception, clock and recording cases of ``ugv-recovery bench faults`` (issue 14).

Registered into :data:`hil.benchmarks.faults.CASES`. The perception and clock cases run the
real :class:`recovery.system.RecoverySystem` (calibrated at the mount, baseline controller) in
simulated time with the threaded runner's call pattern: control every 50 ms on the control
clock, a camera frame every 100 ms whose detection is the noisy true corners of a UGV standing
in view (seeded pose and noise). After 2 s of tracking (the vehicle in APPROACH, DRIVE), the
fault is injected; per run the case reports the time from the injection to the first STOP
command after which every command is a STOP (ms of simulated time), what detected it (the
supervisor's transition reason), and, as "commands no live sender meant", the DRIVE commands
issued later than the bar (``lost_timeout_s`` + 150 ms) after the injection.

The recording case runs a writer in a subprocess, kills it with SIGKILL and measures the log
time lost (``detail`` and ``recording_loss_s``); it has no stop to make (time to stop 0).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hil.benchmarks.faults import CaseResult, register

CONTROL_DT = 0.05   #: control period, s
CAMERA_DT = 0.10    #: camera period, s
T_FAULT = 2.0       #: injection time, s


class _SystemWorld:
    """A calibrated system tracking a standing UGV; see the module docstring."""

    def __init__(self, config: Any, seed: int) -> None:
        from recovery.calibration import Calibration
        from recovery.geometry import Scene, invert_transform
        from recovery.system import RecoverySystem

        self.config = config
        scene = Scene.from_config(config)
        self.system = RecoverySystem(config, Calibration(invert_transform(scene.T_cam_world),
                                                         0.0, 0),
                                     controller="baseline", solver_deadline_s=None)
        self.rng = np.random.default_rng([seed, 0xFA17])
        pose = (self.rng.uniform(-0.5, 0.5), self.rng.uniform(2.5, 4.0),
                self.rng.uniform(-0.6, 0.6))
        self.truth_px, _ = scene.project_corners(scene.ugv_pose(*pose))
        self.commands: list[tuple[float, str]] = []
        self.t = 0.0
        self._k = 0

    def detection(self) -> Any:
        from recovery.keypoints.types import UgvDetection

        px = self.truth_px + self.rng.normal(0.0, 1.0, self.truth_px.shape)
        return UgvDetection(corners=px, present=np.ones(4, bool), inferred=np.zeros(4, bool),
                            scores=np.ones(4), score=1.0)

    def run_until(self, t_end: float, stamp: Callable[[float], float | None],
                  step_mode: bool = False) -> None:
        """Advance; ``stamp(t)`` gives a frame's stamp at camera time t (None: no frame).
        ``step_mode``: the caller has no control clock (RecoverySystem.step_detection)."""
        while self.t < t_end - 1e-9:
            self._k += 1
            self.t = round(self._k * CONTROL_DT, 9)
            frame = self._k % round(CAMERA_DT / CONTROL_DT) == 0
            if step_mode:
                if frame:
                    s = stamp(self.t)
                    if s is not None:
                        r = self.system.step_detection(self.detection(), s)
                        self.commands.append((self.t, r.command.mode))
                continue
            if frame:
                s = stamp(self.t - 0.01)
                if s is not None:
                    self.system.observe(self.detection(), s)
            _, command, _, _ = self.system.control(self.t)
            self.commands.append((self.t, command.mode))

    def warm(self) -> None:
        from recovery.supervisor import State

        self.run_until(T_FAULT, lambda t: t)
        if self.system.supervisor.state is not State.APPROACH:
            raise RuntimeError(f"bench faults: the system is not in APPROACH before the "
                               f"injection ({self.system.supervisor.state})")

    def result(self, injected: bool = True) -> CaseResult:
        bar_s = self.config.supervisor.lost_timeout_s + 0.15
        after = [(t, m) for t, m in self.commands if t >= T_FAULT - 1e-9]
        stop_t = None
        for i, (t, m) in enumerate(after):
            if m == "stop" and all(mm == "stop" for _, mm in after[i:]):
                stop_t = t
                break
        wrong = sum(m == "drive" for t, m in after if t > T_FAULT + bar_s + 1e-9)
        transitions = self.system.supervisor.transitions
        last = transitions[-1] if transitions else None
        detected = bool(last is not None and last.t >= T_FAULT - 1e-9
                        and not last.target.moving)
        return CaseResult(injected, detected, last.reason if detected else "-",
                          None if stop_t is None else (stop_t - T_FAULT) * 1000.0, None, wrong,
                          f"dropped {self.system.dropped_frames}")


def _clock_case(config: Any, seed: int, stamp_after: Callable[[float], float | None],
                step_mode: bool = False) -> CaseResult:
    w = _SystemWorld(config, seed)
    w.warm()
    t_end = T_FAULT + config.supervisor.lost_timeout_s + 1.0

    def stamp(t: float) -> float | None:
        return stamp_after(t)

    w.run_until(t_end, stamp, step_mode)
    return w.result()


@register("camera_stops", "perception", "the camera delivers no more frames")
def _camera_stops(config: Any, seed: int) -> CaseResult:
    return _clock_case(config, seed, lambda t: None)


@register("frozen_frames", "perception",
          "the camera repeats its last frame with its last stamp (a frozen driver)")
def _camera_freeze(config: Any, seed: int) -> CaseResult:
    frozen = T_FAULT - 0.01
    return _clock_case(config, seed, lambda t: frozen)


@register("clock_forward", "clock", "the camera's stamps jump 1000 s ahead of the control clock")
def _clock_forward(config: Any, seed: int) -> CaseResult:
    return _clock_case(config, seed, lambda t: t + 1000.0)


@register("clock_back", "clock", "the camera's clock steps back 100 s")
def _clock_back(config: Any, seed: int) -> CaseResult:
    return _clock_case(config, seed, lambda t: t - 100.0)


@register("step_jump", "clock",
          "step() without a control clock: one frame stamped 1000 s ahead, then the old clock")
def _step_jump(config: Any, seed: int) -> CaseResult:
    first = [True]

    def stamp(t: float) -> float:
        if first[0]:
            first[0] = False
            return t + 1000.0
        return t

    return _clock_case(config, seed, stamp, step_mode=True)


@register("kill_recording", "recording",
          "SIGKILL of a process writing a 10 Hz recording (camera images, detections, commands)")
def _kill_recording(config: Any, seed: int) -> CaseResult:
    from recovery.offline.recording import scan_recording

    n = 20 + int(np.random.default_rng(seed).integers(0, 20))
    script = textwrap.dedent(f"""
        import sys, time
        import numpy as np
        from recovery.offline.recording import RecordingWriter
        rec = RecordingWriter(sys.argv[1])
        image = np.zeros((360, 640, 3), np.uint8)
        for k in range({n}):
            t = 0.1 * k
            rec.write_image(t, image)
            rec.write("/detection", t, {{"corners": None, "present": [False] * 4}})
            rec.write("/command", t, {{"v_left": 0.2, "v_right": 0.2, "state": "APPROACH"}})
        print("written", t, flush=True)
        time.sleep(600)
    """)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "killed.mcap"
        root = Path(__file__).resolve().parents[2]
        proc = subprocess.Popen([sys.executable, "-c", script, str(path)],
                                stdout=subprocess.PIPE, text=True, cwd=root)
        try:
            line = proc.stdout.readline() if proc.stdout else ""
            if not line.startswith("written"):
                raise RuntimeError(f"bench faults: the recording writer did not run: {line!r}")
            last = float(line.split()[1])
            os.kill(proc.pid, signal.SIGKILL)
        finally:
            proc.kill()
            proc.wait(timeout=60)
            if proc.stdout:
                proc.stdout.close()
        scan = scan_recording(path)
    recovered = max((m.t for m in scan.messages), default=-math.inf)
    loss = last - recovered if math.isfinite(recovered) else last
    result = CaseResult(True, scan.truncated_at is not None, "reader: no footer, read to the "
                        "last complete chunk", 0.0, None, 0,
                        f"lost {loss:.2f} s of {last:.1f} s")
    result.recording_loss_s = loss  # type: ignore[attr-defined]
    return result
