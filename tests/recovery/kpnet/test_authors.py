"""The authors' UGV-KPNet* rebuilt from its state dict, behind our ONNX contract.

The real checkpoint lives outside the repository (shared/authors_model), so the torch tests use
a seeded random state dict of the same layout; the shipped ONNX is tested without torch.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

SHIPPED = (Path(__file__).resolve().parents[3] / "recovery" / "data" / "models"
           / "ugv_kpnet_star_authors.onnx")
REAL_CKPT = (Path(__file__).resolve().parents[4] / "shared" / "authors_model"
             / "robotkp_UGVPoseNet_v0.6_best.pth")


def _frame(w: int = 640, h: int = 360) -> np.ndarray:
    """A synthetic BGR frame: textured ground, a dark box with red/white tape on two edges."""
    rng = np.random.default_rng(3)
    img = rng.integers(60, 140, (h, w, 3), dtype=np.uint8)
    quad = np.array([[260, 170], [380, 160], [400, 240], [250, 255]], np.int32)
    cv2.fillPoly(img, [quad], (40, 40, 45))
    for a, b in ((quad[0], quad[3]), (quad[1], quad[2])):
        for t in np.linspace(0, 1, 8, endpoint=False):
            p, q = a + t * (b - a), a + (t + 1 / 8) * (b - a)
            colour = (0, 0, 220) if int(t * 8) % 2 else (240, 240, 240)
            cv2.line(img, tuple(int(v) for v in p), tuple(int(v) for v in q), colour, 5)
    cv2.circle(img, (300, 200), 14, (235, 235, 235), -1)
    cv2.circle(img, (350, 195), 14, (235, 235, 235), -1)
    return img


def _local_copy(src: Path, tmp_path: Path) -> Path:
    # Load from a copy: the runtime checks files in the shipped folder against SHA256SUMS, which
    # is not this test's subject.
    dst = tmp_path / src.name
    shutil.copyfile(src, dst)
    return dst


# --------------------------------------------------------------------------- no torch needed
def test_shipped_onnx_runs_in_our_detector_with_the_contract_shapes(tmp_path):
    from recovery.keypoints.detector import KeypointDetector

    assert SHIPPED.is_file(), f"missing {SHIPPED}"
    det = KeypointDetector(_local_copy(SHIPPED, tmp_path))
    meta = det.info.metadata
    assert det.info.variant == "star-authors"
    assert meta["licence"] == "MIT (c) 2020 Jie Li"
    assert "waterljwant/UGV-KPNet" in meta["source"]
    assert det.info.stride == 8 and det.info.dynamic_hw
    assert (det.info.input_height, det.info.input_width) == (360, 640)
    res = det.detect(_frame(), return_maps=True)
    assert res.heatmaps.shape == (5, 45, 80) and res.pafs.shape == (8, 45, 80)
    assert np.all(np.isfinite(res.heatmaps)) and np.all(np.isfinite(res.pafs))
    # the model calls almost every cell background (channel 4), as its training targets did
    assert res.heatmaps[4].mean() > 0.8
    assert res.heatmaps[:4].mean() < 0.1
    for u in res.ugvs:
        assert u.corners.shape == (4, 2)
    # another image size goes through the letterbox to the same grid
    res2 = det.detect(_frame(787, 442), return_maps=True)
    assert res2.heatmaps.shape == (5, 45, 80)


def test_licence_ships_beside_the_model():
    lic = SHIPPED.parent / "LICENSE-authors"
    assert lic.is_file()
    text = lic.read_text()
    assert "MIT" in text and "Jie Li" in text


# --------------------------------------------------------------------------- torch
@pytest.fixture(scope="module")
def authors():
    pytest.importorskip("torch")
    from recovery.kpnet import authors as mod

    return mod


def _random_state_dict(mod, seed: int = 0) -> dict:
    import torch

    torch.manual_seed(seed)
    net = mod.AuthorsKPNet()
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 1.5)
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.2, 0.2)
    return {"module." + k: v for k, v in net.state_dict().items()}


@pytest.fixture(scope="module")
def random_ckpt(authors, tmp_path_factory) -> Path:
    import torch

    path = tmp_path_factory.mktemp("authors") / "random.pth"
    torch.save(_random_state_dict(authors), path)
    return path


def test_layout_matches_the_checkpoint_keys(authors, random_ckpt):
    import torch

    sd = torch.load(random_ckpt, weights_only=True)
    n = sum(v.numel() for k, v in sd.items()
            if not k.endswith(("running_mean", "running_var", "num_batches_tracked")))
    assert n == 326_861  # the README's count for the released checkpoint
    assert sd["module.network.stage_2_1.0.banch2.2.weight"].shape == (32, 1, 3, 3)
    assert sd["module.heatmap.weight"].shape == (5, 256, 1, 1)
    model = authors.load_authors_model(random_ckpt)  # strict=True inside
    x = torch.zeros(1, 3, 360, 640)
    hm, paf = model(x)
    assert hm.shape == (1, 5, 45, 80) and paf.shape == (1, 8, 45, 80)


def test_strict_load_rejects_a_missing_key(authors, random_ckpt, tmp_path):
    import torch

    sd = torch.load(random_ckpt, weights_only=True)
    sd.pop("module.paf.bias")
    bad = tmp_path / "bad.pth"
    torch.save(sd, bad)
    with pytest.raises(RuntimeError, match="paf.bias"):
        authors.load_authors_model(bad)


def test_wrapper_feeds_their_bgr_input_and_maps_channels(authors, random_ckpt):
    import torch

    from recovery.keypoints.preprocess import letterbox

    net = authors.load_authors_model(random_ckpt)
    wrapper = authors.AuthorsContract(net).eval()
    img = _frame()
    blob, _ = letterbox(img, 360, 640)  # our runtime's input: RGB, ImageNet-normalised
    theirs = torch.from_numpy(img.astype(np.float32) / 256 - 0.5).permute(2, 0, 1)[None]
    with torch.no_grad():
        ref_hm, ref_paf = net(theirs)
        hm, paf = wrapper(torch.from_numpy(blob))
    ref_hm = ref_hm[:, list(authors.HEATMAP_FROM)]
    idx = [2 * p + k for p in authors.PAF_FROM for k in (0, 1)]
    sign = torch.tensor([s for s in authors.PAF_SIGN for _ in (0, 1)]).reshape(1, 8, 1, 1)
    ref_paf = ref_paf[:, idx] * sign
    assert torch.allclose(hm, ref_hm, atol=1e-4)
    assert torch.allclose(paf, ref_paf, atol=1e-4)
    assert sorted(authors.HEATMAP_FROM) == [0, 1, 2, 3, 4] and authors.HEATMAP_FROM[4] == 4
    assert sorted(authors.PAF_FROM) == [0, 1, 2, 3]


def test_torch_and_onnxruntime_agree_and_detector_loads_it(authors, random_ckpt, tmp_path):
    pytest.importorskip("onnx")
    import onnxruntime as ort
    import torch

    from recovery.keypoints.detector import KeypointDetector

    out = tmp_path / "authors.onnx"
    assert authors.main(["--checkpoint", str(random_ckpt), "--out", str(out)]) == 0
    wrapper = authors.AuthorsContract(authors.load_authors_model(random_ckpt)).eval()
    g = torch.Generator().manual_seed(1234)
    x = torch.randn(1, 3, 360, 640, generator=g)
    with torch.no_grad():
        ref = [t.numpy() for t in wrapper(x)]
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    got = sess.run(["heatmaps", "pafs"], {"image": x.numpy()})
    for r, o in zip(ref, got, strict=True):
        assert r.shape == o.shape
        assert float(np.max(np.abs(r - o))) < 1e-4
    det = KeypointDetector(out)
    assert det.info.variant == "star-authors"
    assert det.info.metadata["licence"] == "MIT (c) 2020 Jie Li"
    res = det.detect(_frame(), return_maps=True)
    assert res.heatmaps.shape == (5, 45, 80) and res.pafs.shape == (8, 45, 80)


def test_export_onnx_wants_a_variant_for_a_foreign_module(authors, random_ckpt, tmp_path):
    pytest.importorskip("onnx")
    from recovery.kpnet.export import export_onnx

    wrapper = authors.AuthorsContract(authors.load_authors_model(random_ckpt))
    with pytest.raises(ValueError, match="variant"):
        export_onnx(wrapper, tmp_path / "x.onnx")


@pytest.mark.skipif(not REAL_CKPT.is_file(), reason="the authors' checkpoint is not here")
def test_real_checkpoint_matches_the_shipped_onnx(authors, tmp_path):
    import onnxruntime as ort
    import torch

    wrapper = authors.AuthorsContract(authors.load_authors_model(REAL_CKPT)).eval()
    x = torch.randn(1, 3, 360, 640, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        ref = [t.numpy() for t in wrapper(x)]
    sess = ort.InferenceSession(str(SHIPPED), providers=["CPUExecutionProvider"])
    got = sess.run(["heatmaps", "pafs"], {"image": x.numpy()})
    for r, o in zip(ref, got, strict=True):
        assert float(np.max(np.abs(r - o))) < 1e-4
