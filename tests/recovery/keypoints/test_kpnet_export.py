"""An untrained UGV-KPNet* from recovery.kpnet, exported to ONNX: run by the detector, the same
outputs in OpenCV's DNN module, and the graph's MAC count equal to recovery.kpnet.flops."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch exports the untrained network")
pytest.importorskip("onnx", reason="the exporter needs onnx")
kpnet_model = pytest.importorskip("recovery.kpnet.model", reason="recovery.kpnet not built yet")


@pytest.fixture(scope="module")
def star_onnx(tmp_path_factory):
    """An untrained UGV-KPNet* exported by the project's own exporter (recovery.kpnet.export)."""
    export = pytest.importorskip("recovery.kpnet.export", reason="kpnet exporter not built yet")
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
    from recovery.keypoints.graph_stats import graph_stats

    flops = pytest.importorskip("recovery.kpnet.flops")
    net, path = star_onnx
    g = graph_stats(path, 360, 640)
    assert g["macs"] == flops.count_macs(net, 360, 640)
    # BatchNorm is folded into the convolutions on export: slightly fewer parameters.
    assert 0.9 * flops.count_params(net) < g["params"] <= flops.count_params(net)
