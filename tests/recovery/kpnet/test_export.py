"""recovery.kpnet.export: an untrained UGV-KPNet* exported to ONNX runs in the detector with the
same outputs in OpenCV's DNN module, the graph's MAC count equals recovery.kpnet.flops, and a
training checkpoint exports to a dynamic-size ONNX that matches torch and carries its metadata."""

from __future__ import annotations

import cv2
import numpy as np
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch", reason="torch exports the untrained network")
pytest.importorskip("onnx", reason="the exporter needs onnx")

from recovery.kpnet import export, flops  # noqa: E402  (after the torch skip)
from recovery.kpnet import model as kpnet_model  # noqa: E402
from recovery.kpnet.train import TrainConfig, Trainer  # noqa: E402


@pytest.fixture(scope="module")
def star_onnx(tmp_path_factory):
    """An untrained UGV-KPNet* exported by the project's own exporter (recovery.kpnet.export)."""
    torch.manual_seed(0)
    net = kpnet_model.build_model("star").eval()
    path = tmp_path_factory.mktemp("kpnet") / "star.onnx"
    export.export_onnx(net, path, (360, 640))
    assert not net.training
    return net, path


def test_detector_runs_untrained_kpnet_and_opencv_agrees(star_onnx):
    from recovery.keypoints.detector import KeypointDetector
    from recovery.keypoints.preprocess import letterbox

    _, path = star_onnx
    det = KeypointDetector(path, threads=1)
    assert det.info.variant == "star" and det.info.dynamic_hw
    img = np.random.default_rng(1).integers(0, 256, (1080, 1920, 3), dtype=np.uint8)
    res = det.detect(img, return_maps=True)
    assert res.image_size == (1920, 1080) and res.heatmaps.shape == (5, 45, 80)
    roi = det.detect(img, roi=np.array([800.0, 400.0, 1000.0, 560.0]), fallback=False,
                     return_maps=True)
    assert roi.heatmaps.shape == (5, 24, 40) and roi.roi[2] - roi.roi[0] == 960
    net = cv2.dnn.readNetFromONNX(str(path))
    for h, w in ((360, 640), (192, 320)):
        blob, _ = letterbox(img, h, w)
        hm, pafs = det.run_network(blob)
        net.setInput(blob, "image")
        hm2, pafs2 = net.forward(["heatmaps", "pafs"])
        assert np.allclose(hm, hm2, atol=1e-5) and np.allclose(pafs, pafs2, atol=1e-5)
        # ... and both agree with torch itself.
        with torch.no_grad():
            ref = star_onnx[0](torch.from_numpy(blob))[-1]
        assert np.allclose(hm, ref[0].numpy(), atol=1e-4)


def test_graph_macs_match_kpnet_count(star_onnx):
    from recovery.offline.keypoint_eval.graph_stats import graph_stats

    net, path = star_onnx
    g = graph_stats(path, 360, 640)
    assert g["macs"] == flops.count_macs(net, 360, 640)
    # BatchNorm is folded into the convolutions on export: slightly fewer parameters.
    assert 0.9 * flops.count_params(net) < g["params"] <= flops.count_params(net)


def test_checkpoint_exports_and_matches_torch(tiny_coco, tmp_path):
    cfg = TrainConfig(data=str(tiny_coco), val=str(tiny_coco), out=str(tmp_path / "run"),
                      model="star", epochs=1, epoch_size=4, batch=2, crop=(64, 96),
                      input_hw=(96, 160), val_limit=2, seed=1, warmup_steps=1, stages=1,
                      threads=1)
    Trainer(cfg).run(progress=False)
    out = tmp_path / "m.onnx"
    diffs = export.export_checkpoint(tmp_path / "run" / "last.pt", out)
    assert max(diffs.values()) <= 1e-4
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    meta = sess.get_modelmeta().custom_metadata_map
    assert meta["stride"] == "8" and meta["variant"] == "star"
    assert meta["input_height"] == "96" and meta["input_width"] == "160"
    hm, paf = sess.run(["heatmaps", "pafs"], {"image": np.zeros((1, 3, 360, 640), np.float32)})
    assert hm.shape == (1, 5, 45, 80) and paf.shape == (1, 8, 45, 80)  # dynamic height/width
    import onnx
    assert onnx.load(str(out)).opset_import[0].version >= 17
