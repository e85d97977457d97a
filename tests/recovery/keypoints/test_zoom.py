"""Two-pass zoom of small UGVs (recovery.keypoints.zoom + KeypointDetector, full-frame mode).

The network is a stand-in (``MarkerNet``) that "sees" a UGV the way a stride-8 network does: it
finds the four coloured corner markers of each UGV in its input and, when the UGV is at least
``SEE_PX`` input pixels across (sqrt of the quad's area), draws all four corner peaks and PAFs;
a smaller one only gets the peaks of k1 and k2 (a partial detection). A UGV of 24 px in the
original image is then partial in full frame and complete on a 2x crop, which is the case the
zoom is for. Nothing here depends on wall-clock speed.
"""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from recovery.config import ConfigError, config_from_dict, load_config
from recovery.keypoints.detector import KeypointDetector
from recovery.keypoints.model import HEATMAPS, INPUT_NAME, PAFS
from recovery.keypoints.preprocess import MEAN_RGB, STD_RGB
from recovery.keypoints.types import UgvDetection
from recovery.keypoints.zoom import (
    ZOOM_KEYS,
    ZoomSettings,
    is_small,
    merge_duplicates,
    pick_replacement,
    select_candidates,
)

from . import test_cli
from .models import encoder_model
from .synth import add_ugv, blank_maps

coco_set = test_cli.coco_set  # the CLI tests' COCO set (fixture)

#: Corner marker colours k1..k4 (RGB, 0..1) on a mid-grey ground.
COLOURS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
GROUND = 0.5
SEE_PX = 36.0  # MarkerNet draws a complete UGV from this size (input px, sqrt of the area) on
TOL_PX = 1.5


def quad(cx: float, cy: float, size: float, angle_deg: float = 10.0) -> np.ndarray:
    """(4, 2) corners k1..k4 of a size x size square centred at (cx, cy) (original px)."""
    a = np.deg2rad(angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    unit = np.array([[-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5], [0.5, -0.5]]) * size
    return unit @ rot.T + np.array([cx, cy])


def scene(quads, w: int = 640, h: int = 360, half: int = 1) -> np.ndarray:
    """BGR uint8 image: grey ground, a (2 half + 1) px square marker of each corner's colour."""
    img = np.full((h, w, 3), round(255 * GROUND), np.uint8)
    for q in quads:
        for c, (x, y) in enumerate(np.round(q).astype(int)):
            img[y - half:y + half + 1, x - half:x + half + 1] = np.round(255 * COLOURS[c][::-1])
    return img


def size_px(q: np.ndarray) -> float:
    x, y = q[:, 0], q[:, 1]
    return float(np.sqrt(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2))


class MarkerNet:
    """An onnxruntime session stand-in (``run``) that decodes the corner markers (see the module
    doc). ``split``: a small UGV gives two partial pieces (k1-k2 and k3-k4) instead of one.
    ``blind_px``: a UGV at least this big (input px) is not seen at all, as a real stride-8
    network's narrow view misses a near UGV (the zoom out's case); with ``blind_partial`` only
    its k1-k2 are."""

    def __init__(self, split: bool = False, see_px: float = SEE_PX,
                 blind_px: float = float("inf"), blind_partial: bool = False) -> None:
        self.split = split
        self.see_px = see_px
        self.blind_px = blind_px
        self.blind_partial = blind_partial
        self.inputs: list[tuple[int, int]] = []

    def markers(self, rgb: np.ndarray) -> list[np.ndarray]:
        """Per corner type, (n, 2) marker centroids (input px)."""
        out = []
        for colour in COLOURS:
            mask = (np.abs(rgb - colour).max(axis=2) < 0.3).astype(np.uint8)
            n, _, _, cents = cv2.connectedComponentsWithStats(mask)
            out.append(cents[1:n].reshape(-1, 2))
        return out

    def run(self, names, feeds):
        blob = feeds[INPUT_NAME]
        _, _, H, W = blob.shape
        self.inputs.append((H, W))
        rgb = blob[0].transpose(1, 2, 0) * np.array(STD_RGB) + np.array(MEAN_RGB)
        found = self.markers(rgb)
        hm, pafs = blank_maps(H // 8, W // 8)
        for p1 in found[0]:  # group by the nearest marker of each other type
            corners = [p1] + [min(found[c], key=lambda p: np.hypot(*(p - p1)), default=None)
                              for c in (1, 2, 3)]
            if any(c is None for c in corners):
                continue
            q = np.array(corners)
            grid = (q + 0.5) / 8 - 0.5
            if size_px(q) >= self.blind_px:
                if self.blind_partial:
                    add_ugv(hm, pafs, grid, visible=(1, 1, 0, 0), peak=0.9)
            elif size_px(q) >= self.see_px:
                add_ugv(hm, pafs, grid)
            elif self.split:
                add_ugv(hm, pafs, grid, visible=(1, 1, 0, 0), peak=0.9)
                add_ugv(hm, pafs, grid, visible=(0, 0, 1, 1), peak=0.8)
            else:
                add_ugv(hm, pafs, grid, visible=(1, 1, 0, 0), peak=0.9)
        assert list(names) == [HEATMAPS, PAFS]
        return hm[None], pafs[None]


@pytest.fixture(scope="module")
def encoder_path(tmp_path_factory):
    return encoder_model(tmp_path_factory.mktemp("models") / "encoder.onnx")


def make(encoder_path, split: bool = False, blind_px: float = float("inf"),
         blind_partial: bool = False, **kwargs) -> tuple[KeypointDetector, MarkerNet]:
    """A detector on MarkerNet; zoom x2 unless said (x1.25 would not make 24 px complete)."""
    kwargs.setdefault("zoom_factor", 2.0)
    det = KeypointDetector(encoder_path, threads=1, **kwargs)
    net = MarkerNet(split, blind_px=blind_px, blind_partial=blind_partial)
    det.session = net
    return det, net


SMALL = quad(200.0, 150.0, 24.0)   # 24 px: partial at full scale, complete at 2x
BIG = quad(450.0, 200.0, 60.0)     # complete at full scale


def test_marker_net_sees_what_a_stride_8_net_would(encoder_path):
    det, net = make(encoder_path)
    res = det.detect(scene([SMALL, BIG]))
    assert net.inputs == [(360, 640)]
    assert sorted(u.n_present for u in res.ugvs) == [2, 4]
    big = next(u for u in res.ugvs if u.n_present == 4)
    assert np.abs(big.corners - BIG).max() < TOL_PX


def test_zoom_off_changes_nothing(encoder_path):
    image = scene([SMALL, BIG])
    plain, net0 = make(encoder_path)
    off, net1 = make(encoder_path, zoom_small_px=0.0, zoom_factor=3.0, zoom_max_passes=1)
    a, b = plain.detect(image), off.detect(image)
    assert net0.inputs == net1.inputs == [(360, 640)]
    assert set(b.timings_ms) == {"preprocess", "network", "assembly"}
    assert len(a.ugvs) == len(b.ugvs)
    for u, v in zip(a.ugvs, b.ugvs, strict=True):
        assert np.array_equal(u.corners, v.corners, equal_nan=True) and u.score == v.score
    assert off.zoom_stats["frames"] == 0 and not off.zoom.enabled


def test_no_small_candidate_no_second_pass(encoder_path):
    det, net = make(encoder_path, zoom_small_px=30.0)
    res = det.detect(scene([BIG]))
    assert net.inputs == [(360, 640)] and len(res.ugvs) == 1
    assert res.timings_ms["zoom_network"] == 0.0  # the keys are there whenever zoom is on
    assert det.zoom_stats["frames"] == 1 and det.zoom_stats["passes"] == 0


def test_small_ugv_gets_a_second_pass_on_a_2x_crop(encoder_path):
    det, net = make(encoder_path, zoom_small_px=30.0, zoom_factor=2.0)
    assert make(encoder_path)[0].zoom.small_px == 0.0  # off unless asked for (the config asks)
    res = det.detect(scene([SMALL, BIG]))
    # One second pass, on the smallest ROI input (a 160 x 96 px crop at 2x).
    assert net.inputs == [(360, 640), (192, 320)]
    assert len(res.ugvs) == 2 and all(u.n_present == 4 for u in res.ugvs)
    small = min(res.ugvs, key=lambda u: abs(u.corners[0, 0] - SMALL[0, 0]))
    assert np.abs(small.corners - SMALL).max() < TOL_PX
    assert not small.inferred.any()
    assert {"zoom_preprocess", "zoom_network", "zoom_assembly"} <= set(res.timings_ms)
    assert det.zoom_stats == {"frames": 1, "candidates": 1, "passes": 1, "fused": 0,
                              "replaced": 1, "capped": 0, "merged": 0}
    assert res.ugvs[0].score >= res.ugvs[1].score


def test_two_complete_looks_are_fused(encoder_path):
    det, net = make(encoder_path, zoom_small_px=30.0, zoom_factor=1.25)
    net.see_px = 20.0  # the 24 px UGV is complete in full frame already
    full = make(encoder_path)[0]
    full.session.see_px = 20.0
    first = full.detect(scene([SMALL])).ugvs[0]
    res = det.detect(scene([SMALL]))
    assert net.inputs == [(360, 640), (192, 320)]
    assert det.zoom_stats["fused"] == 1 and det.zoom_stats["replaced"] == 0
    assert len(res.ugvs) == 1 and res.ugvs[0].n_present == 4
    assert np.abs(res.ugvs[0].corners - SMALL).max() < TOL_PX
    assert not np.allclose(res.ugvs[0].corners, first.corners)  # the mean of two looks


def test_zoom_on_a_large_image_maps_back(encoder_path):
    """A 1280 x 720 frame: full-frame scale 0.5, the 2x zoom crop is at scale 1."""
    small, big = 2 * SMALL + 0.5, 2 * BIG + 0.5
    det, net = make(encoder_path, zoom_small_px=60.0)
    res = det.detect(scene([small, big], 1280, 720))
    assert net.inputs[0] == (360, 640) and len(net.inputs) == 2
    found = min(res.ugvs, key=lambda u: abs(u.corners[0, 0] - small[0, 0]))
    assert found.n_present == 4 and np.abs(found.corners - small).max() < 2 * TOL_PX


def test_the_pass_cap_holds(encoder_path):
    quads = [quad(80.0 + 120.0 * i, 60.0 + 60.0 * i, 24.0) for i in range(5)]
    image = scene(quads)
    for cap in (1, 3):
        det, net = make(encoder_path, zoom_small_px=30.0, zoom_max_passes=cap)
        res = det.detect(image)
        assert len(net.inputs) == 1 + cap
        assert sorted(u.n_present for u in res.ugvs) == [2] * (5 - cap) + [4] * cap
        assert det.zoom_stats["passes"] == cap and det.zoom_stats["capped"] == 5 - cap
        for u in res.ugvs:
            if u.n_present == 4:
                assert min(np.abs(u.corners - q).max() for q in quads) < TOL_PX


def test_two_pieces_of_one_small_ugv_merge(encoder_path):
    det, net = make(encoder_path, split=True, zoom_small_px=30.0)
    first = make(encoder_path, split=True)[0].detect(scene([SMALL]))
    assert sorted(u.n_present for u in first.ugvs) == [2, 2]  # two partial pieces, zoom off
    res = det.detect(scene([SMALL]))
    assert len(res.ugvs) == 1 and res.ugvs[0].n_present == 4
    assert np.abs(res.ugvs[0].corners - SMALL).max() < TOL_PX
    assert len(net.inputs) == 2  # the second piece was covered by the first pass: no pass
    assert det.zoom_stats["merged"] == 1


def test_roi_mode_is_not_zoomed(encoder_path):
    image = scene([SMALL, BIG])
    det, net = make(encoder_path, zoom_small_px=100.0)
    plain, _ = make(encoder_path)
    res = det.detect(image, roi=BIG)
    ref = plain.detect(image, roi=BIG)
    assert res.roi is not None and len(net.inputs) == 1
    assert "zoom_network" not in res.timings_ms and det.zoom_stats["frames"] == 0
    assert np.array_equal(res.best.corners, ref.best.corners)


def test_zoom_static_model(tmp_path):
    """A static-input model: the zoom crop is fed at the static size (still 2x)."""
    det = KeypointDetector(encoder_model(tmp_path / "s.onnx", static_hw=(360, 640)), threads=1,
                           zoom_small_px=30.0, zoom_factor=2.0)
    net = MarkerNet()
    det.session = net
    res = det.detect(scene([SMALL]))
    assert net.inputs == [(360, 640), (360, 640)]
    assert res.ugvs[0].n_present == 4 and np.abs(res.ugvs[0].corners - SMALL).max() < TOL_PX


# ----------------------------------------------------------------------------- pure parts
def _det(corners, present=(1, 1, 1, 1), score=1.0) -> UgvDetection:
    present = np.asarray(present, bool)
    return UgvDetection(corners=np.asarray(corners, float), present=present,
                        inferred=np.zeros(4, bool), scores=present.astype(float), score=score)


def test_candidates_and_replacement_rules():
    small, big = _det(SMALL, score=0.7), _det(BIG, score=0.9)
    piece = _det(SMALL, present=(1, 1, 0, 0), score=0.95)
    long_piece = _det(quad(300, 150, 80), present=(1, 1, 0, 0))
    assert is_small(small, 30) and not is_small(big, 30) and is_small(piece, 30)
    assert not is_small(long_piece, 30)  # its corners span 80 px
    assert select_candidates([big, small, piece, long_piece], 30) == [2, 1]  # best score first
    # A complete second look replaces a partial candidate, even at a lower score; a partial one
    # only with a higher score; another UGV never.
    assert pick_replacement(piece, [_det(SMALL, score=0.5)]).n_present == 4
    assert pick_replacement(small, [_det(SMALL, present=(1, 1, 0, 0), score=0.6)]) is None
    assert pick_replacement(small, [_det(SMALL, present=(1, 1, 0, 0), score=0.8)]) is not None
    assert pick_replacement(small, [big]) is None
    # Two complete looks are averaged, whatever their scores.
    fused = pick_replacement(small, [_det(SMALL + 1.0, score=0.5)])
    assert np.allclose(fused.corners, SMALL + 0.5) and fused.score == pytest.approx(0.6)


def test_merge_keeps_full_frame_detections_apart():
    a, b = _det(SMALL, score=0.9), _det(SMALL + 1.0, score=0.8)
    assert len(merge_duplicates([a, b], [False, False])) == 2  # assembler's own: untouched
    assert merge_duplicates([b, a], [True, False]) == [b]       # complete second look wins ties
    far_inside = _det(quad(450.0, 200.0, 10.0), score=0.5)   # a far UGV inside a near one's box
    assert len(merge_duplicates([_det(BIG), far_inside], [False, True])) == 2


def test_zoom_settings_are_checked():
    for kwargs, key in (({"small_px": -1}, "zoom_small_px"), ({"factor": 1.0}, "zoom_factor"),
                        ({"max_passes": 0}, "zoom_max_passes")):
        with pytest.raises(ValueError, match=key):
            ZoomSettings(**kwargs)
    assert not ZoomSettings().enabled and ZoomSettings(small_px=30).enabled


def _config(**detector):
    base = load_config()
    data = {s: dict(vars(getattr(base, s))) for s in
            ("ugv", "frame", "camera", "mount", "detector", "noise", "tracker", "limits",
             "guidance", "supervisor", "can")}
    data["camera"]["distortion"] = list(data["camera"]["distortion"])
    data["detector"]["providers"] = list(data["detector"]["providers"])
    for name in ZOOM_KEYS:
        data["detector"].pop(name)
    data["detector"].update(detector)
    return config_from_dict(data)


def test_config_keys_optional_validated_and_passed(encoder_path):
    d = load_config().detector
    assert (d.zoom_small_px, d.zoom_factor, d.zoom_max_passes) == (45.0, 1.25, 3)  # shipped: on
    assert _config().detector == d  # files without the keys keep loading, with the defaults
    assert _config(zoom_small_px=0).detector.zoom_small_px == 0.0  # 0 = off
    for key, bad in (("zoom_small_px", -5.0), ("zoom_factor", 1.0), ("zoom_factor", 20.0),
                     ("zoom_max_passes", 0), ("zoom_max_passes", 2.5)):
        with pytest.raises(ConfigError, match=f"detector.{key}"):
            _config(**{key: bad})
    cfg = _config(zoom_small_px=25, zoom_factor=3, zoom_max_passes=2).detector
    det = KeypointDetector.from_config(dataclasses.replace(cfg, model=str(encoder_path)))
    assert (det.zoom.small_px, det.zoom.factor, det.zoom.max_passes) == (25.0, 3.0, 2)


def test_eval_cli_zoom_option(coco_set, capsys):
    from recovery.cli import main

    root, model = coco_set
    args = ["eval", "--data", str(root / "val.json"), "--model", str(model), "--json"]
    zoom = '{"zoom_small_px": 30, "zoom_factor": 2, "zoom_max_passes": 2}'
    assert main([*args, "--zoom", zoom]) == 0
    out = capsys.readouterr().out
    row = json.loads(out.strip().splitlines()[-1])
    assert "zoom (< 30 px, x2, <= 2 passes)" in out
    assert row["zoom"]["small_px"] == 30 and row["zoom"]["passes"] == 0  # all UGVs are large
    assert row["recall"] == 1.0 and "zoom_network" in row["timings_ms"]
    assert main(args) == 0  # the shipped config's zoom
    assert "zoom (< 45 px, x1.25, <= 3 passes)" in capsys.readouterr().out
    assert main([*args, "--zoom", '{"zoom_small_px": 0}']) == 0
    assert "zoom (" not in capsys.readouterr().out
    assert main([*args, "--zoom", '{"zoom_small": 30}']) == 2
    assert "--zoom" in capsys.readouterr().err
    assert main([*args, "--zoom", '{"zoom_factor": 0.5}']) == 2
    assert "zoom_factor" in capsys.readouterr().err
