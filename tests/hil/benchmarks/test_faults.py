"""`ugv-recovery bench faults` (CAN part): the campaign runs, meets its bars, and is a list of
cases another fault family can extend. Simulated time: no wall-clock dependence."""

from __future__ import annotations

import argparse
import json

from hil.benchmarks import faults


def test_the_can_campaign_meets_its_bars(capsys) -> None:
    args = argparse.Namespace(seed=0, runs=1, only=None, config=None, json=True)
    figures = faults.run(args)
    assert figures["wrong_commands_applied"] == 0
    assert figures["faults_detected"] == 1.0
    assert figures["max_time_to_stop_ms_can"] <= 150.0
    assert figures["bars_met"]
    names = set(figures["cases"])
    assert {"second_sender", "stale_burst", "bus_off", "remote_closed", "delayed_frames",
            "flood", "link_cut", "future_stamp"} <= names
    json.dumps(figures)   # the last line of --json must serialise
    out = capsys.readouterr().out
    assert "second_sender" in out and "wrong commands applied: 0" in out


def test_the_campaign_is_a_list_of_cases_that_is_easy_to_extend(monkeypatch) -> None:
    def fake(config, seed):
        return faults.CaseResult(True, True, "test", 10.0, 20.0, 0, "")

    monkeypatch.setattr(faults, "CASES", list(faults.CASES))
    faults.register("camera_freeze", "perception", "a test case")(fake)
    args = argparse.Namespace(seed=0, runs=2, only=["camera_freeze"], config=None)
    figures = faults.run(args)
    assert figures["cases"]["camera_freeze"]["runs"] == 2
    assert figures["max_time_to_stop_ms_perception"] == 10.0
