"""``ugv-recovery sweep --n N [--workers K] [--seed S] [--perception rendered|synthetic]
[--scheduler ADDRESS] [--json]``: Monte-Carlo closed-loop recovery runs.

Each run is a full closed loop on the simulated world (system -> CAN on a virtual bus ->
simulated ECU -> plant) under conditions drawn from the sweep seed and the run index: start pose,
camera mount error, scene kind and lighting, corner noise/outliers/dropouts, track slip, and CAN
faults in a share of runs (see :mod:`hil.sweep`). Prints one line per run, a summary, and with
--json one JSON object as the last line: success_rate, n, failures (reason -> count),
time_to_dock_s_median, lateral_err_cm_p95 and more.

Runs go to K local processes (one: in this process). ``--scheduler tcp://HOST:8786`` sends them
to a Dask distributed cluster instead (start one with ``dask scheduler`` and ``dask worker
tcp://HOST:8786 --nthreads 1`` on each machine; the workers need this package installed).
``--runs-out runs.jsonl`` keeps every run's conditions and outcome.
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
    p.add_argument("--n", type=int, default=20, help="runs (default 20)")
    p.add_argument("--workers", type=int, default=2, help="local processes (default 2)")
    p.add_argument("--seed", type=int, default=0, help="sweep seed (default 0)")
    p.add_argument("--perception", choices=("rendered", "synthetic"), default="synthetic",
                   help="noisy true corners (default) or rendered frames + ONNX detector")
    p.add_argument("--tracker", choices=("ekf", "smoother"), default="ekf")
    p.add_argument("--controller", choices=("mpc", "baseline"), default="mpc")
    p.add_argument("--can-fault-share", type=float, default=0.3,
                   help="share of runs with CAN faults (default 0.3)")
    p.add_argument("--max-time", type=float, default=60.0,
                   help="simulated seconds per run after calibration (default 60)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask distributed scheduler address (default: local processes)")
    p.add_argument("--runs-out", type=Path, default=None, help="write every run as JSON lines")
    p.add_argument("--config", type=Path, default=None, help="configuration TOML")
    p.add_argument("--json", action="store_true", help="one JSON object on the last line")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    import logging

    from hil.sweep import SweepSpec, run_sweep, summarize
    from recovery.config import ConfigError, load_config

    def fail(message: str) -> int:
        print(f"ugv-recovery sweep: {message}", file=sys.stderr)
        return 2

    try:
        load_config(args.config)  # fail here, not in every worker
        spec = SweepSpec(n=args.n, seed=args.seed, perception=args.perception,
                         tracker=args.tracker, controller=args.controller,
                         can_fault_share=args.can_fault_share, max_time_s=args.max_time)
        if args.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {args.workers}")
    except (ConfigError, ValueError) as exc:
        return fail(str(exc))
    if args.perception == "rendered":
        from recovery.components import make_detector
        try:  # the detector must load before any run needs it
            make_detector(load_config(args.config))
        except Exception as exc:
            return fail(f"--perception rendered: cannot load the detector: {exc}")
    if not getattr(args, "verbose", False):  # one line per run, not the system's own log
        logging.getLogger().setLevel(logging.WARNING)
    where = f"Dask cluster {args.scheduler}" if args.scheduler else \
        f"{args.workers} local process{'es' if args.workers > 1 else ''}"
    print(f"sweep: {args.n} {args.perception} runs, seed {args.seed}, {args.tracker}/"
          f"{args.controller}, on {where}", flush=True)
    count = 0

    def on_done(r: dict) -> None:
        nonlocal count
        count += 1
        start = r.get("start")
        where = "" if start is None else f" from ({start[0]:+.2f}, {start[1]:.2f}) m " \
                                          f"{start[2]:+.0f} deg"
        errs = "" if r["lateral_err_cm"] is None else \
            f" lat {r['lateral_err_cm']:+.2f} cm yaw {r['yaw_err_deg']:+.2f} deg"
        t = "" if r["time_s"] is None else f" {r['time_s']:.1f} s"
        print(f"[{count:4d}/{args.n}] run {r['index']:4d} seed {r['seed']:10d} "
              f"{'DOCKED' if r['docked'] else 'FAILED (' + r['reason'] + ')'}{t}{errs}{where}"
              f"{' can-faults' if r['can_faults'] else ''}", flush=True)

    try:
        runs = run_sweep(spec, workers=args.workers, scheduler=args.scheduler,
                         config_path=None if args.config is None else str(args.config),
                         on_done=on_done)
    except OSError as exc:
        return fail(f"cannot reach the workers: {exc}")
    summary = summarize(runs)
    summary.update(seed=args.seed, perception=args.perception, tracker=args.tracker,
                   controller=args.controller)
    if args.runs_out is not None:
        try:
            args.runs_out.write_text("".join(json.dumps(r) + "\n" for r in runs))
        except OSError as exc:
            return fail(f"cannot write --runs-out {args.runs_out}: {exc.strerror}")
    print(f"success {summary['docked']}/{summary['n']} = {100 * summary['success_rate']:.1f} %; "
          f"time to dock median {summary['time_to_dock_s_median']} s; final lateral error p95 "
          f"{summary['lateral_err_cm_p95']} cm, yaw p95 {summary['yaw_err_deg_p95']} deg")
    for reason, k in summary["failures"].items():
        print(f"  failed {k:3d}x: {reason}")
    if args.json:
        sys.stdout.flush()
        print(json.dumps(summary, sort_keys=True))
    return 0
