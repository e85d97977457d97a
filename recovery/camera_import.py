"""Camera intake: intrinsics from calibration files, scaled to the working image size.

Reads, with OpenCV's own parser (cv2.FileStorage; no YAML package needed):

- **OpenCV calibration files**, YAML or XML, as written by ``cv2.FileStorage`` after
  ``cv2.calibrateCamera`` / ``cv2.fisheye.calibrate`` (the OpenCV samples' layout):
  ``camera_matrix`` (or ``cameraMatrix``, ``K``), ``distortion_coefficients`` (or ``distCoeffs``,
  ``dist_coeffs``, ``D``) with 4, 5, 8, 12 or 14 values, and the calibrated size as
  ``image_width`` / ``image_height`` (or ``imageSize`` / ``image_size`` = [w, h], or ``width`` /
  ``height``). A fisheye file says so with ``distortion_model: fisheye`` (or ``equidistant``) or
  is imported with ``model="fisheye"``.
- **ROS CameraInfo YAML**: the camera_calibration / camera_info_manager file (``image_width``,
  ``image_height``, ``camera_matrix: {rows, cols, data}``, ``distortion_model``,
  ``distortion_coefficients: {data}``) and a CameraInfo message dumped as YAML (ROS 1 ``K``,
  ``D``, ``width``, ``height``; ROS 2 ``k``, ``d``). Distortion models: ``plumb_bob`` (5
  coefficients), ``rational_polynomial`` (8), ``equidistant`` / ``fisheye`` (4, cv2.fisheye).

Scaling from the calibrated size (native) to the working size follows the pixel-centre convention
of the rest of the library (``recovery.keypoints.posing``): f' = f s, c' = (c + 0.5) s - 0.5 with
s = working / native per axis; distortion acts on normalised coordinates and does not change. The
two sizes must have the same aspect ratio (the library resizes whole frames, it does not crop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CameraImportError", "Intrinsics", "read_camera_file", "camera_toml"]

#: ROS distortion_model -> (our camera.model, accepted coefficient counts)
ROS_MODELS = {"plumb_bob": ("pinhole", (4, 5)), "rational_polynomial": ("pinhole", (8,)),
              "equidistant": ("fisheye", (4,)), "fisheye": ("fisheye", (4,)),
              "pinhole": ("pinhole", (4, 5, 8, 12, 14))}
K_KEYS = ("camera_matrix", "cameramatrix", "k", "intrinsic_matrix", "intrinsics", "m")
D_KEYS = ("distortion_coefficients", "distcoeffs", "dist_coeffs", "distortion", "d",
          "dist_coeff")


class CameraImportError(ValueError):
    """A calibration file that cannot be read or does not hold a usable camera (names the file
    and the key)."""


@dataclass(frozen=True)
class Intrinsics:
    """A camera's intrinsics at ``width`` x ``height`` px: K (3x3), OpenCV distortion, model
    ("pinhole" / "fisheye"), and where it came from (``source``, ``name``)."""

    width: int
    height: int
    K: np.ndarray
    distortion: tuple[float, ...]
    model: str = "pinhole"
    source: str = ""
    name: str = ""

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def scaled(self, width: int, height: int, aspect_tol: float = 0.01) -> Intrinsics:
        """The same camera at ``width`` x ``height`` (see the module doc for the convention)."""
        if width <= 0 or height <= 0:
            raise CameraImportError(f"working size must be > 0, got {width}x{height}")
        sx, sy = width / self.width, height / self.height
        if abs(sx / sy - 1.0) > aspect_tol:
            raise CameraImportError(
                f"{self.source or 'calibration'}: calibrated at {self.width}x{self.height} "
                f"(aspect {self.width / self.height:.4f}), working size {width}x{height} (aspect "
                f"{width / height:.4f}): the aspect ratios differ, so the frames would be cropped, "
                f"not resized; pick a working size of the same aspect ratio")
        K = self.K.astype(float).copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return Intrinsics(int(width), int(height), K, self.distortion, self.model, self.source,
                          self.name)


# --------------------------------------------------------------------------------- parsing
def _node_value(node) -> Any:
    """A cv2.FileNode as Python: matrix -> ndarray, map -> dict, seq -> list, scalar."""
    if node is None or node.empty() or node.isNone():
        return None
    if node.isMap():
        keys = list(node.keys())
        if "dt" in keys and "data" in keys:  # an !!opencv-matrix / type_id="opencv-matrix"
            import cv2

            try:
                mat = node.mat()
            except cv2.error:
                mat = None
            if mat is not None:
                return np.asarray(mat, dtype=float)
        return {key: _node_value(node.getNode(key)) for key in keys}
    if node.isSeq():
        return [_node_value(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    return None


def _load(path: Path) -> dict[str, Any]:
    import cv2

    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise CameraImportError(f"cannot read {path}: {exc.strerror}") from exc
    head = text.lstrip()[:200].lower()
    is_xml = head.startswith("<?xml") or head.startswith("<opencv_storage")
    try:
        if is_xml or head.startswith("%yaml"):
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        else:  # plain YAML (ROS): parse from memory as YAML
            fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY
                                 | cv2.FILE_STORAGE_FORMAT_YAML)
    except (cv2.error, SystemError) as exc:  # the binding wraps parse errors in SystemError
        cause = exc.__cause__ or exc.__context__ or exc
        detail = (str(cause).strip().splitlines() or [type(cause).__name__])[-1]
        raise CameraImportError(f"{path}: not an OpenCV YAML/XML or ROS YAML file "
                                f"({detail})") from exc
    if not fs.isOpened():
        raise CameraImportError(f"{path}: cannot parse as OpenCV YAML/XML or ROS YAML")
    try:
        root = fs.root()
        data = {key: _node_value(root.getNode(key)) for key in root.keys()}
    finally:
        fs.release()
    return data


def _find(data: dict[str, Any], keys: tuple[str, ...]) -> tuple[str, Any] | tuple[None, None]:
    lower = {k.lower(): k for k in data}
    for key in keys:
        if key in lower and data[lower[key]] is not None:
            return lower[key], data[lower[key]]
    return None, None


def _matrix(value: Any, key: str, path: Path) -> np.ndarray:
    """An ndarray from an OpenCV matrix, a ROS {rows, cols, data} map or a flat list."""
    if isinstance(value, dict):
        lower = {k.lower(): v for k, v in value.items()}
        if "data" not in lower:
            raise CameraImportError(f"{path}: {key}: expected a matrix or {{rows, cols, data}}")
        arr = np.asarray(lower["data"], dtype=float)
        rows, cols = lower.get("rows"), lower.get("cols")
        if rows and cols:
            if arr.size != rows * cols:
                raise CameraImportError(f"{path}: {key}: {arr.size} values for a "
                                        f"{rows}x{cols} matrix")
            arr = arr.reshape(int(rows), int(cols))
        return arr
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CameraImportError(f"{path}: {key}: not a numeric matrix ({value!r})") from exc


def _size(data: dict[str, Any], path: Path) -> tuple[int, int]:
    for wk, hk in (("image_width", "image_height"), ("width", "height"),
                   ("imagewidth", "imageheight")):
        _, w = _find(data, (wk,))
        _, h = _find(data, (hk,))
        if w is not None and h is not None:
            return int(w), int(h)
    key, size = _find(data, ("imagesize", "image_size", "resolution"))
    if size is not None:
        arr = _matrix(size, key, path).reshape(-1)
        if arr.size == 2:
            return int(arr[0]), int(arr[1])
    raise CameraImportError(f"{path}: no calibrated image size (image_width / image_height, "
                            f"width / height or imageSize); the intrinsics cannot be scaled "
                            f"without it")


def read_camera_file(path: str | Path, model: str | None = None) -> Intrinsics:
    """Intrinsics at the calibrated size from an OpenCV YAML/XML or ROS CameraInfo YAML file.

    ``model``: "pinhole" / "fisheye" overrides what the file says (an OpenCV fisheye
    calibration usually does not say it).
    """
    path = Path(path)
    data = _load(path)
    k_key, k_val = _find(data, K_KEYS)
    if k_val is None:
        raise CameraImportError(f"{path}: no camera matrix (one of {', '.join(K_KEYS)}); "
                                f"keys are {sorted(data)}")
    K = _matrix(k_val, k_key, path)
    if K.size != 9:
        raise CameraImportError(f"{path}: {k_key}: expected 9 values (3x3), got {K.size}")
    K = K.reshape(3, 3)
    if not (np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1.0
            and K[1, 0] == 0 and K[2, 0] == 0 and K[2, 1] == 0):
        raise CameraImportError(f"{path}: {k_key}: not an intrinsics matrix {K.tolist()}")
    if K[0, 1] != 0:
        raise CameraImportError(f"{path}: {k_key}: skew {K[0, 1]} is not supported (the "
                                f"library's camera has fx, fy, cx, cy only)")
    d_key, d_val = _find(data, D_KEYS)
    dist = np.zeros(5) if d_val is None else _matrix(d_val, d_key, path).reshape(-1)
    if not np.all(np.isfinite(dist)):
        raise CameraImportError(f"{path}: {d_key}: not finite {dist.tolist()}")
    _, ros_model = _find(data, ("distortion_model", "camera_model", "model"))
    source = "opencv" if any(k in data for k in ("camera_matrix", "cameraMatrix")) \
        and ros_model is None else "ros"
    if isinstance(ros_model, str):
        name = ros_model.strip().lower()
        if name not in ROS_MODELS:
            raise CameraImportError(f"{path}: distortion_model {ros_model!r} is not supported "
                                    f"(one of {', '.join(ROS_MODELS)})")
        file_model, counts = ROS_MODELS[name]
        if dist.size not in counts:
            if name == "plumb_bob" and dist.size == 0:
                dist = np.zeros(5)
            else:
                raise CameraImportError(f"{path}: distortion_model {name} takes "
                                        f"{' or '.join(map(str, counts))} coefficients, got "
                                        f"{dist.size}")
    else:
        file_model = "pinhole"
    cam_model = model or file_model
    if cam_model == "fisheye":
        if dist.size != 4:
            raise CameraImportError(f"{path}: a fisheye camera needs 4 distortion coefficients "
                                    f"(k1..k4), got {dist.size}")
    elif cam_model == "pinhole":
        if dist.size not in (4, 5, 8, 12, 14):
            raise CameraImportError(f"{path}: {d_key}: OpenCV's model takes 4, 5, 8, 12 or 14 "
                                    f"coefficients, got {dist.size}")
    else:
        raise CameraImportError(f"model must be 'pinhole' or 'fisheye', got {model!r}")
    width, height = _size(data, path)
    if width <= 0 or height <= 0:
        raise CameraImportError(f"{path}: calibrated size {width}x{height} must be > 0")
    _, cam_name = _find(data, ("camera_name",))
    return Intrinsics(width, height, K, tuple(float(v) for v in dist), cam_model,
                      f"{source}:{path.name}", str(cam_name or ""))


def _num(v: float) -> str:
    r = repr(float(v))
    return r if ("." in r or "e" in r or "inf" in r or "nan" in r) else r + ".0"


def camera_toml(native: Intrinsics, working: Intrinsics) -> str:
    """A ``[camera]`` TOML block: the calibrated size as native_width/height, the intrinsics at
    the working size."""
    if not all(math.isfinite(v) for v in (working.fx, working.fy, working.cx, working.cy)):
        raise CameraImportError("intrinsics are not finite")
    dist = ", ".join(_num(v) for v in working.distortion)
    origin = f"{native.source}{' (' + native.name + ')' if native.name else ''}"
    return "\n".join([
        f"# imported from {origin}: calibrated at {native.width}x{native.height}, "
        f"scaled to {working.width}x{working.height}",
        "[camera]",
        f"native_width = {native.width}",
        f"native_height = {native.height}",
        f"width = {working.width}",
        f"height = {working.height}",
        f"fx = {_num(working.fx)}",
        f"fy = {_num(working.fy)}",
        f"cx = {_num(working.cx)}",
        f"cy = {_num(working.cy)}",
        f"distortion = [{dist}]",
        f'model = "{working.model}"',
        "",
    ])
