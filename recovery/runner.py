"""A threaded runner: camera, perception and control each at their own rate.

- the camera thread polls ``grab()`` for frames (image, t) and keeps only the newest one;
- the perception thread runs :meth:`RecoverySystem.perceive` on the newest frame (frames that
  arrive while it is busy are dropped, never queued: latency stays one frame);
- the control thread calls :meth:`RecoverySystem.control` every ``control_period`` s and hands
  the command to ``send`` (e.g. ``CommandLink.set_command``), so the vehicle gets fresh commands
  even while perception is slow; when perception stops, the supervisor's track-loss timeout
  stops the vehicle.

Times come from ``clock`` (default ``time.monotonic``); the frame's own timestamp is what the
tracker sees, so frame stamps must be on the same timebase as ``clock``. The system polices the
stamps (:mod:`recovery.system`, "Time discipline"): a frame stamped more than ``max_future_s``
after the last control tick, not after the previous frame, or not finite is dropped and counted,
and a run of ``max_dropped_frames`` such frames holds the vehicle. Each accepted detection counts
once (the control thread consumes it), so when the camera stops delivering, the supervisor's
``lost_timeout_s`` stops the vehicle. Any exception in a thread is kept, stops the runner and
makes the control thread send a STOP.

With a ``rearm`` policy (:class:`recovery.can.rearm.RearmPolicy` on the CommandLink that
``send`` feeds), the control thread ticks it after every command with the mode it just
commanded, so a latched UGV fault is re-armed only while the system commands STOP (the
supervisor's HOLD), never while it wants DRIVE.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from guidance.controller import TrackCommand
from recovery.system import RecoverySystem

log = logging.getLogger(__name__)

Frame = tuple[np.ndarray, float]


class ThreadedRunner:
    """Runs a :class:`RecoverySystem` in three threads (see the module docstring).

    Args:
        system: the system.
        grab: returns the next camera frame ``(image, t)`` or None when there is none yet.
        send: receives every command.
        link_status: returns ``(link_ok, ugv_fault)``; default: always healthy.
        control_period: control period, s.
        camera_poll_s: how often ``grab`` is polled when it returns None, s.
        clock: time source for the control thread, s.
        rearm: optional re-arm policy (``tick(mode)``, e.g. :class:`~recovery.can.rearm.
            RearmPolicy`); ticked after each command with TrackMode.STOP or DRIVE.
    """

    def __init__(self, system: RecoverySystem, grab: Callable[[], Frame | None],
                 send: Callable[[TrackCommand], Any],
                 link_status: Callable[[], tuple[bool, bool]] | None = None,
                 control_period: float = 0.05, camera_poll_s: float = 0.002,
                 clock: Callable[[], float] = time.monotonic, rearm: Any = None) -> None:
        if control_period <= 0 or camera_poll_s <= 0:
            raise ValueError("control_period and camera_poll_s must be > 0")
        self.system, self.grab, self.send = system, grab, send
        self.link_status = link_status or (lambda: (True, False))
        self.control_period, self.camera_poll_s, self.clock = control_period, camera_poll_s, clock
        self.rearm = rearm
        self._newest: Frame | None = None
        self._frame_ready = threading.Condition()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.error: BaseException | None = None
        self.frames_seen = 0
        self.frames_processed = 0
        self.commands_sent = 0

    def start(self) -> ThreadedRunner:
        for name, target in (("camera", self._camera), ("perception", self._perception),
                             ("control", self._control)):
            thread = threading.Thread(target=self._guard(target), name=f"runner-{name}",
                                      daemon=True)
            self._threads.append(thread)
            thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the threads; the last command sent is a STOP."""
        self._stop.set()
        with self._frame_ready:
            self._frame_ready.notify_all()
        for thread in self._threads:
            thread.join(timeout)
        self.send(TrackCommand.stop(self.clock(), "runner stopped"))

    def __enter__(self) -> ThreadedRunner:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _guard(self, target: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            try:
                target()
            except BaseException as exc:  # kept for the caller, and the vehicle stops
                log.exception("runner thread failed")
                self.error = exc
                self._stop.set()
                with self._frame_ready:
                    self._frame_ready.notify_all()
        return run

    def _camera(self) -> None:
        while not self._stop.is_set():
            frame = self.grab()
            if frame is None:
                time.sleep(self.camera_poll_s)
                continue
            with self._frame_ready:
                self._newest = frame
                self.frames_seen += 1
                self._frame_ready.notify()

    def _perception(self) -> None:
        while not self._stop.is_set():
            with self._frame_ready:
                while self._newest is None and not self._stop.is_set():
                    self._frame_ready.wait(0.1)
                frame, self._newest = self._newest, None
            if frame is None:
                continue
            self.system.perceive(frame[0], frame[1])
            self.frames_processed += 1

    def _control(self) -> None:
        if self.rearm is not None:
            from recovery.loop.commands import track_mode  # python-can only with a policy
        next_t = self.clock()
        while not self._stop.is_set():
            link_ok, ugv_fault = self.link_status()
            _, command, _, _ = self.system.control(self.clock(), link_ok, ugv_fault)
            self.send(command)
            self.commands_sent += 1
            if self.rearm is not None:
                self.rearm.tick(track_mode(command))
            next_t += self.control_period
            delay = next_t - self.clock()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = self.clock()
