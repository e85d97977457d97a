"""Loading and checking a UGV-KPNet ONNX model for onnxruntime (the docs/data.md model contract).

Contract: input "image" float32 (N, 3, H, W) normalised RGB; outputs "heatmaps" (N, 5, H/8, W/8)
and "pafs" (N, 8, H/8, W/8); metadata "stride", "variant", "input_height", "input_width".

Models are named "full" / "star" (the shipped UGV-KPNet / UGV-KPNet* in recovery/data/models/) or
given by path. The shipped files' SHA-256 sums live in recovery/data/models/SHA256SUMS (the
``sha256sum`` format) and are checked at every load; a user's own model is checked against an
optional expected sum (``[detector] sha256``). After replacing a shipped model, update the sums
with one command::

    python -m recovery.keypoints.model --write-sums      # rewrite SHA256SUMS
    python -m recovery.keypoints.model --check           # verify the shipped files
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import sys
from collections.abc import Sequence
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
#: The sums file of the shipped models (``sha256sum`` format: "<hex>  <file name>").
SUMS_FILE = MODELS_DIR / "SHA256SUMS"
#: Shipped model names and their files.
SHIPPED = {"full": "ugv_kpnet.onnx", "star": "ugv_kpnet_star.onnx",
           "star-dr": "ugv_kpnet_star_dr.onnx", "star-dr-wide": "ugv_kpnet_star_dr_wide.onnx",
           "star-authors": "ugv_kpnet_star_authors.onnx"}
DEFAULT_PROVIDERS = ("CPUExecutionProvider",)


class ModelError(ValueError):
    """A missing, corrupt or non-conforming ONNX model (the message names the file)."""


@dataclass(frozen=True)
class ModelInfo:
    """What the detector needs to know about a loaded model.

    input_height / input_width: the full-frame network input (px), from the metadata, else the
    graph's static input shape, else 360 x 640. dynamic_hw: whether the graph accepts other input
    sizes (needed for a smaller ROI input). providers: the onnxruntime execution providers the
    session runs on, in priority order. sha256: the file's SHA-256 (hex).
    """

    path: Path
    stride: int
    variant: str
    input_height: int
    input_width: int
    dynamic_hw: bool
    metadata: dict[str, str]
    providers: tuple[str, ...] = DEFAULT_PROVIDERS
    sha256: str = ""


def default_model_path(variant: str = "full") -> Path:
    """The model shipped in the package: ugv_kpnet.onnx (full), ugv_kpnet_star.onnx (star),
    ugv_kpnet_star_dr.onnx (star-dr, UGV-KPNet* trained with domain randomisation),
    ugv_kpnet_star_dr_wide.onnx (star-dr-wide, the same with every channel x 1.5) or
    ugv_kpnet_star_authors.onnx (star-authors, the paper authors' released weights)."""
    if variant not in SHIPPED:
        raise ValueError(f"variant must be one of {sorted(SHIPPED)}, got {variant!r}")
    return MODELS_DIR / SHIPPED[variant]


def resolve_model(model: str | Path | None) -> Path:
    """The ONNX file of a model name or path: None / "" = the shipped full model, "full" /
    "star" / "star-dr" / "star-dr-wide" / "star-authors" = a shipped model, anything else a
    path (``~`` expanded)."""
    if model is None or str(model) == "":
        return default_model_path("full")
    if isinstance(model, str) and model in SHIPPED:
        return default_model_path(model)
    return Path(model).expanduser()


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_sums(path: str | Path | None = None) -> dict[str, str]:
    """{file name: sha256 hex} from a ``sha256sum``-format file (default: the shipped
    SHA256SUMS; {} when it does not exist)."""
    p = Path(path) if path else SUMS_FILE
    if not p.is_file():
        return {}
    sums = {}
    for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split(maxsplit=1)
        if len(parts) != 2 or len(parts[0]) != 64:
            raise ModelError(f"{p}:{n}: not a '<sha256>  <file>' line: {line!r}")
        sums[parts[1].lstrip("*").strip()] = parts[0].lower()
    return sums


def write_sums(directory: str | Path | None = None, path: str | Path | None = None) -> Path:
    """Write the SHA-256 of every ``*.onnx`` in ``directory`` (default: the shipped models) to
    its SHA256SUMS; returns that file."""
    d = Path(directory) if directory else MODELS_DIR
    out = Path(path) if path else d / "SHA256SUMS"
    lines = [f"{file_sha256(f)}  {f.name}" for f in sorted(d.glob("*.onnx"))]
    out.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
    return out


def _is_shipped(p: Path) -> bool:
    try:
        return p.resolve().parent == MODELS_DIR.resolve()
    except OSError:
        return False


def verify_model(p: Path, sha256: str | None = None) -> str:
    """Check the file's SHA-256: against ``sha256`` when given, and for a file in the shipped
    models folder against SHA256SUMS (a shipped file must be listed). Returns the sum; raises
    ModelError on a mismatch or an unreadable file."""
    try:
        digest = file_sha256(p)
    except OSError as exc:
        raise ModelError(f"cannot read ONNX model {p}: {exc.strerror or exc}") from exc
    if sha256:
        want = sha256.strip().lower()
        if digest != want:
            raise ModelError(f"ONNX model {p}: SHA-256 {digest} does not match the expected "
                             f"{want} (detector.sha256): the file is corrupt or another model")
    if _is_shipped(p):
        sums = read_sums(p.resolve().parent / SUMS_FILE.name)
        want = sums.get(p.name)
        if want is None:
            raise ModelError(f"shipped ONNX model {p} has no SHA-256 in SHA256SUMS (after "
                             f"replacing a model run: python -m recovery.keypoints.model "
                             f"--write-sums)")
        if digest != want:
            raise ModelError(f"shipped ONNX model {p} is corrupt: SHA-256 {digest} does not "
                             f"match {want} in SHA256SUMS (reinstall the package; after "
                             f"replacing the model on purpose run: python -m "
                             f"recovery.keypoints.model --write-sums)")
    return digest


def check_providers(providers: Sequence[str] | None) -> tuple[str, ...]:
    """The requested onnxruntime execution providers, checked against the installed build.

    None or empty = CPU only. Raises ModelError naming the provider that is not available and
    the ones that are.
    """
    import onnxruntime as ort

    wanted = tuple(providers) if providers else DEFAULT_PROVIDERS
    available = ort.get_available_providers()
    for name in wanted:
        if not isinstance(name, str) or name not in available:
            raise ModelError(f"onnxruntime execution provider {name!r} is not available in this "
                             f"onnxruntime build (available: {', '.join(available)}); "
                             f"set detector.providers to some of those")
    return wanted


def _dim(d) -> int | None:
    return d if isinstance(d, int) and d > 0 else None


def open_session(path: str | Path | None = None, threads: int = 2,
                 providers: Sequence[str] | None = None, sha256: str | None = None):
    """An onnxruntime session for the model ``path`` (a path, or "full" / "star"; None = shipped
    full model) on ``providers`` (None = CPU), after checking its SHA-256 (see
    :func:`verify_model`).

    Returns (session, ModelInfo). Raises ModelError for a missing, corrupt or unreadable file, a
    graph that does not load, an unavailable provider, or inputs/outputs that break the contract
    (names, channel counts).
    """
    import onnxruntime as ort

    p = resolve_model(path)
    if not p.is_file():
        raise ModelError(f"ONNX model not found: {p} (give a path, or one of the shipped "
                         f"models: {' / '.join(repr(k) for k in SHIPPED)})")
    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    wanted = check_providers(providers)
    digest = verify_model(p, sha256)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.log_severity_level = 3
    try:
        session = ort.InferenceSession(str(p), sess_options=opts, providers=list(wanted))
    except Exception as exc:  # onnxruntime raises several private exception types
        raise ModelError(f"cannot load ONNX model {p}: corrupt or not an ONNX graph ({exc})") \
            from exc
    used = tuple(session.get_providers())
    if wanted[0] not in used:
        raise ModelError(f"model {p}: onnxruntime did not start provider {wanted[0]!r} "
                         f"(running on {list(used)})")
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
                     dynamic_hw=h_static is None and w_static is None, metadata=meta,
                     providers=used, sha256=digest)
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


def main(argv: list[str] | None = None) -> int:
    """``python -m recovery.keypoints.model --write-sums | --check``."""
    parser = argparse.ArgumentParser(prog="python -m recovery.keypoints.model",
                                     description="SHA-256 sums of the shipped ONNX models.")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write-sums", action="store_true",
                       help=f"rewrite {SUMS_FILE} from the *.onnx files there")
    group.add_argument("--check", action="store_true", help="verify the shipped files")
    args = parser.parse_args(argv)
    if args.write_sums:
        out = write_sums()
        print(out.read_text(encoding="utf-8"), end="")
        print(f"wrote {out}", file=sys.stderr)
        return 0
    status = 0
    for f in sorted(MODELS_DIR.glob("*.onnx")):
        try:
            verify_model(f)
            print(f"{f.name}: OK")
        except ModelError as exc:
            print(f"{f.name}: {exc}", file=sys.stderr)
            status = 1
    return status


if __name__ == "__main__":
    raise SystemExit(main())
