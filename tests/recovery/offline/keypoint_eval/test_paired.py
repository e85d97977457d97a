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
    # Clopper-Pearson of 12 of 14 (0.5719, 0.9822), scaled: 14 / 100 * (2 x - 1)
    assert c.ci95 == pytest.approx((0.14 * (2 * 0.571858 - 1), 0.14 * (2 * 0.982208 - 1)),
                                   abs=1e-5)
    lo, hi = c.ci95
    # the paired interval is much tighter than two independent proportions' would be
    unpaired = 1.96 * np.sqrt(0.62 * 0.38 / 100 + 0.72 * 0.28 / 100)
    assert (hi - lo) / 2 < 0.6 * unpaired
    same = compare(a, a)
    assert same.p_value == 1.0 and same.recall_diff == 0.0
    assert same.ci95 == pytest.approx((-(1 - 0.025 ** (1 / 100)), 1 - 0.025 ** (1 / 100)))


def _discordant(only_a: int, only_b: int, n: int) -> tuple[list[dict], list[dict]]:
    found_a = [True] * only_a + [False] * only_b + [True] * (n - only_a - only_b)
    found_b = [False] * only_a + [True] * only_b + [True] * (n - only_a - only_b)
    return ([_lines([f], image_id=k) for k, f in enumerate(found_a)],
            [_lines([f], image_id=k) for k, f in enumerate(found_b)])


@given(st.integers(0, 15), st.integers(0, 15), st.integers(30, 200))
def test_the_interval_leaves_out_zero_exactly_when_the_test_rejects(only_a, only_b, n):
    c = compare(*_discordant(only_a, only_b, n))
    lo, hi = c.ci95
    assert lo <= c.recall_diff <= hi
    assert (lo > 0.0 or hi < 0.0) == (c.p_value < 0.05), (c.ci95, c.p_value)


def test_few_discordant_ugvs_are_not_called_a_difference():
    c = compare(*_discordant(0, 5, 1000))    # 5 of 5 for B: p 0.0625
    assert c.p_value == pytest.approx(0.0625) and c.ci95[0] < 0.0 < c.ci95[1]


def test_a_set_drawn_again_between_two_scores_is_refused():
    a = [{"image_id": 1, "file_name": "000001.jpg", "ugvs": [{"size_px": 30.0, "found": True}],
          "false": 0}]
    redrawn = [{**a[0], "ugvs": [{"size_px": 41.5, "found": True}]}]
    with pytest.raises(ValueError, match="drawn again"):
        compare(a, redrawn)
    with pytest.raises(ValueError, match="not the same file"):
        compare(a, [{**a[0], "file_name": "000002.jpg"}])
    with pytest.raises(ValueError, match="nothing to compare"):
        compare([_lines([], image_id=1)], [_lines([], image_id=1)])


def test_an_outcome_needs_an_image_id(tmp_path):
    rec = _record(3, [], [_square(0, 0, 10)])
    with pytest.raises(ValueError, match="image id"):
        image_outcomes(ImageRecord(**{**rec.__dict__, "image_id": None}))
    bad = tmp_path / "bad.jsonl"
    for line in ({"image_id": None, "ugvs": [], "false": 0},
                 {"image_id": 1, "ugvs": [], "false": True},
                 {"image_id": 1, "ugvs": [], "false": -1}):
        bad.write_text(json.dumps(line) + "\n")
        with pytest.raises(ValueError, match="line 1"):
            read_outcomes(bad)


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
    assert ab.ci95 == pytest.approx((-ba.ci95[1], -ba.ci95[0]))
