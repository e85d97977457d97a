"""Monte-Carlo sweeps: seeded conditions, local processes, a Dask cluster, the summary, the CLI."""

from __future__ import annotations

import json

import pytest

from hil.ecu_faults import FaultPlan
from hil.sweep import SweepSpec, run_sweep, sample_params, summarize
from recovery.cli import main

KEYS = {"success_rate", "n", "failures", "time_to_dock_s_median", "lateral_err_cm_p95"}


def test_conditions_are_seeded_and_varied():
    spec = SweepSpec(n=50, seed=7)
    params = [sample_params(spec, i) for i in range(50)]
    assert params == [sample_params(spec, i) for i in range(50)]  # reproducible per run
    assert params[0] != sample_params(SweepSpec(n=50, seed=8), 0)
    assert len({p.seed for p in params}) == 50 and len({p.kind for p in params}) > 2
    for name, (lo, hi) in (("corner_noise_px", spec.corner_noise_px), ("slip", spec.slip),
                           ("dropout_rate", spec.dropout_rate)):
        values = [getattr(p, name) for p in params]
        assert all(lo <= v <= hi for v in values) and max(values) - min(values) > 0.3 * (hi - lo)
    faulted = [p for p in params if p.can_faults is not None]
    assert 5 <= len(faulted) <= 25 and all(isinstance(p.can_faults, FaultPlan) for p in faulted)
    assert all(p.can_faults is None for p in (sample_params(SweepSpec(n=5, can_fault_share=0.0),
                                                            i) for i in range(5)))
    assert all(p.perception == "synthetic" for p in params)


def test_spec_refuses_bad_values():
    with pytest.raises(ValueError, match="n must"):
        SweepSpec(n=0)
    with pytest.raises(ValueError, match="perception"):
        SweepSpec(n=1, perception="lidar")
    with pytest.raises(ValueError, match="slip"):
        SweepSpec(n=1, slip=(0.2, 0.1))
    with pytest.raises(ValueError, match="workers"):
        run_sweep(SweepSpec(n=1), workers=0)


def test_in_process_runs_dock_and_summarize():
    runs = run_sweep(SweepSpec(n=2, seed=0, can_fault_share=0.0), workers=1)
    assert [r["index"] for r in runs] == [0, 1]
    s = summarize(runs)
    assert KEYS <= set(s) and s["n"] == 2
    assert s["success_rate"] == s["docked"] / 2
    assert sum(s["failures"].values()) == 2 - s["docked"]
    assert s["docked"] >= 1  # the default conditions dock
    docked = [r for r in runs if r["docked"]]
    assert all(abs(r["lateral_err_cm"]) <= 3.0 and abs(r["yaw_err_deg"]) <= 2.0 for r in docked)
    assert s["time_to_dock_s_median"] > 0 and s["lateral_err_cm_p95"] <= 3.0


def test_summary_counts_failures():
    base = {"time_s": 10.0, "lateral_err_cm": 1.0, "yaw_err_deg": 0.5, "can_faults": False,
            "cpu_s": 1.0}
    runs = [{**base, "index": 0, "docked": True, "reason": "docked"},
            {**base, "index": 1, "docked": False, "reason": "abort", "lateral_err_cm": 40.0},
            {**base, "index": 2, "docked": False, "reason": "abort", "can_faults": True},
            {**base, "index": 3, "docked": False, "reason": "timeout in HOLD", "time_s": None,
             "lateral_err_cm": None, "yaw_err_deg": None}]
    s = summarize(runs)
    assert s["success_rate"] == 0.25 and s["failures"] == {"abort": 2, "timeout in HOLD": 1}
    assert s["time_to_dock_s_median"] == 10.0 and s["lateral_err_cm_p95"] > 30.0
    assert s["lateral_err_cm_p95_docked"] == 1.0 and s["can_fault_success_rate"] == 0.0
    with pytest.raises(ValueError, match="no runs"):
        summarize([])


def test_local_process_pool():
    spec = SweepSpec(n=2, seed=3, max_time_s=2.0)
    runs = run_sweep(spec, workers=2)
    assert [r["index"] for r in runs] == [0, 1]
    assert [r["seed"] for r in runs] == [sample_params(spec, i).seed for i in range(2)]
    # 2 s is too short to dock from 2.5-7 m: these runs time out, and say where.
    assert all(not r["docked"] and r["reason"].startswith("timeout") for r in runs)
    assert all(r["start"] is not None and 2.4 < r["start"][1] < 7.1 for r in runs)


def test_dask_local_cluster():
    from dask import distributed
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        spec = SweepSpec(n=2, seed=3, max_time_s=2.0)
        runs = run_sweep(spec, scheduler=cluster.scheduler_address)
    assert [r["seed"] for r in runs] == [sample_params(spec, i).seed for i in range(2)]
    assert all(r["reason"].startswith("timeout") for r in runs)


def test_cli_last_line_is_the_summary(capsys):
    assert main(["sweep", "--n", "2", "--workers", "1", "--seed", "3", "--max-time", "2",
                 "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    summary = json.loads(lines[-1])
    assert KEYS <= set(summary) and summary["n"] == 2 and summary["success_rate"] == 0.0
    assert sum(summary["failures"].values()) == 2
    assert len([ln for ln in lines if ln.startswith("[")]) == 2
    assert main(["sweep", "--n", "0"]) == 2
