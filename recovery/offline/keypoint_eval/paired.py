"""Per-UGV outcomes of an evaluation, and the paired comparison of two models on the same set.

Two models scored on the same frames find mostly the same UGVs; what tells them apart are the
UGVs one finds and the other misses (the discordant pairs). Comparing their recalls as two
independent proportions wastes that pairing: on ~1,000 UGVs the unpaired standard error of a
recall difference is ~2 points, the paired one often under 1. :func:`compare` counts the
discordant pairs and gives McNemar's exact test (a two-sided binomial test of the discordant
UGVs against an even split) and the exact conditional 95 % interval of the paired recall
difference (Clopper-Pearson on the discordant split, scaled by the discordant share), which
leaves out 0 exactly when the test's p is below 0.05.

The outcomes file (``ugv-recovery eval --matches FILE``) is JSON Lines, one line per image::

    {"image_id": 12, "file_name": "000012.png",
     "ugvs": [{"size_px": 31.2, "found": true, "iou": 0.91, "dist_px": 1.7}, ...],
     "false": 0}

``ugvs`` in the file's annotation order (size: sqrt of the labelled quad's area, original
pixels, null when a corner is unlabelled; ``iou`` / ``dist_px``: of the matched detection,
null when missed), ``false``: the image's detections matched to no UGV.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from recovery.offline.keypoint_eval.breakdown import ImageRecord, quad_size_px
from recovery.offline.keypoint_eval.metrics import corner_errors

#: sizes of one UGV in two outcome files that differ by more than this (px) are not one label
SIZE_TOLERANCE_PX = 0.01


def image_outcomes(record: ImageRecord) -> dict:
    """One image's line of the outcomes file (see the module docstring). ValueError for a
    record without an image id (the line could not be paired)."""
    if record.image_id is None:
        raise ValueError("an evaluated image without an image id: its outcome cannot be paired")
    found = {j: (i, iou) for i, j, iou in record.match.tp}
    ugvs = []
    for j, quad in enumerate(record.gt_quads):
        size = quad_size_px(quad)
        entry = {"size_px": None if math.isnan(size) else round(size, 3), "found": j in found,
                 "iou": None, "dist_px": None}
        if j in found:
            i, iou = found[j]
            err = corner_errors(record.pred_corners[i], record.gt_keypoints[j],
                                record.gt_valid[j])
            entry["iou"] = round(float(iou), 4)
            entry["dist_px"] = (round(float(np.nanmean(err)), 3) if np.isfinite(err).any()
                                else None)
        ugvs.append(entry)
    return {"image_id": record.image_id, "file_name": record.file_name, "ugvs": ugvs,
            "false": len(record.match.fp)}


def write_outcomes(path: str | Path, records: Iterable[ImageRecord]) -> int:
    """Write the outcomes file of ``records`` (JSON Lines; a temporary file renamed into
    place, so that a failed write leaves no partial file); returns the number of images."""
    path = Path(path)
    lines = [json.dumps(image_outcomes(rec)) + "\n" for rec in records]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(lines), encoding="utf-8")
    os.replace(tmp, path)
    return len(lines)


def _is_count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def read_outcomes(path: str | Path) -> list[dict]:
    """The lines of an outcomes file. ValueError naming the line for one that is not an
    image's outcome; FileNotFoundError for a missing file."""
    out = []
    with open(path, encoding="utf-8") as f:
        for k, text in enumerate(f, 1):
            if not text.strip():
                continue
            try:
                line = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path} line {k}: not JSON ({exc.msg})") from None
            if (not isinstance(line, dict) or not _is_count(line.get("image_id"))
                    or not isinstance(line.get("ugvs"), list)
                    or not _is_count(line.get("false"))
                    or not all(isinstance(u, dict) and isinstance(u.get("found"), bool)
                               for u in line["ugvs"])):
                raise ValueError(f"{path} line {k}: not an image's outcome (needs an integer "
                                 f"image_id, ugvs with found true/false, false as a count)")
            out.append(line)
    return out


@dataclass(frozen=True)
class PairedComparison:
    """Model A against model B on the same labelled UGVs.

    ``only_a`` / ``only_b``: UGVs found by one model and missed by the other; ``p_value``:
    McNemar's exact two-sided p of the discordant split (1.0 when there is none);
    ``recall_diff`` = recall B - recall A with its exact conditional 95 % interval ``ci95``
    (without discordant UGVs: +-the Clopper-Pearson bound of a discordant share of 0);
    ``false_a`` / ``false_b``: false detections.
    """

    n_images: int
    n_ugvs: int
    both: int
    only_a: int
    only_b: int
    neither: int
    false_a: int
    false_b: int
    recall_a: float
    recall_b: float
    recall_diff: float
    ci95: tuple[float, float]
    p_value: float



def _key(line: dict) -> tuple:
    return line.get("set"), line["image_id"]


def _name(key: tuple) -> str:
    return f"image {key[1]}" + (f" of set {key[0]}" if key[0] is not None else "")


def _same_labels(key: tuple, la: dict, lb: dict) -> None:
    """ValueError unless two outcome lines of one image hold the same labelled UGVs."""
    ua, ub = la["ugvs"], lb["ugvs"]
    if len(ua) != len(ub):
        raise ValueError(f"{_name(key)} has {len(ua)} UGVs in A's outcomes and {len(ub)} in "
                         f"B's: not the same labels")
    fa, fb = la.get("file_name"), lb.get("file_name")
    if fa is not None and fb is not None and fa != fb:
        raise ValueError(f"{_name(key)} is {fa} in A's outcomes and {fb} in B's: not the same "
                         f"file")
    for x, y in zip(ua, ub, strict=True):
        sa, sb = x.get("size_px"), y.get("size_px")
        if (sa is None) != (sb is None) or (
                sa is not None and abs(float(sa) - float(sb)) > SIZE_TOLERANCE_PX):
            raise ValueError(f"{_name(key)}: a UGV of {sa} px in A's outcomes is {sb} px in "
                             f"B's: the set was drawn again between the two scores; score both "
                             f"on the same file")


def _interval(only_a: int, only_b: int, n: int) -> tuple[float, float]:
    """Exact conditional 95 % interval of (only_b - only_a) / n (see :class:`PairedComparison`)."""
    from scipy.stats import binomtest

    d = only_a + only_b
    if d == 0:
        bound = 1.0 - 0.025 ** (1.0 / n)   # Clopper-Pearson upper bound of a share of 0 of n
        return -bound, bound
    ci = binomtest(only_b, d, 0.5).proportion_ci(0.95, method="exact")
    return d / n * (2.0 * ci.low - 1.0), d / n * (2.0 * ci.high - 1.0)


def compare(a: Sequence[dict], b: Sequence[dict]) -> PairedComparison:
    """Paired comparison of two models' outcome lines on the same images (matched by
    ``image_id``, and by ``set`` where the lines carry one, as pooled sets do). ValueError when
    the two do not cover the same images with the same UGVs, or hold a duplicate image."""
    from scipy.stats import binomtest

    def by_key(lines: Sequence[dict], name: str) -> dict:
        keyed = {}
        for line in lines:
            k = _key(line)
            if k in keyed:
                raise ValueError(f"model {name}'s outcomes hold {_name(k)} twice")
            keyed[k] = line
        return keyed

    ka, kb = by_key(a, "A"), by_key(b, "B")
    if ka.keys() != kb.keys():
        only_in_a = sorted(ka.keys() - kb.keys(), key=str)
        only_in_b = sorted(kb.keys() - ka.keys(), key=str)
        raise ValueError(
            f"the two outcome sets cover different images ({len(ka)} and {len(kb)}; only in "
            f"A's: {len(only_in_a)}, e.g. {[_name(k) for k in only_in_a[:3]]}; only in B's: "
            f"{len(only_in_b)}, e.g. {[_name(k) for k in only_in_b[:3]]}): score both models "
            f"on the same file")
    both = only_a = only_b = neither = 0
    for k, la in ka.items():
        _same_labels(k, la, kb[k])
        for x, y in zip(la["ugvs"], kb[k]["ugvs"], strict=True):
            fa, fb = x["found"], y["found"]
            both += fa and fb
            only_a += fa and not fb
            only_b += fb and not fa
            neither += not (fa or fb)
    n = both + only_a + only_b + neither
    if n == 0:
        raise ValueError("no labelled UGV in the outcomes: nothing to compare")
    discordant = only_a + only_b
    p = binomtest(only_b, discordant, 0.5).pvalue if discordant else 1.0
    diff = (only_b - only_a) / n
    return PairedComparison(
        n_images=len(ka), n_ugvs=n, both=both, only_a=only_a, only_b=only_b, neither=neither,
        false_a=sum(line["false"] for line in ka.values()),
        false_b=sum(line["false"] for line in kb.values()),
        recall_a=(both + only_a) / n, recall_b=(both + only_b) / n,
        recall_diff=diff, ci95=_interval(only_a, only_b, n), p_value=float(p))


__all__ = ["PairedComparison", "compare", "image_outcomes", "read_outcomes", "write_outcomes"]
