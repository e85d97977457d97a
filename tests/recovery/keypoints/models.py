"""Small ONNX models that follow the docs/data.md contract, built inside the tests.

- ``encoder_model``: a fixed stride-8 convolution that reads heatmaps/PAFs encoded in the red
  channel of an image (see ``synth.encode_maps_image``): the detector's whole pipeline can then be
  checked against known corners. Built with onnx.helper (no torch).
- ``tiny_torch_model``: an untrained 3-layer conv net, torch.onnx.export (dynamic H, W).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from recovery.keypoints.preprocess import MEAN_RGB, STD_RGB


def _set_metadata(model, variant: str = "full", h: int = 360, w: int = 640) -> None:
    import onnx

    for k, v in {"stride": "8", "variant": variant, "input_height": str(h),
                 "input_width": str(w)}.items():
        entry = onnx.StringStringEntryProto(key=k, value=v)
        model.metadata_props.append(entry)


#: Pre-built encoder models (so the detector and CLI tests need only onnxruntime, not onnx):
#: variant key -> file in tests/recovery/keypoints/data/. Rebuild them with
#: ``python -m tests.recovery.keypoints.models`` (needs onnx).
DATA_DIR = Path(__file__).resolve().parent / "data"
PREBUILT = {
    (5, 8, None, True): "encoder.onnx",
    (4, 8, None, True): "encoder_hm4.onnx",
    (5, 6, None, True): "encoder_paf6.onnx",
    (5, 8, (360, 640), True): "encoder_static.onnx",
}


def encoder_model(path: Path, n_heatmaps: int = 5, n_pafs: int = 8, static_hw=None,
                  metadata: bool = True) -> Path:
    """Write the map-decoding model to ``path`` (channel counts changeable to test the checks).

    A variant in :data:`PREBUILT` is copied from the committed file (no onnx needed); others are
    built with onnx.helper."""
    key = (n_heatmaps, n_pafs, None if static_hw is None else tuple(static_hw), metadata)
    if key in PREBUILT and (DATA_DIR / PREBUILT[key]).is_file():
        import shutil

        shutil.copyfile(DATA_DIR / PREBUILT[key], path)
        return Path(path)
    return build_encoder_model(path, n_heatmaps, n_pafs, static_hw, metadata)


def build_encoder_model(path: Path, n_heatmaps: int = 5, n_pafs: int = 8, static_hw=None,
                        metadata: bool = True) -> Path:
    """Build the map-decoding model with onnx.helper and save it to ``path``."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    s, m = STD_RGB[0], MEAN_RGB[0]
    nodes, inits, outputs = [], [], []
    first = 0
    for name, n, scale, offset in (("heatmaps", n_heatmaps, 1.0, 0.0),
                                   ("pafs", n_pafs, 2.0, -1.0)):
        W = np.zeros((n, 3, 8, 8), dtype=np.float32)
        for c in range(n):
            k = first + c
            W[c, 0, k // 8, k % 8] = s * scale
        B = np.full(n, m * scale + offset, dtype=np.float32)
        inits += [numpy_helper.from_array(W, f"W_{name}"), numpy_helper.from_array(B, f"B_{name}")]
        nodes.append(helper.make_node("Conv", ["image", f"W_{name}", f"B_{name}"], [name],
                                      kernel_shape=[8, 8], strides=[8, 8]))
        hw = ["h", "w"] if static_hw is None else [static_hw[0] // 8, static_hw[1] // 8]
        outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, ["n", n, *hw]))
        first += n
    in_hw = ["H", "W"] if static_hw is None else list(static_hw)
    graph = helper.make_graph(nodes, "encoder", [helper.make_tensor_value_info(
        "image", TensorProto.FLOAT, ["n", 3, *in_hw])], outputs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    if metadata:
        _set_metadata(model)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def tiny_torch_model(path: Path, seed: int = 0, variant: str = "full") -> Path:
    """Export an untrained stride-8 conv net with the contract's names, shapes and metadata."""
    import onnx
    import torch
    from torch import nn

    torch.manual_seed(seed)

    class Tiny(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.body = nn.Sequential(
                nn.Conv2d(3, 8, 3, stride=2, padding=1), nn.BatchNorm2d(8), nn.ReLU(),
                nn.Conv2d(8, 16, 3, stride=2, padding=1, groups=2), nn.ReLU(),
                nn.Conv2d(16, 16, 3, stride=2, padding=1), nn.ReLU())
            self.hm = nn.Conv2d(16, 5, 1)
            self.paf = nn.Conv2d(16, 8, 1)

        def forward(self, x):
            f = self.body(x)
            return torch.sigmoid(self.hm(f)), torch.tanh(self.paf(f))

    net = Tiny().eval()
    x = torch.zeros(1, 3, 360, 640)
    torch.onnx.export(net, (x,), str(path), input_names=["image"],
                      output_names=["heatmaps", "pafs"], opset_version=17, dynamo=False,
                      dynamic_axes={"image": {0: "n", 2: "h", 3: "w"},
                                    "heatmaps": {0: "n", 2: "h8", 3: "w8"},
                                    "pafs": {0: "n", 2: "h8", 3: "w8"}})
    model = onnx.load(str(path))
    _set_metadata(model, variant)
    onnx.save(model, str(path))
    return path


if __name__ == "__main__":
    DATA_DIR.mkdir(exist_ok=True)
    for (nh, npf, hw, meta), name in PREBUILT.items():
        print(build_encoder_model(DATA_DIR / name, nh, npf, hw, meta))
