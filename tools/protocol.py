"""The transfer protocol of issue 13 as one tool: render its sets, score a model on them, run
its closed-loop sweeps, and tabulate models side by side (recovery/kpnet/MODELS.md, "The
transfer protocol"). A developer's tool, not part of the library::

    python tools/protocol.py render [--part eval|train] [--workers 2]
    python tools/protocol.py score MODEL --name NAME [--jobs 2] [--sets real ho_mount ...]
        [--assembler JSON] [--zoom JSON]
    python tools/protocol.py sweep MODEL --name NAME [--seeds 0 1] [--zoom JSON]
    python tools/protocol.py table NAME [NAME ...]
    python tools/protocol.py compare NAME_A NAME_B [--sets ...]

MODEL is an ONNX path or a shipped name (``star-dr``); every score runs the default
configuration's detector (its second looks) on it, 1 onnxruntime thread (``--assembler``: the
assembly thresholds over the model's own, as ``eval --assembler``; ``--zoom``: the second
looks over the configuration's, as ``eval --zoom``). Sets are rendered into ``runs/data/<set>``
(git-ignored) by the current renderer, whose version each COCO file records; a set already
there is kept. The paper-family sets keep the names they were first drawn under
(``paper80_r12_941``: renderer 12, seed 941); today's renderer draws them again from the same
seeds. Scores go to ``runs/eval/<name>_<set>.txt`` (the ``eval --json`` output;
its last line is the row) and ``runs/eval/<name>_<set>.matches.jsonl`` (each image's UGVs
found and missed, ``eval --matches``), which ``compare`` pairs UGV by UGV; sweeps to
``runs/eval/sweep_<name>_s<seed>.txt`` and ``.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # the library's modules, when run from a checkout
DATA = ROOT / "runs" / "data"
EVAL = ROOT / "runs" / "eval"
REAL = ROOT / "tests" / "data" / "real_ugv" / "labels.json"

#: held out of every training set; camo since renderer 18 (the families' other draws are those
#: of renderer 17 when it is held out)
HOLD_OUT = ["--hold-out", "appearance:bright,appearance:camo,ground:mud,mount:low"]
DR_MIX = ["--mix", "random:0.3,edge:0.08,negative:0.07,multi:0.04,dock:0.12"]
PAPER = ["--domains", "--only", "appearance:paper", "--hold-out", "ground:mud,mount:low"]

#: Evaluation sets: name -> `ugv-recovery render` arguments (besides --out and --split).
EVAL_SETS: dict[str, list[str]] = {
    "ho_appearance": ["--n", "200", "--seed", "901", "--domains", "--only", "appearance:bright"],
    "ho_ground": ["--n", "200", "--seed", "902", "--domains", "--only", "ground:mud"],
    "ho_mount": ["--n", "200", "--seed", "903", "--domains", "--only", "mount:low"],
    "alldomains300": ["--n", "300", "--seed", "905", "--domains"],
    "heldout777": ["--n", "300", "--seed", "777"],
    # session 18: second draws of the held-out rows (new seeds), so that a ship decision
    # pools ~2,300 UGVs instead of ~1,000
    "ho_appearance_911": ["--n", "300", "--seed", "911", "--domains", "--only",
                          "appearance:bright"],
    "ho_ground_912": ["--n", "300", "--seed", "912", "--domains", "--only", "ground:mud"],
    "ho_mount_913": ["--n", "300", "--seed", "913", "--domains", "--only", "mount:low"],
    "alldomains_915": ["--n", "300", "--seed", "915", "--domains"],
    "heldout_778": ["--n", "300", "--seed", "778"],
    # session 18: a second held-out appearance that no design change was probed on (renderer
    # 18's camo family)
    "ho_camo_921": ["--n", "300", "--seed", "921", "--domains", "--only", "appearance:camo"],
    "paper80_r12_941": ["--n", "80", "--seed", "941", *PAPER],
    "paper80_r13_951": ["--n", "80", "--seed", "951", *PAPER],
    "paper80_r15_961": ["--n", "80", "--seed", "961", *PAPER],
    "paper80_r16_971": ["--n", "80", "--seed", "971", *PAPER],
}
#: The held-out sets a ship decision pools (the domains held out of training, a render with
#: every domain, new seeds of the carrier's view; two draws of each).
POOLED = ("ho_appearance", "ho_ground", "ho_mount", "alldomains300", "heldout777",
          "ho_appearance_911", "ho_ground_912", "ho_mount_913", "alldomains_915", "heldout_778")
#: Training sets of the shipped star-dr lineage (and of session 14's wide run): name -> (render
#: arguments, split).
TRAIN_SETS: dict[str, tuple[list[str], str]] = {
    "dr5k": (["--n", "5000", "--seed", "11", "--domains", *HOLD_OUT, *DR_MIX],
             "train:0.94,val:0.06"),
    "dr3k_r14": (["--n", "3000", "--seed", "21", "--domains", *HOLD_OUT, *DR_MIX],
                 "train:0.95,val:0.05"),
    "dr3k_r16": (["--n", "3000", "--seed", "22", "--domains", *HOLD_OUT, *DR_MIX],
                 "train:0.95,val:0.05"),
    "carrier1500": (["--n", "1500", "--seed", "12", "--mix",
                     "random:0.27,edge:0.08,negative:0.07,multi:0.03,dock:0.2"], "train:1.0"),
    "paper1500_r13": (["--n", "1500", "--seed", "15", *PAPER], "train:0.94,val:0.06"),
    "paper1500_r15": (["--n", "1500", "--seed", "16", *PAPER], "train:0.94,val:0.06"),
    "paper1500_r16": (["--n", "1500", "--seed", "17", *PAPER], "train:0.94,val:0.06"),
    "carrier2k_s31": (["--n", "2000", "--seed", "31", "--mix",
                       "dock:0.35,random:0.15,edge:0.08,negative:0.07,multi:0.03"], "train:1.0"),
    # session 14's border-cut views (the wide star's continuation, not shipped)
    "edge2k_s41": (["--n", "2000", "--seed", "41", "--domains", *HOLD_OUT, "--mix",
                    "edge:0.35,random:0.25,negative:0.05,multi:0.03,dock:0.05"], "train:1.0"),
    # session 16's fresh domain-randomised frames (a new seed of dr3k_r16's recipe)
    "dr4k_s51": (["--n", "4000", "--seed", "51", "--domains", *HOLD_OUT, *DR_MIX],
                 "train:0.95,val:0.05"),
    # session 18: renderer 17 (the random family's long bands), all families and the random
    # family alone
    "dr3k_s61": (["--n", "3000", "--seed", "61", "--domains", *HOLD_OUT, *DR_MIX],
                 "train:0.95,val:0.05"),
    "random1500_s62": (["--n", "1500", "--seed", "62", "--domains", "--only", "appearance:random",
                        "--hold-out", "ground:mud,mount:low", *DR_MIX], "train:0.95,val:0.05"),
    # session 19: renderer 19 (the random family's payloads on either half), all families and
    # the random family alone
    "dr3k_s71": (["--n", "3000", "--seed", "71", "--domains", *HOLD_OUT, *DR_MIX],
                 "train:0.95,val:0.05"),
    "random3k_s72": (["--n", "3000", "--seed", "72", "--domains", "--only", "appearance:random",
                      "--hold-out", "ground:mud,mount:low", *DR_MIX], "train:0.95,val:0.05"),
}
#: The validation file the lineage trains with: these sets' val splits, interleaved.
MIXVAL = ("dr3k_r16", "dr5k", "paper1500_r16")


def recovery(*args: str, out: Path | None = None) -> int:
    """Run ``python -m recovery ARGS`` (stdout and stderr to ``out`` when given)."""
    cmd = [sys.executable, "-m", "recovery", *args]
    if out is None:
        return subprocess.run(cmd, cwd=ROOT, check=False).returncode
    with open(out, "w", encoding="utf-8") as f:
        return subprocess.run(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT,
                              check=False).returncode


def set_path(name: str) -> Path:
    """The COCO file a set is scored on."""
    return REAL if name == "real" else DATA / name / "test.json"


def render(part: str, workers: int) -> None:
    todo = ({n: (a, "test:1.0") for n, a in EVAL_SETS.items()} if part == "eval"
            else TRAIN_SETS)
    for name, (args, split) in todo.items():
        first = DATA / name / f"{split.split(':')[0]}.json"
        if first.is_file():
            print(f"{name}: there ({first.relative_to(ROOT)})")
            continue
        print(f"{name}: rendering", flush=True)
        if recovery("render", *args, "--out", str(DATA / name), "--split", split,
                    "--workers", str(workers), "--no-progress"):
            raise SystemExit(f"rendering {name} failed")
    if part == "train" and not (DATA / "mixval" / "val.json").is_file():
        recovery("data", "merge", *(str(DATA / n / "val.json") for n in MIXVAL),
                 "--out", str(DATA / "mixval" / "val.json"))


def score(model: str, name: str, sets: list[str], jobs: int, assembler: str | None = None,
          zoom: str | None = None) -> None:
    missing = [s for s in sets if not set_path(s).is_file()]
    if missing:
        raise SystemExit(f"not rendered: {missing} (python tools/protocol.py render)")
    EVAL.mkdir(parents=True, exist_ok=True)

    def one(s: str) -> tuple[str, int]:
        extra = (("--assembler", assembler) if assembler else ()) + (
            ("--zoom", zoom) if zoom else ())
        matches_path(name, s).unlink(missing_ok=True)   # a failed score leaves none behind
        return s, recovery("eval", "--data", str(set_path(s)), "--model", model,
                           "--threads", "1", "--json", "--matches", str(matches_path(name, s)),
                           *extra, out=EVAL / f"{name}_{s}.txt")

    with ThreadPoolExecutor(jobs) as pool:
        for s, rc in pool.map(one, sets):
            print(f"{name} {s}: {'done' if rc == 0 else f'failed (exit {rc})'}", flush=True)


def matches_path(name: str, set_name: str) -> Path:
    """Where a score writes each image's outcomes (``eval --matches``)."""
    return EVAL / f"{name}_{set_name}.matches.jsonl"


def compare(name_a: str, name_b: str, sets: list[str]) -> None:
    """Model B against model A, UGV by UGV, on each set, on the :data:`POOLED` held-out
    sets together and on those without the appearance sets (the ones session 18 probed to
    design renderer 17's bands): a markdown table of the recalls, the paired difference B - A
    with its 95 % interval, the discordant UGVs and McNemar's exact p
    (recovery.offline.keypoint_eval.paired).
    """
    from recovery.offline.keypoint_eval.paired import compare as paired
    from recovery.offline.keypoint_eval.paired import read_outcomes

    missing = [(n, s) for n in (name_a, name_b) for s in sets if not matches_path(n, s).is_file()]
    if missing:
        todo = {n: [s for m, s in missing if m == n] for n, _ in missing}
        raise SystemExit("no outcomes (eval --matches) for " + "; ".join(
            f"{n} on {', '.join(ss)}: python tools/protocol.py score MODEL --name {n} --sets "
            f"{' '.join(ss)}" for n, ss in todo.items()))
    per_set = {s: ([{**line, "set": s} for line in read_outcomes(matches_path(name_a, s))],
                   [{**line, "set": s} for line in read_outcomes(matches_path(name_b, s))])
               for s in sets}
    print(f"| set | UGVs | R {name_a} % | R {name_b} % | B - A (95 % CI) | only A | only B | "
          f"p | false A / B |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = [(s, (s,)) for s in sets]
    if all(s in sets for s in POOLED):
        rows += [("held-out pooled", POOLED),
                 ("pooled without appearance", tuple(s for s in POOLED
                                                     if not s.startswith("ho_appearance")))]
    for label, members in rows:
        a = [line for s in members for line in per_set[s][0]]
        b = [line for s in members for line in per_set[s][1]]
        c = paired(a, b)
        lo, hi = c.ci95
        print(f"| {label} | {c.n_ugvs} | {100 * c.recall_a:.1f} | {100 * c.recall_b:.1f} | "
              f"{100 * c.recall_diff:+.1f} ({100 * lo:+.1f}, {100 * hi:+.1f}) | {c.only_a} | "
              f"{c.only_b} | {c.p_value:.3g} | {c.false_a} / {c.false_b} |")


def sweep_config(model: str, name: str, cfg_dir: Path | None = None,
                 zoom: str | None = None) -> Path:
    """Write ``<cfg_dir>/<name>.toml``: the shipped default configuration with its detector
    running ``model`` (an existing file by its absolute path, else a shipped name) on 1 thread,
    and the ``[detector]`` zoom keys of ``zoom`` (JSON, as ``score --zoom``) over its own.
    Exits when the written file does not load (``ugv-recovery config --check``)."""
    cfg_dir = ROOT / "runs" / "cfg" if cfg_dir is None else cfg_dir
    cfg_dir.mkdir(parents=True, exist_ok=True)
    path = Path(model)
    model_ref = str(path.resolve()) if path.is_file() else model
    try:
        import tomli_w
    except ImportError:
        raise SystemExit("sweep needs tomli-w (pip install -e '.[test]')") from None
    import tomllib

    data = tomllib.loads((ROOT / "recovery" / "data" / "default.toml").read_text(encoding="utf-8"))
    data["detector"].update(model=model_ref, threads=1)
    if zoom:
        data["detector"].update(json.loads(zoom))
    cfg = cfg_dir / f"{name}.toml"
    cfg.write_text(tomli_w.dumps(data), encoding="utf-8")
    if recovery("config", "--check", str(cfg)):
        raise SystemExit(f"{cfg}: the configuration does not load")
    return cfg


def sweep(model: str, name: str, seeds: list[int], zoom: str | None = None) -> None:
    """Rendered closed-loop sweeps (40 runs a seed, 1 worker and 1 thread each, the seeds in
    parallel) with the default configuration running ``model`` (and the second looks of
    ``zoom``)."""
    EVAL.mkdir(parents=True, exist_ok=True)
    cfg = sweep_config(model, name, zoom=zoom)

    def one(seed: int) -> tuple[int, int]:
        stem = EVAL / f"sweep_{name}_s{seed}"
        return seed, recovery("sweep", "--perception", "rendered", "--n", "40", "--workers", "1",
                              "--seed", str(seed), "--json", "--config", str(cfg),
                              "--runs-out", f"{stem}.jsonl", out=Path(f"{stem}.txt"))

    with ThreadPoolExecutor(len(seeds)) as pool:
        for seed, rc in pool.map(one, seeds):
            print(f"sweep {name} seed {seed}: {_sweep_line(name, seed)} (exit {rc})")


def _last_json(path: Path) -> dict | None:
    """The last line of ``path`` that is a JSON object, or None."""
    try:
        lines = path.read_text(encoding="utf-8").strip().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except ValueError:
                return None
    return None


def _sweep_line(name: str, seed: int) -> str:
    row = _last_json(EVAL / f"sweep_{name}_s{seed}.txt")
    if not row:
        return "-"
    failed = ", ".join(f"run {k}: {v}" for k, v in row.get("failed_runs", {}).items())
    return f"{row['docked']} / {row['n']} docked" + (f" ({failed})" if failed else "")


def _cell(row: dict | None) -> str:
    if row is None:
        return "-"
    cc = row["corner_check"]
    bands = ", ".join(f"{band} {100 * v['recall']:.1f}" for band, v in row["by_size"].items())
    return (f"{100 * row['precision']:.1f} / {100 * row['recall']:.1f}, {row['dist_px']:.2f} px; "
            f"{cc['found']}/{cc['n_gt']} within 8 px ({cc['false_ugvs']} false); "
            f"bands {bands}")


def table(names: list[str]) -> None:
    """A markdown table: per set, each model's P / R %, Dist, the 8-px corner check and the
    recall per size band present (<20, 20-45, 45-70, >70 px); then the sweeps."""
    print("| set | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for s in ["real", *EVAL_SETS]:
        print(f"| {s} | " + " | ".join(_cell(_last_json(EVAL / f"{n}_{s}.txt"))
                                     for n in names) + " |")
    for seed in (0, 1):
        print(f"| sweep seed {seed} | " + " | ".join(_sweep_line(n, seed) for n in names) + " |")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render")
    r.add_argument("--part", choices=("eval", "train"), default="eval")
    r.add_argument("--workers", type=int, default=2)
    s = sub.add_parser("score")
    s.add_argument("model")
    s.add_argument("--name", required=True)
    s.add_argument("--jobs", type=int, default=2)
    s.add_argument("--sets", nargs="+", default=["real", *EVAL_SETS],
                   choices=["real", *EVAL_SETS])
    s.add_argument("--assembler", help="assembly thresholds as JSON (eval --assembler)")
    s.add_argument("--zoom", help="second-look settings as JSON (eval --zoom)")
    w = sub.add_parser("sweep")
    w.add_argument("model")
    w.add_argument("--name", required=True)
    w.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    w.add_argument("--zoom", help="second-look settings as JSON over the config's (as score)")
    t = sub.add_parser("table")
    t.add_argument("names", nargs="+")
    c = sub.add_parser("compare")
    c.add_argument("name_a")
    c.add_argument("name_b")
    c.add_argument("--sets", nargs="+", default=["real", *EVAL_SETS],
                   choices=["real", *EVAL_SETS])
    a = p.parse_args(argv)
    if a.cmd == "render":
        render(a.part, a.workers)
    elif a.cmd == "score":
        score(a.model, a.name, a.sets, a.jobs, a.assembler, a.zoom)
    elif a.cmd == "sweep":
        sweep(a.model, a.name, a.seeds, a.zoom)
    elif a.cmd == "compare":
        compare(a.name_a, a.name_b, a.sets)
    else:
        table(a.names)


if __name__ == "__main__":
    main()
