"""recovery.loop.commands: the tick's command and its TRACK_CMD mode."""

from guidance.controller import TrackCommand
from recovery.can.protocol import TrackMode
from recovery.config import load_config
from recovery.loop.commands import (
    decide,
    guidance_ok,
    moving_command,
    send_command,
    state_stop,
    track_mode,
)
from recovery.supervisor import State, Supervisor, SupervisorInput


def test_states_that_do_not_move_stop_with_their_name():
    cmd = state_stop(2.0, State.HOLD)
    assert (cmd.mode, cmd.reason, cmd.v_left, cmd.v_right) == ("stop", "hold", 0.0, 0.0)


def test_the_controllers_command_passes_until_docked():
    cmd = TrackCommand(1.0, 0.2, 0.25, "fallback")
    assert moving_command(cmd, State.APPROACH, 1.0) is cmd
    docked = moving_command(cmd, State.DOCKED, 1.0)
    assert (docked.mode, docked.reason, docked.docked, docked.t) == ("stop", "docked", True, 1.0)


def test_guidance_fails_on_a_stop_that_is_not_docked():
    assert guidance_ok(TrackCommand(0.0, 0.1, 0.1))
    assert guidance_ok(TrackCommand(0.0, 0.0, 0.0, "stop", docked=True))
    assert not guidance_ok(TrackCommand(0.0, 0.0, 0.0, "stop"))


def test_the_can_mode_and_the_link():
    assert track_mode(TrackCommand(0.0, 0.1, 0.1)) is TrackMode.DRIVE
    assert track_mode(TrackCommand.stop(0.0, "hold")) is TrackMode.STOP
    sent = []

    class Link:
        def set_command(self, left, right, mode, stamp=None):
            sent.append((left, right, mode, stamp))

    send_command(Link(), TrackCommand(0.0, 0.1, 0.2), stamp=3.0)
    assert sent == [(0.1, 0.2, TrackMode.DRIVE, 3.0)]


class Controller:
    def __init__(self):
        self.resets, self.steps = 0, 0

    def reset(self):
        self.resets += 1

    def step(self, t, state):
        self.steps += 1
        return TrackCommand(t, 0.3, 0.3)


def test_decide_stops_without_a_track_and_steps_the_controller_with_one():
    sup, ctrl = Supervisor(load_config().supervisor), Controller()
    state, cmd, ok = decide(sup, ctrl, SupervisorInput(t=0.0, calibrated=True, detected=False,
                                                       position_std=None), None)
    assert state is State.WAIT and cmd.reason == "wait" and ok and ctrl.steps == 0
    for k in range(1, 6):  # acquire_frames detections since WAIT: APPROACH
        state, cmd, ok = decide(sup, ctrl, SupervisorInput(
            t=0.1 * k, calibrated=True, detected=True, position_std=0.05),
            (0.0, 3.0, 0.0, 0.0, 0.0))
    assert state is State.APPROACH and cmd.mode == "drive" and ctrl.steps >= 1
