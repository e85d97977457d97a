"""Loading and checking a UGV-KPNet ONNX model for onnxruntime (the DATA.md model contract).

Contract: input "image" float32 (N, 3, H, W) normalised RGB; outputs "heatmaps" (N, 5, H/8, W/8)
and "pafs" (N, 8, H/8, W/8); metadata "stride", "variant", "input_height", "input_width".
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

INPUT_NAME = "image"
HEATMAPS = "heatmaps"
PAFS = "pafs"
N_HEATMAPS = 5
N_PAFS = 8
DEFAULT_INPUT = (360, 640)  # (height, width) px
DEFAULT_STRIDE = 8
MODELS_DIR = Path(__file__).resolve().parent.parent / "data" / "models"


class ModelError(ValueError):
    """A missing, corrupt or non-conforming ONNX model (the message names the file)."""


@dataclass(frozen=True)
class ModelInfo:
    """What the detector needs to know about a loaded model.

    input_height / input_width: the full-frame network input (px), from the metadata, else the
    graph's static input shape, else 360 x 640. dynamic_hw: whether the graph accepts other input
    sizes (needed for a smaller ROI input).
    """

    path: Path
    stride: int
    variant: str
    input_height: int
    input_width: int
    dynamic_hw: bool
    metadata: dict[str, str]


def default_model_path(variant: str = "full") -> Path:
    """The model shipped in the package: ugv_kpnet.onnx (full) or ugv_kpnet_star.onnx (star)."""
    if variant not in ("full", "star"):
        raise ValueError(f"variant must be 'full' or 'star', got {variant!r}")
    return MODELS_DIR / ("ugv_kpnet.onnx" if variant == "full" else "ugv_kpnet_star.onnx")


def _dim(d) -> int | None:
    return d if isinstance(d, int) and d > 0 else None


def open_session(path: str | Path | None = None, threads: int = 2):
    """An onnxruntime CPU session for the model at ``path`` (None = shipped full model).

    Returns (session, ModelInfo). Raises ModelError for a missing or unreadable file, a graph
    that does not load, or inputs/outputs that break the contract (names, channel counts).
    """
    import onnxruntime as ort

    p = Path(path) if path else default_model_path()
    if not p.is_file():
        raise ModelError(f"ONNX model not found: {p} (train and export one, or pass --model)")
    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.log_severity_level = 3
    try:
        session = ort.InferenceSession(str(p), sess_options=opts,
                                       providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises several private exception types
        raise ModelError(f"cannot load ONNX model {p}: corrupt or not an ONNX graph ({exc})") \
            from exc
    inputs = session.get_inputs()
    if len(inputs) != 1 or inputs[0].name != INPUT_NAME:
        raise ModelError(f"model {p}: expected one input named {INPUT_NAME!r}, got "
                         f"{[i.name for i in inputs]}")
    shape = inputs[0].shape
    if len(shape) != 4 or _dim(shape[1]) not in (None, 3):
        raise ModelError(f"model {p}: input {INPUT_NAME!r} must be (N, 3, H, W), got {shape}")
    outputs = {o.name: o.shape for o in session.get_outputs()}
    for name, channels in ((HEATMAPS, N_HEATMAPS), (PAFS, N_PAFS)):
        if name not in outputs:
            raise ModelError(f"model {p}: missing output {name!r} (has {sorted(outputs)})")
        oshape = outputs[name]
        if len(oshape) != 4 or _dim(oshape[1]) not in (None, channels):
            raise ModelError(f"model {p}: output {name!r} must have {channels} channels "
                             f"(N, {channels}, H/8, W/8), got shape {oshape}")
    meta = dict(session.get_modelmeta().custom_metadata_map)
    try:
        stride = int(meta.get("stride", DEFAULT_STRIDE))
        h_static, w_static = _dim(shape[2]), _dim(shape[3])
        in_h = int(meta.get("input_height", h_static or DEFAULT_INPUT[0]))
        in_w = int(meta.get("input_width", w_static or DEFAULT_INPUT[1]))
    except ValueError as exc:
        raise ModelError(f"model {p}: metadata not integers: {meta}") from exc
    if stride < 1 or in_h % stride or in_w % stride:
        raise ModelError(f"model {p}: input {in_h}x{in_w} is not a multiple of stride {stride}")
    if "stride" not in meta:
        log.warning("model %s has no 'stride' metadata; assuming %d", p, stride)
    info = ModelInfo(path=p, stride=stride, variant=meta.get("variant", "unknown"),
                     input_height=h_static or in_h, input_width=w_static or in_w,
                     dynamic_hw=h_static is None and w_static is None, metadata=meta)
    return session, info


def check_outputs(info: ModelInfo, heatmaps: np.ndarray, pafs: np.ndarray,
                  input_hw: tuple[int, int]) -> None:
    """Raise ModelError unless the outputs are (N, 5, H/s, W/s) and (N, 8, H/s, W/s) and finite."""
    h, w = input_hw[0] // info.stride, input_hw[1] // info.stride
    for name, arr, c in ((HEATMAPS, heatmaps, N_HEATMAPS), (PAFS, pafs, N_PAFS)):
        if arr.ndim != 4 or arr.shape[1:] != (c, h, w):
            raise ModelError(f"model {info.path}: output {name!r} has shape {arr.shape}, expected "
                             f"(N, {c}, {h}, {w}) for a {input_hw[0]}x{input_hw[1]} input")
        if not np.all(np.isfinite(arr)):
            raise ModelError(f"model {info.path}: output {name!r} contains NaN or inf")
