"""Probe: one run of a rendered-perception sweep, to look at a failure on its own (the 40-run
sweep of ``ugv-recovery sweep --perception rendered --n 40 --seed SEED``, run INDEX, with the
configuration CONFIG: e.g. ``runs/cfg/<name>.toml`` that ``tools/protocol.py sweep`` writes);
prints the run's record (``hil.sweep.run_one``) as one JSON line; not part of the library::

    python tools/probes/sweep_run.py INDEX SEED [CONFIG]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))   # the library, from a checkout

from hil.sweep import SweepSpec, run_one, sample_params  # noqa: E402

KEYS = ("index", "seed", "docked", "reason", "time_s", "detection_rate", "lateral_err_cm",
        "yaw_err_deg", "start", "kind")


def main(index: int, seed: int, config: str | None = None) -> None:
    spec = SweepSpec(n=40, seed=seed, perception="rendered")
    if not 0 <= index < spec.n:
        raise SystemExit(f"INDEX must be 0..{spec.n - 1}, got {index}")
    record = run_one(index, sample_params(spec, index), config)
    print(json.dumps({k: record[k] for k in KEYS if k in record}))


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), *sys.argv[3:4])
