"""The transfer protocol's rows: per domain, per size band, per distance, the corner check."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from recovery.offline.keypoint_eval.breakdown import (
    ImageRecord,
    breakdown,
    by_framing,
    by_size,
    corner_check,
    iou_ceiling,
    on_a_labelled_ugv,
    quad_size_px,
)
from recovery.offline.keypoint_eval.metrics import match_image

REAL = Path(__file__).resolve().parents[3] / "data" / "real_ugv" / "labels.json"


def _square(x: float, y: float, side: float) -> np.ndarray:
    return np.array([[x, y], [x + side, y], [x + side, y + side], [x, y + side]], float)


def _record(preds, gts, domain=None, distances=None) -> ImageRecord:
    size = (640, 360)
    return ImageRecord(domain=domain, pred_corners=preds, gt_quads=gts,
                       gt_keypoints=[g.copy() for g in gts],
                       gt_valid=[np.ones(4, bool) for _ in gts], image_size=size,
                       distances_m=distances or [float("nan")] * len(gts),
                       match=match_image(preds, gts, size))


def test_quad_size_is_sqrt_area():
    assert quad_size_px(_square(0, 0, 30)) == pytest.approx(30.0)
    assert np.isnan(quad_size_px(np.array([[0, 0], [1, 0], [np.nan, 1], [0, 1]], float)))


def test_rows_count_hits_and_misses_per_band_and_domain():
    small, big = _square(10, 10, 15), _square(200, 100, 80)
    recs = [
        _record([big + 0.5], [small, big], {"appearance": "paper"}, [7.0, 1.5]),  # small missed
        _record([], [_square(300, 200, 50)], {"appearance": "bright"}, [3.0]),    # missed
        _record([_square(400, 50, 30)], [], {"appearance": "bright"}),            # false UGV
    ]
    rows = breakdown(recs)
    assert rows["by_size"]["<20"] == {"n_gt": 1, "tp": 0, "recall": 0.0, "dist_px": None,
                                      "dist_rel": None}
    assert rows["by_size"][">70"]["recall"] == 1.0
    # the big UGV found 0.5 px off in x and y: sqrt(0.5) px per corner, over its 80 px size
    assert rows["by_size"][">70"]["dist_px"] == pytest.approx(np.sqrt(0.5))
    assert rows["by_size"][">70"]["dist_rel"] == pytest.approx(np.sqrt(0.5) / 80)
    assert rows["by_size"]["45-70"]["recall"] == 0.0
    assert rows["by_distance"]["<2 m"]["tp"] == 1 and rows["by_distance"][">6 m"]["tp"] == 0
    paper, bright = rows["by_domain"]["appearance"]["paper"], \
        rows["by_domain"]["appearance"]["bright"]
    assert paper["recall"] == 0.5 and paper["precision"] == 1.0
    assert bright["recall"] == 0.0 and bright["fp"] == 1
    cc = rows["corner_check"]
    assert cc["found"] == 1 and cc["false_ugvs"] == 1 and cc["n_gt"] == 3
    assert cc["false_on_background"] == 1


def test_a_false_ugv_on_a_labelled_one_is_told_from_one_on_the_background():
    """A detection of a labelled UGV with a corner missing, or shifted past IoU 0.8, is a false
    UGV of the paper's metric but lies on the UGV; one elsewhere is the background."""
    gt = _square(100, 100, 60)
    partial = gt + 2.0
    partial[3] = np.nan
    shifted = gt + np.array([25.0, 0.0])
    elsewhere = _square(400, 200, 40)
    rec = _record([partial, shifted, elsewhere], [gt])
    assert len(rec.match.fp) == 3
    cc = corner_check([rec])
    assert cc["false_ugvs"] == 3 and cc["false_on_background"] == 1
    assert not on_a_labelled_ugv(np.full((4, 2), np.nan), [gt], 8.0)


def test_framing_rows_split_ugvs_cut_by_the_border_from_those_in_frame():
    inside, cut = _square(100, 100, 60), _square(600, 300, 80)   # 640 x 360: corners outside
    rows = by_framing([_record([inside + 1.0, cut + 1.0], [inside, cut]),
                       _record([], [_square(-30, 10, 50)])])
    assert rows["in frame"] == {"n_gt": 1, "tp": 1, "recall": 1.0,
                                "dist_px": pytest.approx(np.sqrt(2)),
                                "dist_rel": pytest.approx(np.sqrt(2) / 60)}
    assert rows["cut by border"]["n_gt"] == 2 and rows["cut by border"]["tp"] == 1
    unknown = np.array([[0, 0], [1, 0], [np.nan, 1], [0, 1]], float)
    assert by_framing([_record([], [unknown])]) == {}


def test_corner_check_uses_the_worst_corner():
    gt = _square(100, 100, 60)
    pred = gt.copy()
    pred[2] += (9.0, 0.0)   # one corner 9 px off: IoU still high, the bar not met
    cc = corner_check([_record([pred], [gt])])
    assert cc["found"] == 0 and cc["worst_corner_px"][0] == pytest.approx(9.0)
    assert corner_check([_record([gt + 3.0], [gt])])["found"] == 1
    assert by_size([_record([], [gt])])["45-70"]["n_gt"] == 1


def test_eval_of_the_authors_model_finds_the_real_ugvs(capsys):
    """The authors' real-trained model (shipped as an anchor) finds the UGV in the hand-labelled
    real frames: P 100 %, at least 3 of 4 by the paper's IoU, Dist below 5 px."""
    from recovery.cli import main
    assert main(["eval", "--data", str(REAL), "--model", "star-authors", "--json"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["precision"] == 1.0 and row["tp"] >= 3
    assert row["dist_px"] < 5.0
    assert row["corner_check"]["false_ugvs"] == 0
    assert set(row["by_size"]) <= {"<20", "20-45", "45-70", ">70"}


def test_eval_of_the_shipped_star_dr_finds_every_real_ugv(capsys):
    """The shipped domain-randomised model (never trained on a real frame), with the assembly
    thresholds tuned on its validation split, finds the real UGV in all 4 hand-labelled frames
    by the paper's IoU, 2 of them with every corner within 8 px, and no false UGV (MODELS.md,
    session 6); a model shipped in its place must not fall below that."""
    from recovery.cli import main
    assert main(["eval", "--data", str(REAL), "--model", "star-dr", "--json"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["tp"] == 4 and row["fp"] == 0
    assert row["corner_check"]["false_ugvs"] == 0 and row["corner_check"]["found"] >= 2
    assert row["assembler"]["peak_threshold"] == 0.2     # the model's own tuned thresholds


def test_eval_of_the_default_config_reads_every_real_frame_within_8_px(capsys):
    """The default configuration (star-dr-wide since 2026-12-24, never trained on a real frame;
    the fourth corner of a 3-corner quad searched along its edges' PAFs) finds the real UGV in
    all 4 frames with every corner within 8 px of the hand label and no false UGV: issue 13's
    real-frame bar. A model or an assembly made the default in their place must keep it
    (MODELS.md, "Session 15"); with the parallelogram alone the same network reads 2 of 4."""
    from recovery.cli import main
    assert main(["eval", "--data", str(REAL), "--json"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["model"].endswith("ugv_kpnet_star_dr_wide.onnx")
    assert row["tp"] == 4 and row["fp"] == 0
    assert row["corner_check"]["false_ugvs"] == 0 and row["corner_check"]["found"] == 4


def test_the_parallelogram_alone_misses_the_real_frames_unpeaked_corners(capsys):
    """The same network with the PAF search off (``complete_search`` 0): real-010's k1 lands
    13 px off and that UGV turns false. What the search is for, shown on the real frames."""
    from recovery.cli import main
    assert main(["eval", "--data", str(REAL), "--json", "--assembler",
                 '{"complete_search": 0.0}']) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["corner_check"]["found"] <= 3 and row["corner_check"]["false_ugvs"] >= 1


def test_peak_check_counts_corners_whose_heatmap_maximum_is_near_the_label():
    gt = _square(100, 100, 60)
    rec = _record([], [gt])
    peaks = gt.copy()
    peaks[1] += (20.0, 0.0)                       # one corner type peaks elsewhere
    rec = ImageRecord(**{**rec.__dict__, "peak_px": peaks})
    two = _record([], [gt, _square(300, 100, 40)])   # two UGVs: one argmax cannot say
    two = ImageRecord(**{**two.__dict__, "peak_px": gt})
    pc = breakdown([rec, two])["peak_check"]
    assert (pc["frames"], pc["corners"], pc["within_tol"]) == (1, 4, 3)


def test_identity_check_shows_a_front_rear_swap_per_view():
    gt = _square(100, 100, 60)
    right = _record([], [gt])
    right = ImageRecord(**{**right.__dict__, "peak_px": gt, "azimuths_deg": [10.0]})
    swapped = _record([], [gt])                  # seen from behind: every corner its opposite
    swapped = ImageRecord(**{**swapped.__dict__, "peak_px": gt[[2, 3, 0, 1]],
                             "azimuths_deg": [-170.0]})
    lost = _record([], [gt])                     # nothing near the UGV; the view unknown
    lost = ImageRecord(**{**lost.__dict__, "peak_px": gt + 500.0})
    ic = breakdown([right, swapped, lost])["identity_check"]
    assert ic["all"]["channels"] == 12
    assert ic["all"]["right"] == 4 / 12 and ic["all"]["opposite"] == 4 / 12
    assert ic["all"]["matrix"][0] == [1, 0, 1, 0, 1]
    assert ic["front"]["right"] == 1.0 and ic["rear"]["opposite"] == 1.0
    assert "side" not in ic


def test_camera_azimuth_is_zero_ahead_of_the_ugv_and_180_behind():
    from types import SimpleNamespace

    from recovery.geometry import invert_transform, planar_pose
    from recovery.offline.keypoint_eval.evaluation import camera_azimuths

    def image_seen_from(x, y):  # camera at (x, y) in F^R; its orientation does not matter
        T_cam_ugv = invert_transform(planar_pose(x, y, 0.3, 1.0))
        return SimpleNamespace(extra={"ugvs": [{"annotation_id": 7,
                                                "T_cam_ugv": T_cam_ugv.tolist()}]},
                               ugvs=[SimpleNamespace(annotation_id=7)])

    ahead, behind, starboard = (camera_azimuths(image_seen_from(*p))[0]
                                for p in ((0.0, 3.0), (0.0, -3.0), (3.0, 0.0)))
    assert abs(ahead) < 1e-9 and abs(abs(behind) - 180.0) < 1e-9 and abs(starboard - 90) < 1e-9


def test_iou_ceiling_falls_with_the_corner_error_and_for_thin_quads():
    """A big square keeps IoU > 0.8 at 1.5 px corner error; a thin grazing quad (8 px tall)
    mostly does not; with no error every UGV is within reach."""
    thin = np.array([[100, 200], [220, 200], [220, 208], [100, 208]], float)
    recs = [_record([], [_square(300, 100, 80)]), _record([], [thin])]
    exact = iou_ceiling(recs, 0.0)["recall"]
    assert exact["all"] == 1.0
    noisy = iou_ceiling(recs, 1.5, draws=40)["recall"]
    assert noisy[">70"] > 0.95 and noisy["20-45"] < 0.6
    assert iou_ceiling(recs, 4.0, draws=40)["recall"]["all"] < noisy["all"]
    assert np.isnan(iou_ceiling(recs, float("nan"))["recall"].get("all", float("nan")))
