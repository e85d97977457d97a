"""A training checkpoint recovered from an exported ONNX file computes what the file computes."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from recovery.kpnet.export import export_onnx  # noqa: E402
from recovery.kpnet.from_onnx import checkpoint_from_onnx, main  # noqa: E402
from recovery.kpnet.model import ExportWrapper, KPNetSpec, UGVKPNet, build_model  # noqa: E402


def _trained_like(seed: int = 0) -> UGVKPNet:
    """A star model whose batch norms hold non-trivial statistics (as after training)."""
    torch.manual_seed(seed)
    model = build_model("star")
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.normal_(0, 0.3)
                m.running_var.uniform_(0.5, 2.0)
                m.weight.uniform_(0.5, 1.5)
                m.bias.normal_(0, 0.2)
    return model.eval()


def test_recovered_weights_reproduce_the_onnx_outputs(tmp_path):
    model = _trained_like()
    onnx_path = tmp_path / "m.onnx"
    export_onnx(model, onnx_path, input_hw=(96, 160), dynamic=True)
    x = torch.randn(4, 3, 96, 160, generator=torch.Generator().manual_seed(1))
    ck = checkpoint_from_onnx(onnx_path, calibration=x)
    rebuilt = UGVKPNet(KPNetSpec.from_dict(ck["spec"]))
    rebuilt.load_state_dict(ck["model"])
    rebuilt.eval()
    with torch.no_grad():
        want = ExportWrapper(model)(x)
        got = ExportWrapper(rebuilt)(x)
    for w, g in zip(want, got, strict=True):
        assert float((w - g).abs().max()) < 1e-4
    # in training mode the batch statistics of the calibration frames are the running ones:
    # the recovered net starts fine-tuning from the same function
    rebuilt.train()
    with torch.no_grad():
        first = ExportWrapper(rebuilt)(x)[0]
    rebuilt.eval()
    with torch.no_grad():
        assert float((first - ExportWrapper(rebuilt)(x)[0]).abs().max()) < 0.05


def test_cli_writes_an_init_checkpoint_and_rejects_other_files(tmp_path, capsys):
    model = _trained_like(2)
    onnx_path = tmp_path / "m.onnx"
    export_onnx(model, onnx_path, input_hw=(64, 96), dynamic=False)
    out = tmp_path / "m.pt"
    assert main([str(onnx_path), "--out", str(out)]) == 0
    ck = torch.load(out, weights_only=False)
    assert set(ck) >= {"model", "spec", "elapsed_s"}
    bad = tmp_path / "bad.onnx"
    import onnx
    proto = onnx.load(str(onnx_path))
    del proto.metadata_props[:]
    onnx.save(proto, str(bad))
    with pytest.raises(ValueError, match="no 'spec' metadata"):
        checkpoint_from_onnx(bad)
    assert np.isfinite(ck["elapsed_s"])
