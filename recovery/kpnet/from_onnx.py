"""Recover a training checkpoint's weights from one of our exported ONNX models (needs torch).

The exporter keeps every parameter and batch-norm buffer as an initializer named after the
PyTorch state dict (prefixed ``net.`` by the export wrapper) and the architecture in the ``spec``
metadata, so a shipped ``.onnx`` is enough to fine-tune from (``train --init CKPT``)::

    python -m recovery.kpnet.from_onnx recovery/data/models/ugv_kpnet_star.onnx --out star.pt

The result has the model weights, the spec and the training minutes recorded in the ONNX
metadata; it has no optimizer state (use ``--init``, not ``--resume``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from recovery.kpnet.model import KPNetSpec, UGVKPNet

PREFIX = "net."


def _conv_module_path(node_name: str) -> str:
    """The torch module path of an exported Conv node: the exporter names each scope level
    relative to its parent, '/net/stages.0/branches.0/branches.0.0/short/short.0/short.0.0/Conv'
    -> 'stages.0.branches.0.0.short.0.0'."""
    parts = [p for p in node_name.split("/") if p]
    if len(parts) < 3 or parts[0] != "net":
        raise ValueError(f"unexpected Conv node name {node_name!r}")
    path: list[str] = []
    prev = ""
    for comp in parts[1:-1]:
        path.append(comp[len(prev) + 1:] if prev and comp.startswith(prev + ".") else comp)
        prev = comp
    return ".".join(path)


def _unfused_bn(model: UGVKPNet, conv_path: str) -> torch.nn.BatchNorm2d | None:
    """The batch norm that follows conv ``a.b.N`` as its sibling ``a.b.N+1``, if any."""
    parent, _, idx = conv_path.rpartition(".")
    if not idx.isdigit():
        return None
    mods = dict(model.named_modules())
    bn = mods.get(f"{parent}.{int(idx) + 1}")
    return bn if isinstance(bn, torch.nn.BatchNorm2d) else None


def checkpoint_from_onnx(path: str | Path, calibration: torch.Tensor | None = None) -> dict:
    """``{"model": state_dict, "spec": ..., "elapsed_s": ...}`` from an exported ONNX file.

    Parameters kept as named initializers are copied. Convolutions that the exporter fused with
    their batch norm come back as the fused kernel, and the batch norm is rebuilt so that its
    eval-mode output is exactly the fused convolution's, with running statistics taken from the
    convolution's own output on ``calibration`` (N, 3, H, W contract input; random data when
    None): then training-mode batch statistics start where the original ones were, and
    fine-tuning starts from the shipped function. Raises ValueError naming what is missing when
    the file is not one of our exports."""
    import onnx
    from onnx import numpy_helper

    proto = onnx.load(str(path))
    meta = {p.key: p.value for p in proto.metadata_props}
    if "spec" not in meta:
        raise ValueError(f"{path}: no 'spec' metadata (not a ugv-recovery UGV-KPNet export)")
    spec = KPNetSpec.from_dict(json.loads(meta["spec"]))
    model = UGVKPNet(spec).eval()
    inits = {i.name: numpy_helper.to_array(i) for i in proto.graph.initializer}
    mods = dict(model.named_modules())
    state = model.state_dict()
    done: set[str] = set()

    def put(key: str, arr: np.ndarray) -> None:
        if tuple(arr.shape) != tuple(state[key].shape):
            raise ValueError(f"{path}: {key} has shape {arr.shape}, the spec wants "
                             f"{tuple(state[key].shape)}")
        state[key] = torch.from_numpy(np.array(arr, copy=True, dtype=np.float32))
        done.add(key)

    for key in state:
        if PREFIX + key in inits:
            put(key, inits[PREFIX + key])
    fused: list[tuple[torch.nn.Conv2d, torch.nn.BatchNorm2d, np.ndarray]] = []
    for node in proto.graph.node:
        if node.op_type != "Conv" or node.input[1] not in inits or \
                node.input[1].startswith(PREFIX):
            continue
        conv_path = _conv_module_path(node.name)
        bn = _unfused_bn(model, conv_path)
        if conv_path not in mods or bn is None:
            raise ValueError(f"{path}: fused Conv {node.name} has no conv + batch norm in the "
                             "model")
        bn_path = [n for n, m in mods.items() if m is bn][0]
        put(f"{conv_path}.weight", inits[node.input[1]])
        bias = inits[node.input[2]] if len(node.input) > 2 else np.zeros(bn.num_features)
        fused.append((mods[conv_path], bn, bias))
        for leaf in ("weight", "bias", "running_mean", "running_var"):
            done.add(f"{bn_path}.{leaf}")
    missing = [k for k in state if k not in done and not k.endswith("num_batches_tracked")]
    if missing:
        raise ValueError(f"{path}: {len(missing)} weights not found (first: {missing[:3]})")
    model.load_state_dict(state)
    # Identity batch norms first, so the calibration pass sees every conv's raw output.
    with torch.no_grad():
        for _, bn, _ in fused:
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0)
            bn.weight.fill_(float(np.sqrt(1.0 + bn.eps)))
            bn.bias.zero_()
    x = calibration if calibration is not None else \
        torch.randn(8, 3, 360, 640, generator=torch.Generator().manual_seed(0))
    # Layer by layer: each batch norm is set before the layers after it see its output.
    for conv, bn, bias in fused:
        seen: list[torch.Tensor] = []
        hook = conv.register_forward_hook(lambda _m, _i, out, seen=seen: seen.append(out))
        with torch.no_grad():
            model(x)
        hook.remove()
        out = seen[0]   # the conv's first call: its own output on the calibration set
        mean, var = out.mean(dim=(0, 2, 3)), out.var(dim=(0, 2, 3))
        with torch.no_grad():
            bn.running_mean.copy_(mean)
            bn.running_var.copy_(var.clamp_min(1e-6))
            bn.weight.copy_(torch.sqrt(bn.running_var + bn.eps))
            bn.bias.copy_(mean + torch.tensor(np.asarray(bias, np.float32)))
    minutes = float(meta.get("train_minutes", 0.0) or 0.0)
    return {"model": model.state_dict(), "spec": spec.to_dict(), "elapsed_s": minutes * 60.0,
            "source_onnx": str(path)}


def calibration_batch(images: list[str], input_hw: tuple[int, int] = (360, 640)) -> torch.Tensor:
    """Contract input (N, 3, H, W) of image files, letterboxed as the detector does."""
    import cv2

    from recovery.keypoints.preprocess import letterbox

    out = []
    for f in images:
        img = cv2.imread(f, cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"cannot read image {f}")
        out.append(letterbox(img, *input_hw)[0][0])
    return torch.from_numpy(np.stack(out))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("onnx", help="an ONNX model exported by ugv-recovery export")
    parser.add_argument("--out", required=True, help="checkpoint to write (.pt)")
    parser.add_argument("--images", nargs="*", default=[],
                        help="frames for the batch-norm statistics (default: random input)")
    args = parser.parse_args(argv)
    calib = calibration_batch(args.images) if args.images else None
    ck = checkpoint_from_onnx(args.onnx, calib)
    torch.save(ck, args.out)
    print(f"wrote {args.out} ({sum(v.numel() for v in ck['model'].values())} values)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
