"""Tune the trackers' noise parameters on recordings with Optuna.

Each trial replays every training recording (:func:`recovery.offline.replay.replay`) with one set of
"section.key" values and scores it (:func:`objective`): position RMSE in cm plus yaw RMSE in
degrees (1 cm ~ 1 deg: both are what docking needs) plus ``consistency_weight`` times
|ln(NEES / 3)| (a covariance that lies costs too: the supervisor and the gates read it), averaged
over the recordings. Lower is better.

The study lives in memory by default. With an RDB storage URL (``sqlite:///tune.db``,
``postgresql://user@host/db``, ...) and a study name, several workers on several machines run
``ugv-recovery tune REC... --trials N --storage URL --study NAME`` at once and share one study
(Optuna's RDB storage): each adds its N trials, and each reports the best of all trials so far.
SQLite suits workers on one machine (or a shared disk); use a server database across machines.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from recovery.config import Config
from recovery.offline.replay import Recording, ReplayMetrics, replay_many

#: What a trial may change: key -> (low, high) sampled log-uniformly. gate_probability is sampled
#: as its miss probability 1 - p, log-uniform in [1e-5, 0.05].
SEARCH_SPACE: dict[str, tuple[float, float]] = {
    "noise.corner_sigma_px": (0.5, 6.0),
    "noise.accel_sigma": (0.05, 3.0),
    "noise.yaw_accel_sigma": (0.05, 5.0),
    "noise.slip_sigma": (0.002, 0.2),
    "noise.gate_probability": (1e-5, 0.05),
}
#: extra key for the fixed-lag smoother
SMOOTHER_SPACE: dict[str, tuple[float, float]] = {"tracker.lag_s": (0.3, 3.0)}

#: objective of a replay that gave nothing to score (no frames, NaN)
FAILED = 1e6


def objective(metrics: Sequence[ReplayMetrics], consistency_weight: float = 1.0) -> float:
    """Mean over recordings of pos RMSE (cm) + yaw RMSE (deg) + w |ln(NEES/3)| (lower better)."""
    if not metrics:
        raise ValueError("objective: no recordings to score")
    values = []
    for m in metrics:
        v = 100.0 * m.position_rmse_m + m.yaw_rmse_deg
        if consistency_weight:
            v += consistency_weight * abs(math.log(max(m.nees_mean, 1e-12) / 3.0))
        values.append(v if math.isfinite(v) else FAILED)
    return float(np.mean(values))


def space_for(tracker: str) -> dict[str, tuple[float, float]]:
    """The search space of ``tracker`` ("ekf" or "smoother")."""
    if tracker not in ("ekf", "smoother"):
        raise ValueError(f"tracker must be 'ekf' or 'smoother', got {tracker!r}")
    return {**SEARCH_SPACE, **(SMOOTHER_SPACE if tracker == "smoother" else {})}


def suggest(trial: Any, space: Mapping[str, tuple[float, float]]) -> dict[str, float]:
    """Draw one set of overrides from an Optuna trial."""
    out = {}
    for key, (lo, hi) in space.items():
        if key == "noise.gate_probability":
            out[key] = 1.0 - trial.suggest_float("noise.gate_miss", lo, hi, log=True)
        else:
            out[key] = trial.suggest_float(key, lo, hi, log=True)
    return out


def overrides_of(params: Mapping[str, float]) -> dict[str, float]:
    """Optuna's stored params of a trial -> config overrides."""
    return {("noise.gate_probability" if k == "noise.gate_miss" else k):
            (1.0 - v if k == "noise.gate_miss" else v) for k, v in params.items()}


@dataclass(frozen=True)
class Evaluation:
    """Objective and mean figures of one parameter set on a set of recordings."""

    objective: float
    position_rmse_cm: float
    yaw_rmse_deg: float
    nees_mean: float
    nis_per_dof: float
    recordings: int

    def as_dict(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else
                    (round(v, 4) if isinstance(v, float) else v))
                for k, v in self.__dict__.items()}


def evaluate(recordings: Sequence[Recording], config: Config, tracker: str,
             overrides: Mapping[str, float] | None = None, consistency_weight: float = 1.0
             ) -> Evaluation:
    """Score ``overrides`` (None: the configuration as is) on ``recordings``."""
    metrics = replay_many(recordings, config, tracker, overrides)

    def mean(name: str, scale: float = 1.0) -> float:
        vals = [getattr(m, name) * scale for m in metrics]
        return float(np.nanmean(vals)) if np.isfinite(vals).any() else math.nan

    return Evaluation(objective(metrics, consistency_weight), mean("position_rmse_m", 100.0),
                      mean("yaw_rmse_deg"), mean("nees_mean"), mean("nis_per_dof"),
                      len(metrics))


@dataclass(frozen=True)
class TuneResult:
    """The best overrides of a study, its value, how many trials it holds, and the study."""

    best: dict[str, float]
    best_value: float
    trials: int
    study: Any


def tune(train: Sequence[Recording], config: Config, tracker: str = "ekf", trials: int = 50,
         storage: str | None = None, study_name: str | None = None, seed: int = 0,
         consistency_weight: float = 1.0) -> TuneResult:
    """Run ``trials`` Optuna trials (TPE, seeded) on ``train``; with ``storage`` (an RDB URL)
    the study is created or joined under ``study_name`` and shared with other workers.

    The first trial of a new study is the configuration's own values, so the best is never worse
    than the defaults on the training recordings.
    """
    import optuna

    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    if not train:
        raise ValueError("tune: no training recordings")
    space = space_for(tracker)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    name = study_name or f"ugv-recovery-{tracker}"
    study = optuna.create_study(
        study_name=name, storage=storage, direction="minimize", load_if_exists=True,
        sampler=optuna.samplers.TPESampler(seed=seed))
    if not study.trials:
        study.enqueue_trial(_defaults_as_params(config, space), skip_if_exists=True)

    def run_trial(trial: optuna.Trial) -> float:
        overrides = suggest(trial, space)
        return objective(replay_many(train, config, tracker, overrides), consistency_weight)

    study.optimize(run_trial, n_trials=trials, catch=(ValueError, RuntimeError))
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not done:
        raise RuntimeError("tune: every trial failed (see the log)")
    return TuneResult(overrides_of(study.best_params), float(study.best_value), len(done), study)


def _defaults_as_params(config: Config, space: Mapping[str, tuple[float, float]]
                        ) -> dict[str, float]:
    """The configuration's values as trial params, clipped into the space."""
    out = {}
    for key, (lo, hi) in space.items():
        section, _, name = key.partition(".")
        value = float(getattr(getattr(config, section), name))
        if key == "noise.gate_probability":
            out["noise.gate_miss"] = float(np.clip(1.0 - value, lo, hi))
        else:
            out[key] = float(np.clip(value, lo, hi))
    return out


def toml_snippet(config: Config, best: Mapping[str, float], header: Sequence[str] = ()) -> str:
    """The sections touched by ``best``, complete (every key, tuned ones replaced), as TOML that
    replaces those sections of a configuration file."""
    import dataclasses

    lines = [f"# {h}" for h in header]
    sections = sorted({k.partition(".")[0] for k in best})
    for section in sections:
        lines.append(f"[{section}]")
        current = getattr(config, section)
        for f in dataclasses.fields(current):
            key = f"{section}.{f.name}"
            value = best.get(key, getattr(current, f.name))
            tag = "  # tuned" if key in best else ""
            if isinstance(value, str):
                lines.append(f'{f.name} = "{value}"{tag}')
            elif isinstance(value, bool):
                lines.append(f"{f.name} = {str(value).lower()}{tag}")
            elif isinstance(value, float):
                lines.append(f"{f.name} = {_fmt(key, value)}{tag}")
            else:
                lines.append(f"{f.name} = {value}{tag}")
        lines.append("")
    return "\n".join(lines)


def _fmt(key: str, value: float) -> str:
    if key.endswith("gate_probability"):
        return f"{value:.6f}"
    return f"{value:.4g}" if "e" not in f"{value:.4g}" else repr(value)
