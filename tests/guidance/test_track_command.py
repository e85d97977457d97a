"""TrackCommand: the one command type from guidance to the CAN link (mode, stop, reason)."""

import math

import pytest

from guidance.controller import MODE_DRIVE, MODE_STOP, TrackCommand
from guidance.factory import make_controller


def test_mode_follows_the_status():
    assert TrackCommand(0.0, 0.2, 0.3).mode == MODE_DRIVE == "drive"
    assert TrackCommand(0.0, 0.2, 0.3, status="fallback").mode == MODE_DRIVE
    assert TrackCommand(0.0, 0.0, 0.0, status="stop").mode == MODE_STOP == "stop"


def test_a_system_stop_carries_its_reason():
    cmd = TrackCommand.stop(1.5, "hold")
    assert (cmd.t, cmd.v_left, cmd.v_right, cmd.status, cmd.mode, cmd.reason, cmd.docked) == (
        1.5, 0.0, 0.0, "stop", "stop", "hold", False)
    assert TrackCommand.stop(2.0, "docked", docked=True).docked
    assert math.isnan(TrackCommand.stop(math.nan, "no time yet").t)


def test_the_controllers_commands_have_no_reason():
    ctrl = make_controller("baseline")
    cmd = ctrl.step(0.0, (0.0, 3.0, 0.0, 0.0, 0.0))
    assert isinstance(cmd, TrackCommand) and cmd.reason == "" and cmd.mode == MODE_DRIVE


def test_invalid_commands_are_refused():
    with pytest.raises(ValueError, match="status"):
        TrackCommand(0.0, 0.0, 0.0, status="hold")
    with pytest.raises(ValueError, match="finite"):
        TrackCommand(0.0, math.inf, 0.0)
