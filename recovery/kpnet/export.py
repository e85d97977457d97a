"""Checkpoint -> ONNX (the docs/data.md model contract), checked and compared with PyTorch.

Input "image" (N, 3, H, W) float32; outputs "heatmaps" (N, 5, H/8, W/8) and "pafs"
(N, 8, H/8, W/8) of the last prediction stage. Batch, height and width are dynamic axes
(the detector runs smaller ROI inputs); metadata_props: stride, variant, input_height,
input_width, plus how the model was trained (target kind and widths, epochs).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import torch

from recovery.kpnet import STRIDE
from recovery.kpnet.model import ExportWrapper, UGVKPNet

log = logging.getLogger(__name__)


class ExportError(RuntimeError):
    """The exported graph failed the checker or differs from PyTorch."""


def export_onnx(model: UGVKPNet | torch.nn.Module, out: str | Path,
                input_hw: tuple[int, int] = (360, 640),
                opset: int = 17, dynamic: bool = True, metadata: dict[str, str] | None = None,
                atol: float = 1e-4, seed: int = 0) -> dict[str, float]:
    """Write ``model`` (eval, fp32) to ``out``; return {"max_abs_diff_heatmaps", ...}.

    ``model``: a UGVKPNet (its last prediction stage is exported), or any module that already
    maps the contract's input to (heatmaps, pafs) (then ``metadata`` must give "variant").

    Raises ExportError when onnx.checker fails or onnxruntime's outputs differ from PyTorch's
    by more than ``atol`` on a seeded random input of ``input_hw`` (and on a smaller one when
    ``dynamic``).
    """
    import onnx
    import onnxruntime as ort

    if opset < 17:
        raise ValueError(f"opset must be >= 17, got {opset}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model = model.to(memory_format=torch.contiguous_format).float().eval()
    is_kpnet = isinstance(model, UGVKPNet)
    if not is_kpnet and "variant" not in (metadata or {}):
        raise ValueError("metadata must give 'variant' for a module that is not a UGVKPNet")
    wrapper = (ExportWrapper(model) if is_kpnet else model).eval()
    h, w = input_hw
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(1, 3, h, w, generator=g)
    axes = {"image": {0: "batch"}, "heatmaps": {0: "batch"}, "pafs": {0: "batch"}}
    if dynamic:
        axes = {"image": {0: "batch", 2: "height", 3: "width"},
                "heatmaps": {0: "batch", 2: "out_height", 3: "out_width"},
                "pafs": {0: "batch", 2: "out_height", 3: "out_width"}}
    tmp = out.with_suffix(".tmp.onnx")
    with torch.no_grad():
        torch.onnx.export(wrapper, (x,), str(tmp), input_names=["image"],
                          output_names=["heatmaps", "pafs"], opset_version=opset,
                          dynamic_axes=axes, do_constant_folding=True, dynamo=False)
    proto = onnx.load(str(tmp))
    meta = {"stride": str(STRIDE), "input_height": str(h), "input_width": str(w)}
    if is_kpnet:
        meta.update(variant=model.spec.variant, spec=json.dumps(model.spec.to_dict()))
    meta.update({k: str(v) for k, v in (metadata or {}).items()})
    del proto.metadata_props[:]
    for k, v in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = k, v
    proto.producer_name = "ugv-recovery kpnet"
    try:
        onnx.checker.check_model(proto, full_check=True)
    except onnx.checker.ValidationError as exc:
        raise ExportError(f"onnx.checker rejected {out}: {exc}") from exc
    onnx.save(proto, str(out))
    tmp.unlink(missing_ok=True)
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    diffs: dict[str, float] = {}
    sizes = [(h, w)] + ([(h // 2 + 4, w // 2 + 8)] if dynamic else [])
    for hh, ww in sizes:
        xi = torch.randn(2 if dynamic else 1, 3, hh, ww, generator=g)
        with torch.no_grad():
            ref_hm, ref_paf = (t.numpy() for t in wrapper(xi))
        got_hm, got_paf = sess.run(["heatmaps", "pafs"], {"image": xi.numpy()})
        if got_hm.shape != ref_hm.shape or got_paf.shape != ref_paf.shape:
            raise ExportError(f"ONNX output shapes {got_hm.shape}, {got_paf.shape} differ from "
                              f"PyTorch {ref_hm.shape}, {ref_paf.shape} at {hh}x{ww}")
        d_hm = float(np.max(np.abs(got_hm - ref_hm)))
        d_paf = float(np.max(np.abs(got_paf - ref_paf)))
        diffs[f"max_abs_diff_heatmaps_{hh}x{ww}"] = d_hm
        diffs[f"max_abs_diff_pafs_{hh}x{ww}"] = d_paf
        if max(d_hm, d_paf) > atol:
            raise ExportError(f"ONNX and PyTorch differ by {max(d_hm, d_paf):.2e} > {atol} at "
                              f"{hh}x{ww}")
    log.info("exported %s (%.1f MB): %s", out, out.stat().st_size / 1e6, diffs)
    return diffs


def export_checkpoint(ckpt: str | Path, out: str | Path, opset: int = 17, dynamic: bool = True,
                      input_hw: tuple[int, int] | None = None,
                      assembler: dict | None = None) -> dict[str, float]:
    """Export a training checkpoint (``last.pt`` / ``best.pt``) with its training metadata.

    ``assembler``: QuadAssembler thresholds tuned for this model (``eval --tune`` on a
    validation split), written as the ``assembler`` metadata the detector uses by default."""
    from recovery.kpnet.train import checkpoint_precision, load_checkpoint_model

    model, ck = load_checkpoint_model(ckpt)
    cfg = ck.get("config", {})
    hw = input_hw or tuple(cfg.get("input_hw", (360, 640)))
    hist = ck.get("history") or [{}]
    prec = checkpoint_precision(ck)  # precision, device, world_size (+ per start / resume)
    meta = {"target": json.dumps(ck.get("target", {})),
            "epochs_trained": str(ck.get("epoch", "")),
            "train_minutes": f"{ck.get('elapsed_s', 0.0) / 60:.1f}",
            "train_config": json.dumps({**{k: cfg.get(k) for k in (
                "data", "optimizer", "batch", "crop", "seed", "epoch_size", "bg_start",
                "bg_step")}, "precision": prec["precision"], "device": prec["device"],
                "world_size": prec["world_size"], "precision_reason": prec["reason"],
                "precision_history": prec["history"]}),
            "last_val": json.dumps({k: v for k, v in hist[-1].items() if k.startswith("val")})}
    if assembler:
        from recovery.keypoints.assembly import QuadAssembler
        QuadAssembler(**assembler)   # refuse unknown or out-of-range thresholds before writing
        meta["assembler"] = json.dumps(assembler, sort_keys=True)
    return export_onnx(model, out, hw, opset, dynamic, meta)
