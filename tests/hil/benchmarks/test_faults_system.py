"""`ugv-recovery bench faults`, perception / clock / recording cases (issue 14): each fault is
detected, the vehicle stops within lost_timeout_s + 150 ms of simulated time, no DRIVE after
that, and a killed recording loses at most 1 s."""

from __future__ import annotations

import argparse
import logging

from hil.benchmarks import faults

SYSTEM_CASES = ["camera_stops", "frozen_frames", "clock_forward", "clock_back", "step_jump",
                "kill_recording"]


def test_system_fault_cases_meet_the_bars():
    logging.disable(logging.WARNING)
    try:
        figures = faults.run(argparse.Namespace(seed=0, runs=1, only=SYSTEM_CASES, config=None))
    finally:
        logging.disable(logging.NOTSET)
    assert figures["faults_detected"] == 1.0
    assert figures["wrong_commands_applied"] == 0
    assert figures["bars_met"]
    assert 0.0 <= figures["recording_loss_max_s"] <= 1.0
    for name in SYSTEM_CASES[:-1]:
        assert figures["cases"][name]["time_to_stop_ms"] <= 1150.0
