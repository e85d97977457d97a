"""Per-UGV outcomes of an evaluation and the paired comparison of two models
(recovery.offline.keypoint_eval.paired, ``eval --matches``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from recovery.offline.keypoint_eval.breakdown import ImageRecord
from recovery.offline.keypoint_eval.metrics import match_image
from recovery.offline.keypoint_eval.paired import (
    compare,
    image_outcomes,
    read_outcomes,
    write_outcomes,
)


def _square(x: float, y: float, side: float) -> np.ndarray:
    return np.array([[x, y], [x + side, y], [x + side, y + side], [x, y + side]], float)


def _record(image_id: int, preds, gts) -> ImageRecord:
    size = (640, 360)
    return ImageRecord(domain=None, pred_corners=preds, gt_quads=gts,
                       gt_keypoints=[g.copy() for g in gts],
                       gt_valid=[np.ones(4, bool) for _ in gts], image_size=size,
                       distances_m=[float("nan")] * len(gts),
                       match=match_image(preds, gts, size), image_id=image_id,
                       file_name=f"{image_id:06d}.png")


def _lines(found: list[bool], false: int = 0, image_id: int = 1) -> dict:
    return {"image_id": image_id, "ugvs": [{"found": f} for f in found], "false": false}


def test_an_images_outcome_names_found_and_missed_ugvs_and_false_detections(tmp_path):
    a, b = _square(10, 10, 40), _square(200, 100, 20)
    pred_a = a + 1.0                                  # found, 1 px off at every corner
    stray = _square(400, 200, 30)                     # on no UGV
    rec = _record(7, [pred_a, stray], [a, b])
    line = image_outcomes(rec)
    assert line["image_id"] == 7 and line["file_name"] == "000007.png" and line["false"] == 1
    first, second = line["ugvs"]
    assert first["found"] and first["size_px"] == pytest.approx(40.0)
    assert first["dist_px"] == pytest.approx(np.sqrt(2.0), abs=1e-3) and first["iou"] > 0.9
    assert second == {"size_px": 20.0, "found": False, "iou": None, "dist_px": None}
    path = tmp_path / "m.jsonl"
    assert write_outcomes(path, [rec, _record(8, [], [])]) == 2
    assert read_outcomes(path) == [line, {"image_id": 8, "file_name": "000008.png", "ugvs": [],
                                          "false": 0}]


def test_bad_outcome_files_are_refused_with_the_line(tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps(_lines([True])) + "\n{not json\n")
    with pytest.raises(ValueError, match="line 2: not JSON"):
        read_outcomes(bad)
    bad.write_text(json.dumps({"image_id": 1, "ugvs": [{"found": "yes"}], "false": 0}) + "\n")
    with pytest.raises(ValueError, match="line 1: not an image's outcome"):
        read_outcomes(bad)
    with pytest.raises(FileNotFoundError):
        read_outcomes(tmp_path / "none.jsonl")


def test_the_discordant_pairs_decide():
    # 100 UGVs: 60 found by both, 2 only by A, 12 only by B, 26 by neither
    found_a = [True] * 60 + [True] * 2 + [False] * 12 + [False] * 26
    found_b = [True] * 60 + [False] * 2 + [True] * 12 + [False] * 26
    a = [_lines([f], image_id=k) for k, f in enumerate(found_a)]
    b = [_lines([f], false=int(k == 0), image_id=k) for k, f in enumerate(found_b)]
    c = compare(a, b)
    assert (c.n_ugvs, c.both, c.only_a, c.only_b, c.neither) == (100, 60, 2, 12, 26)
    assert (c.recall_a, c.recall_b, c.recall_diff) == pytest.approx((0.62, 0.72, 0.10))
    assert (c.false_a, c.false_b) == (0, 1)
    # McNemar exact: P(X <= 2 or X >= 12 | n = 14, p = 0.5) = 2 * 106 / 2^14
    assert c.p_value == pytest.approx(2 * 106 / 2**14)
    lo, hi = c.ci95
    assert lo > 0.0 and lo < 0.10 < hi
    # the paired interval is much tighter than two independent proportions' would be
    unpaired = 1.96 * np.sqrt(0.62 * 0.38 / 100 + 0.72 * 0.28 / 100)
    assert (hi - lo) / 2 < 0.6 * unpaired
    same = compare(a, a)
    assert same.p_value == 1.0 and same.recall_diff == 0.0 and same.ci95 == (0.0, 0.0)


def test_mismatched_outcomes_are_refused():
    a = [_lines([True, False], image_id=1), _lines([True], image_id=2)]
    with pytest.raises(ValueError, match="different images"):
        compare(a, a[:1])
    with pytest.raises(ValueError, match="not the same labels"):
        compare(a, [_lines([True], image_id=1), _lines([True], image_id=2)])
    with pytest.raises(ValueError, match="image 1 twice"):
        compare(a + a[:1], a + a[:1])
    # pooled sets: the same image id in two sets is two images
    pooled = [{**a[0], "set": "x"}, {**a[0], "set": "y"}]
    assert compare(pooled, pooled).n_ugvs == 4


@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=1, max_size=60))
def test_counts_add_up_and_swapping_models_mirrors(pairs):
    a = [_lines([x], image_id=k) for k, (x, _) in enumerate(pairs)]
    b = [_lines([y], image_id=k) for k, (_, y) in enumerate(pairs)]
    ab, ba = compare(a, b), compare(b, a)
    assert ab.both + ab.only_a + ab.only_b + ab.neither == len(pairs)
    assert (ab.only_a, ab.only_b) == (ba.only_b, ba.only_a)
    assert ab.recall_diff == pytest.approx(-ba.recall_diff)
    assert ab.p_value == pytest.approx(ba.p_value) and 0.0 < ab.p_value <= 1.0
    assert ab.ci95[0] <= ab.recall_diff <= ab.ci95[1]
