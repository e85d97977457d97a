"""``ugv-recovery tune REC... --trials N [--storage URL]``: tune tracker noise on recordings.

Optuna (TPE, seeded) searches the trackers' noise parameters (noise.corner_sigma_px,
accel_sigma, yaw_accel_sigma, slip_sigma, gate_probability; tracker.lag_s for the smoother) by
replaying the training recordings (see ``ugv-recovery replay``); the score is position RMSE (cm)
+ yaw RMSE (deg) + |ln(NEES/3)|, lower is better. The last ``--holdout`` recordings (default a
quarter, at least one when there are two or more) are not tuned on: the default and the tuned
values are both scored on them, and the gain is printed. The best values are written to --out as
TOML sections that replace the same sections of a configuration file.

Sharing one study between workers (on one machine or several): give every worker the same RDB
storage URL and study name, e.g. on each machine

    ugv-recovery tune runs/*.mcap --trials 50 --storage postgresql://tune@db/optuna --study noise1

(``sqlite:///tune.db`` for workers sharing a disk). Trials add up in the one study; each worker
prints the best of all trials so far. The study is in memory without --storage.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction, name: str,
               help_text: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_text, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recordings", type=Path, nargs="+", help="MCAP recordings of runs")
    p.add_argument("--trials", type=int, default=50, help="trials this worker runs (default 50)")
    p.add_argument("--tracker", choices=("ekf", "smoother"), default=None,
                   help="tracker to tune (default: the configuration's)")
    p.add_argument("--storage", default=None,
                   help="Optuna RDB storage URL shared by workers (default: in memory)")
    p.add_argument("--study", default=None, help="study name (default ugv-recovery-TRACKER)")
    p.add_argument("--holdout", type=int, default=None,
                   help="recordings held out for the gain (default: a quarter, >= 1 if >= 2)")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    p.add_argument("--consistency-weight", type=float, default=1.0,
                   help="weight of |ln(NEES/3)| in the score (default 1)")
    p.add_argument("--out", type=Path, default=Path("tuned.toml"),
                   help="TOML snippet with the best values (default tuned.toml)")
    p.add_argument("--config", type=Path, default=None, help="configuration TOML")
    p.add_argument("--json", action="store_true", help="one JSON object on the last line")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from recovery.config import ConfigError, load_config
    from recovery.offline.replay import RecordingError, load_recording
    from recovery.offline.tuning import evaluate, toml_snippet, tune

    def fail(message: str) -> int:
        print(f"ugv-recovery tune: {message}", file=sys.stderr)
        return 2

    if args.trials < 1:
        return fail(f"--trials must be >= 1, got {args.trials}")
    try:
        config = load_config(args.config)
        recordings = [load_recording(p) for p in args.recordings]
    except (ConfigError, RecordingError) as exc:
        return fail(str(exc))
    tracker = args.tracker or config.tracker.kind
    n = len(recordings)
    holdout = (max(1, n // 4) if n >= 2 else 0) if args.holdout is None else args.holdout
    if not 0 <= holdout < n:
        return fail(f"--holdout must be in [0, {n - 1}] for {n} recordings, got {holdout}")
    train, held = recordings[:n - holdout], recordings[n - holdout:]
    try:
        result = tune(train, config, tracker, args.trials, storage=args.storage,
                      study_name=args.study, seed=args.seed,
                      consistency_weight=args.consistency_weight)
    except ImportError as exc:
        return fail(f"--storage {args.storage!r} needs a database driver: {exc}")
    except (ValueError, RuntimeError) as exc:
        return fail(str(exc))
    except Exception as exc:  # the RDB layer (SQLAlchemy) has its own error types
        if args.storage is None or "sqlalchemy" not in type(exc).__module__:
            raise
        return fail(f"--storage {args.storage!r}: {type(exc).__name__}: {exc}")
    scored_on = held if held else train
    label = "held-out" if held else "training (no held-out recordings)"
    default = evaluate(scored_on, config, tracker, None, args.consistency_weight)
    tuned = evaluate(scored_on, config, tracker, result.best, args.consistency_weight)
    gain = 100.0 * (default.objective - tuned.objective) / default.objective \
        if default.objective > 0 else 0.0
    header = [f"ugv-recovery tune: {tracker}, {result.trials} trials in study "
              f"{result.study.study_name!r}, {len(train)} training recordings",
              f"{label} score {default.objective:.3f} (defaults) -> {tuned.objective:.3f} "
              f"(tuned), {gain:+.1f} %"]
    snippet = toml_snippet(config, result.best, header)
    try:
        args.out.write_text(snippet, encoding="utf-8")
    except OSError as exc:
        return fail(f"cannot write --out {args.out}: {exc.strerror}")
    print(snippet)
    print(f"{'on ' + label:40s} {'score':>8s} {'pos cm':>7s} {'yaw deg':>7s} {'NEES':>7s} "
          f"{'NIS/dof':>7s}")
    for name, e in (("defaults", default), ("tuned", tuned)):
        print(f"{name:40s} {e.objective:8.3f} {e.position_rmse_cm:7.2f} {e.yaw_rmse_deg:7.2f} "
              f"{e.nees_mean:7.2f} {e.nis_per_dof:7.2f}")
    print(f"gain {gain:+.1f} % on {len(scored_on)} {label} recording(s); wrote {args.out}")
    if args.json:
        sys.stdout.flush()
        print(json.dumps({"tracker": tracker, "trials": result.trials,
                          "study": result.study.study_name, "train": len(train),
                          "holdout": len(held), "best": result.best,
                          "best_train_score": round(result.best_value, 4),
                          "default": default.as_dict(), "tuned": tuned.as_dict(),
                          "gain_percent": round(gain, 2), "out": str(args.out)}, sort_keys=True))
    return 0
