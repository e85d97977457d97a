"""Per-UGV outcomes of an evaluation, and the paired comparison of two models on the same set.

Two models scored on the same frames find mostly the same UGVs; what tells them apart are the
UGVs one finds and the other misses (the discordant pairs). Comparing their recalls as two
independent proportions wastes that pairing: on ~1,000 UGVs the unpaired standard error of a
recall difference is ~2 points, the paired one often under 1. :func:`compare` counts the
discordant pairs and gives McNemar's exact test (a two-sided binomial test of the discordant
UGVs against an even split) and a normal-approximation 95 % interval of the paired recall
difference.

The outcomes file (``ugv-recovery eval --matches FILE``) is JSON Lines, one line per image::

    {"image_id": 12, "file_name": "000012.png",
     "ugvs": [{"size_px": 31.2, "found": true, "iou": 0.91, "dist_px": 1.7}, ...],
     "false": 0}

``ugvs`` in the file's annotation order (size: sqrt of the labelled quad's area, original
pixels; ``iou`` / ``dist_px``: of the matched detection, null when missed), ``false``: the
image's detections matched to no UGV.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from recovery.offline.keypoint_eval.breakdown import ImageRecord, quad_size_px
from recovery.offline.keypoint_eval.metrics import corner_errors

#: two-sided normal quantile of the 95 % interval
_Z95 = 1.959963984540054


def image_outcomes(record: ImageRecord) -> dict:
    """One image's line of the outcomes file (see the module docstring)."""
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
    """Write the outcomes file of ``records`` (JSON Lines); returns the number of images."""
    n = 0
    with open(path, "w", encoding="utf-8") as f:
        for rec in records:
            f.write(json.dumps(image_outcomes(rec)) + "\n")
            n += 1
    return n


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
            if (not isinstance(line, dict) or "image_id" not in line
                    or not isinstance(line.get("ugvs"), list)
                    or not isinstance(line.get("false"), int)
                    or not all(isinstance(u, dict) and isinstance(u.get("found"), bool)
                               for u in line["ugvs"])):
                raise ValueError(f"{path} line {k}: not an image's outcome (needs image_id, "
                                 f"ugvs with found true/false, false as a count)")
            out.append(line)
    return out


@dataclass(frozen=True)
class PairedComparison:
    """Model A against model B on the same labelled UGVs.

    ``only_a`` / ``only_b``: UGVs found by one model and missed by the other; ``p_value``:
    McNemar's exact two-sided p of the discordant split (1.0 when there is none);
    ``recall_diff`` = recall B - recall A with its 95 % interval ``ci95`` (normal
    approximation of the paired difference); ``false_a`` / ``false_b``: false detections.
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

    def as_dict(self) -> dict:
        return asdict(self)


def _key(line: dict) -> tuple:
    return line.get("set"), line["image_id"]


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
                raise ValueError(f"model {name}'s outcomes hold image {k[1]} twice"
                                 + (f" (set {k[0]})" if k[0] is not None else ""))
            keyed[k] = line
        return keyed

    ka, kb = by_key(a, "A"), by_key(b, "B")
    if ka.keys() != kb.keys():
        missing = sorted(ka.keys() ^ kb.keys(), key=str)[:5]
        raise ValueError(f"the two outcome sets cover different images ({len(ka)} and "
                         f"{len(kb)}; e.g. {missing}): score both models on the same file")
    both = only_a = only_b = neither = 0
    for k, la in ka.items():
        ua, ub = la["ugvs"], kb[k]["ugvs"]
        if len(ua) != len(ub):
            raise ValueError(f"image {k[1]} has {len(ua)} UGVs in A's outcomes and {len(ub)} in "
                             f"B's: not the same labels")
        for x, y in zip(ua, ub, strict=True):
            fa, fb = x["found"], y["found"]
            both += fa and fb
            only_a += fa and not fb
            only_b += fb and not fa
            neither += not (fa or fb)
    n = both + only_a + only_b + neither
    discordant = only_a + only_b
    p = binomtest(only_b, discordant, 0.5).pvalue if discordant else 1.0
    diff = (only_b - only_a) / n if n else float("nan")
    se = (math.sqrt(max(discordant - n * diff * diff, 0.0)) / n) if n else float("nan")
    return PairedComparison(
        n_images=len(ka), n_ugvs=n, both=both, only_a=only_a, only_b=only_b, neither=neither,
        false_a=sum(line["false"] for line in ka.values()),
        false_b=sum(line["false"] for line in kb.values()),
        recall_a=(both + only_a) / n if n else float("nan"),
        recall_b=(both + only_b) / n if n else float("nan"),
        recall_diff=diff, ci95=(diff - _Z95 * se, diff + _Z95 * se), p_value=float(p))


__all__ = ["PairedComparison", "compare", "image_outcomes", "read_outcomes", "write_outcomes"]
