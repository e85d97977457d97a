"""Monte-Carlo sweeps of closed-loop recovery runs (:class:`hil.scenario.Scenario`).

Run ``i`` of a sweep with seed ``S`` draws its conditions from ``numpy.random.default_rng([S, i])``
(:func:`sample_params`), so any run can be re-run alone from (S, i):

- start pose: 2.5-7 m in front of the frame, in view, any heading (the scenario's own draw from
  the run seed), and the camera mount error that the calibration has to absorb;
- scene kind (ground texture) and, through the run seed, the scene's lighting, livery and camera
  response (rendered perception; synthetic perception ignores them);
- corner noise (px), outlier and dropout rates (synthetic perception);
- nominal longitudinal slip of the tracks and its terrain noise;
- CAN faults (:class:`hil.ecu_faults.FaultPlan` on the ECU's receive path) in a share of runs:
  dropped, duplicated, corrupted and delayed frames (5-30 ms, each id kept in order as on a
  bus), and sometimes a silent window that trips the heartbeat watchdog.

Runs go to local processes (``concurrent.futures.ProcessPoolExecutor``; in this process with one
worker) or to a Dask distributed cluster (``scheduler`` = its address). :func:`summarize` gives
the success rate, failure reasons, time to dock and the final errors.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.scenario import ScenarioParams

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep draws from (ranges are uniform ``(low, high)``).

    Attributes:
        n: number of runs. seed: the sweep seed. perception, tracker, controller: as in
            :class:`~hil.scenario.ScenarioParams`.
        corner_noise_px, outlier_rate, dropout_rate: synthetic perception noise ranges.
        slip: nominal longitudinal track slip range; terrain_slip_sigma: its terrain noise range.
        can_fault_share: share of runs with CAN faults; silent_share: share of those that also
            get one silent window (no frames either way) of ``silent_s`` seconds.
        max_time_s: per-run time budget after calibration (simulated s).
    """

    n: int
    seed: int = 0
    perception: str = "synthetic"
    tracker: str = "ekf"
    controller: str = "mpc"
    corner_noise_px: tuple[float, float] = (0.8, 2.5)
    outlier_rate: tuple[float, float] = (0.0, 0.05)
    dropout_rate: tuple[float, float] = (0.0, 0.15)
    slip: tuple[float, float] = (0.0, 0.08)
    terrain_slip_sigma: tuple[float, float] = (0.0, 0.02)
    can_fault_share: float = 0.3
    silent_share: float = 0.3
    silent_s: tuple[float, float] = (0.2, 1.0)
    max_time_s: float = 60.0

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ValueError(f"n must be >= 1, got {self.n}")
        if self.perception not in ("rendered", "synthetic"):
            raise ValueError(f"perception must be 'rendered' or 'synthetic', got "
                             f"{self.perception!r}")
        for name in ("can_fault_share", "silent_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)!r}")
        for name in ("corner_noise_px", "outlier_rate", "dropout_rate", "slip",
                     "terrain_slip_sigma", "silent_s"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
                raise ValueError(f"{name} must be a range 0 <= low <= high, got {(lo, hi)!r}")


def sample_params(spec: SweepSpec, i: int) -> ScenarioParams:
    """The conditions of run ``i`` (deterministic in ``spec.seed`` and ``i``)."""
    from hil.ecu_faults import FaultPlan
    from hil.render.textures import SCENE_KINDS

    rng = np.random.default_rng([spec.seed, i])
    run_seed = int(rng.integers(0, 2**31 - 1))

    def u(r: tuple[float, float]) -> float:
        return float(rng.uniform(*r))

    kind = str(SCENE_KINDS[int(rng.integers(len(SCENE_KINDS)))])
    noise, outliers, dropouts = u(spec.corner_noise_px), u(spec.outlier_rate), \
        u(spec.dropout_rate)
    slip, terrain = u(spec.slip), u(spec.terrain_slip_sigma)
    faults = None
    if rng.random() < spec.can_fault_share:
        silent: tuple[tuple[float, float], ...] = ()
        if rng.random() < spec.silent_share:
            t0 = float(rng.uniform(3.0, 15.0))
            silent = ((t0, t0 + u(spec.silent_s)),)
        faults = FaultPlan(drop=float(rng.uniform(0, 0.05)),
                           duplicate=float(rng.uniform(0, 0.02)),
                           corrupt=float(rng.uniform(0, 0.01)),
                           delay=float(rng.uniform(0, 0.05)),
                           delay_s=float(rng.uniform(0.005, 0.03)), silent=silent,
                           seed=run_seed)
    return ScenarioParams(seed=run_seed, kind=kind, perception=spec.perception,
                          tracker=spec.tracker, controller=spec.controller,
                          corner_noise_px=noise, outlier_rate=outliers, dropout_rate=dropouts,
                          slip=slip, terrain_slip_sigma=terrain, can_faults=faults,
                          max_time_s=spec.max_time_s)


_CONFIGS: dict[str | None, Any] = {}
_DETECTOR: list[Any] = []


def _worker_config(config_path: str | None) -> Any:
    from recovery.config import load_config

    if config_path not in _CONFIGS:
        _CONFIGS[config_path] = load_config(config_path)
    return _CONFIGS[config_path]


def run_one(index: int, params: ScenarioParams, config_path: str | None = None
            ) -> dict[str, Any]:
    """One run: its conditions and outcome as a JSON-friendly dict (errors become a reason).

    Keys: index, seed, docked, reason, time_s, lateral_err_cm, yaw_err_deg, detection_rate,
    calibration_error_cm, start (x m, y m, yaw deg), kind, corner_noise_px, slip, can_faults,
    silent, rearms (re-arm requests of the carrier's policy; outcome "re-armed" counted in
    rearms_granted), cpu_s.
    """
    from hil.scenario import Scenario

    cpu0 = time.process_time()
    out: dict[str, Any] = {
        "index": index, "seed": params.seed, "kind": params.kind,
        "corner_noise_px": round(params.corner_noise_px, 3), "slip": round(params.slip, 4),
        "can_faults": params.can_faults is not None,
        "silent": bool(params.can_faults is not None and params.can_faults.silent)}
    try:
        config = _worker_config(config_path)
        detector = None
        if params.perception == "rendered":
            if not _DETECTOR:
                from recovery.components import make_detector
                _DETECTOR.append(make_detector(config))
            detector = _DETECTOR[0]
        result = Scenario(config, params, detector=detector).run()
    except Exception as exc:  # a crash is a failed run with its reason, not a lost sweep
        log.exception("run %d (seed %d) failed", index, params.seed)
        out.update(docked=False, reason=f"error: {type(exc).__name__}: {exc}"[:120],
                   time_s=None, lateral_err_cm=None, yaw_err_deg=None, detection_rate=None,
                   calibration_error_cm=None, start=None, rearms=None, rearms_granted=None)
    else:
        start = next((f.true_pose for f in result.frames if f.true_pose != (0.0, 0.0, 0.0)),
                     None)
        out.update(docked=bool(result.docked), reason=result.reason,
                   time_s=round(result.time_s, 2),
                   lateral_err_cm=round(result.lateral_err_cm, 3),
                   yaw_err_deg=round(result.yaw_err_deg, 3),
                   detection_rate=round(result.detection_rate, 3),
                   calibration_error_cm=None if not math.isfinite(result.calibration_error_cm)
                   else round(result.calibration_error_cm, 2),
                   start=None if start is None else
                   [round(start[0], 3), round(start[1], 3), round(math.degrees(start[2]), 1)],
                   rearms=len(result.rearms),
                   rearms_granted=sum(a["outcome"] == "re-armed" for a in result.rearms))
    out["cpu_s"] = round(time.process_time() - cpu0, 2)
    return out


def summarize(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Success rate, failure reasons, time to dock and final errors of finished runs.

    ``lateral_err_cm_p95`` / ``yaw_err_deg_p95``: 95th percentile of the absolute final error
    over every run that ended with a pose (docked or not); ``..._docked``: over docked runs only.
    ``time_to_dock_s_*``: simulated seconds from placement to docked at rest, docked runs only.
    """
    n = len(runs)
    if n == 0:
        raise ValueError("summarize: no runs")
    docked = [r for r in runs if r["docked"]]
    failures = Counter(r["reason"] for r in runs if not r["docked"])

    def stat(values: Iterable[float | None], fn: Callable[[np.ndarray], float]) -> float | None:
        arr = np.array([abs(v) for v in values if v is not None], dtype=float)
        return round(float(fn(arr)), 3) if arr.size else None

    def p95(a: np.ndarray) -> float:
        return float(np.percentile(a, 95))

    return {
        "n": n, "docked": len(docked), "success_rate": round(len(docked) / n, 4),
        "failures": dict(sorted(failures.items(), key=lambda kv: (-kv[1], kv[0]))),
        "failed_runs": {str(r["index"]): r["reason"] for r in runs if not r["docked"]},
        "time_to_dock_s_median": stat((r["time_s"] for r in docked), np.median),
        "time_to_dock_s_p95": stat((r["time_s"] for r in docked), p95),
        "lateral_err_cm_p95": stat((r["lateral_err_cm"] for r in runs), p95),
        "yaw_err_deg_p95": stat((r["yaw_err_deg"] for r in runs), p95),
        "lateral_err_cm_p95_docked": stat((r["lateral_err_cm"] for r in docked), p95),
        "yaw_err_deg_p95_docked": stat((r["yaw_err_deg"] for r in docked), p95),
        "can_fault_runs": sum(bool(r["can_faults"]) for r in runs),
        "can_fault_success_rate": (round(sum(r["docked"] for r in runs if r["can_faults"])
                                         / max(1, sum(bool(r["can_faults"]) for r in runs)), 4)),
        "rearms": sum(r.get("rearms") or 0 for r in runs),
        "rearm_runs": sum(bool(r.get("rearms")) for r in runs),
        "cpu_s_per_run_median": stat((r["cpu_s"] for r in runs), np.median),
    }


def run_sweep(spec: SweepSpec, workers: int = 1, scheduler: str | None = None,
              config_path: str | None = None,
              on_done: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """All runs of ``spec``, in index order.

    ``workers == 1`` runs them in this process; more uses that many local processes; a
    ``scheduler`` address ("tcp://host:8786") submits them to a Dask distributed cluster
    instead (``workers`` is then ignored: the cluster decides). ``on_done`` sees each finished
    run (for progress).
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    jobs = [(i, sample_params(spec, i)) for i in range(spec.n)]
    runs: list[dict[str, Any]] = []

    def done(r: dict[str, Any]) -> None:
        runs.append(r)
        if on_done is not None:
            on_done(r)

    if scheduler is not None:
        from dask.distributed import Client, as_completed

        with Client(scheduler, timeout=30) as client:
            futures = [client.submit(run_one, i, p, config_path, pure=False,
                                     key=f"ugv-sweep-{spec.seed}-{i}-{time.monotonic_ns()}")
                       for i, p in jobs]
            for fut in as_completed(futures):
                done(fut.result())
    elif workers == 1:
        for i, p in jobs:
            done(run_one(i, p, config_path))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures import as_completed as cf_completed

        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = [pool.submit(run_one, i, p, config_path) for i, p in jobs]
            for fut in cf_completed(futures):
                done(fut.result())
    return sorted(runs, key=lambda r: r["index"])
