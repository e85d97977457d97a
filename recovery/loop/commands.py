"""The command mapping: the system's track command for a tick, and its TRACK_CMD mode on CAN.

One type from guidance to CAN: :class:`guidance.controller.TrackCommand`. While the supervisor
lets the vehicle move, the system sends the controller's command (a stop with reason "docked"
once DOCKED); in every other state a stop whose reason is the state's name in lower case
("calibrate", "wait", "hold", ...). :func:`track_mode` maps a command's mode to the CAN
protocol's :class:`~recovery.can.protocol.TrackMode`, and :func:`send_command` hands a command
to a :class:`~recovery.can.link.CommandLink`.
"""

from __future__ import annotations

from typing import Any

from guidance.controller import MODE_DRIVE, MODE_STOP, TrackCommand
from recovery.loop.supervisor_input import docked_input
from recovery.supervisor import State, SupervisorInput

__all__ = ["MODE_DRIVE", "MODE_STOP", "TrackCommand", "decide", "guidance_ok", "moving_command",
           "send_command", "state_stop", "track_mode"]


def decide(supervisor: Any, controller: Any, inp: SupervisorInput, state5: Any
           ) -> tuple[State, TrackCommand, bool]:
    """One control tick: the supervisor's new state for ``inp``, the command, and whether
    guidance is still fine (the next tick's ``guidance_ok``). ``state5``: the estimate's
    (x, y, yaw, v, omega) in F^W, None without a track.

    The controller re-plans (``reset``) on entering RETRY and on leaving the moving states; it
    steps only while the state lets the vehicle move and there is an estimate; when it reports
    the UGV docked, the supervisor hears so in the same tick."""
    previous = supervisor.state
    state = supervisor.update(inp)
    if state is State.RETRY and previous is not State.RETRY:
        controller.reset()  # re-plan from here: back to staging, then in again
    if state.moving and state5 is not None:
        cmd = controller.step(inp.t, state5)
        if cmd.docked and state is not State.DOCKED:
            state = supervisor.update(docked_input(inp))
        return state, moving_command(cmd, state, inp.t), guidance_ok(cmd)
    if previous.moving and not state.moving:
        controller.reset()
    return state, state_stop(inp.t, state), True


def moving_command(cmd: TrackCommand, state: State, t: float) -> TrackCommand:
    """The controller's command ``cmd``, or a stop at ``t`` (s) once ``state`` is DOCKED."""
    if state is State.DOCKED:
        return TrackCommand.stop(t, "docked", docked=True)
    return cmd


def state_stop(t: float, state: State) -> TrackCommand:
    """The stop of a state that does not let the vehicle move (reason: the state's name)."""
    return TrackCommand.stop(t, state.value.lower())


def guidance_ok(cmd: TrackCommand) -> bool:
    """False when the controller gave up (a stop without being docked: failures exhausted)."""
    return cmd.status != "stop" or cmd.docked


def track_mode(command: TrackCommand) -> Any:
    """TrackMode.STOP for a stop, TrackMode.DRIVE otherwise (python-can's side, imported here)."""
    from recovery.can.protocol import TrackMode

    return TrackMode.STOP if command.mode == MODE_STOP else TrackMode.DRIVE


def send_command(link: Any, command: TrackCommand, stamp: float | None = None) -> None:
    """Hand ``command`` to a CommandLink (speeds m/s, mode; ``stamp`` on the link's clock)."""
    link.set_command(command.v_left, command.v_right, track_mode(command), stamp=stamp)
