"""recovery.loop.supervisor_input: the named staging thresholds and the position std used."""

import math
from types import SimpleNamespace

import pytest

from recovery.components import frame_geometry
from recovery.config import load_config
from recovery.loop.supervisor_input import (
    STAGING_X_TOL_M,
    STAGING_YAW_TOL_RAD,
    dock_signals,
    docked_input,
    supervisor_input,
)
from recovery.supervisor import State


@pytest.fixture(scope="module")
def frame():
    return frame_geometry(load_config())


def est(x=0.0, y=0.6, yaw=0.0, std=0.05):
    return SimpleNamespace(x=x, y=y, yaw=yaw, position_std=std)


def test_the_thresholds_have_their_units():
    assert STAGING_X_TOL_M == 0.10 and STAGING_YAW_TOL_RAD == pytest.approx(math.radians(10))


@pytest.mark.parametrize("x, yaw_deg, y, expected", [
    (0.09, 0.0, 0.6, True), (0.11, 0.0, 0.6, False), (0.0, 9.0, 0.6, True),
    (0.0, 11.0, 0.6, False), (0.0, 0.0, 3.0, False),   # beyond the corridor's span
])
def test_at_staging(frame, x, yaw_deg, y, expected):
    signals = dock_signals(est(x, y, math.radians(yaw_deg)), 0.05, State.APPROACH, frame, False)
    assert signals.at_staging is expected


def test_the_honest_std_counts_only_while_entering(frame):
    whole = est(std=0.2)
    assert dock_signals(whole, 0.05, State.APPROACH, frame, False).position_std == 0.05
    assert dock_signals(whole, 0.05, State.ENTER, frame, False).position_std == 0.2
    assert dock_signals(whole, 0.05, State.DOCKED, frame, False).position_std == 0.2
    assert dock_signals(None, None, State.WAIT, frame, False).position_std is None


def test_an_entry_fault_is_a_rail_crossing_during_enter(frame):
    across = est(x=0.2, y=0.0, yaw=0.0)   # a 0.48 m wide UGV 0.2 m off axis on a 0.65 m frame
    assert dock_signals(across, 0.05, State.ENTER, frame, False).entry_fault
    assert not dock_signals(across, 0.05, State.APPROACH, frame, False).entry_fault


def test_the_input_and_the_docked_tick():
    controller = SimpleNamespace(frame=frame_geometry(load_config()), docked=True)
    inp = supervisor_input(1.0, calibrated=True, detected=True, recent=3, link_ok=True,
                           ugv_fault=False, clock_fault=None, guidance_ok=False,
                           estimate=est(y=0.6), tracked=est(std=0.01), state=State.APPROACH,
                           controller=controller)
    assert (inp.t, inp.docked, inp.at_staging, inp.position_std, inp.guidance_ok,
            inp.recent_detections) == (1.0, True, True, 0.01, False, 3)
    again = docked_input(inp)
    assert again.docked and again.guidance_ok and not again.at_staging and again.t == 1.0
