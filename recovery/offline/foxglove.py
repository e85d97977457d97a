"""JSON schemas of the recording's channels, and builders of Foxglove's typed messages.

Foxglove's well-known schemas (``foxglove.FrameTransform``, ``foxglove.ImageAnnotations``, ...)
are written in their JSON form (schema encoding ``jsonschema``, message encoding ``json``): the
schema *name* is what Foxglove recognises; the field names follow Foxglove's published schema
reference (docs.foxglove.dev, "Message schemas"). The schemas here are our own JSON-Schema
descriptions of those messages (the fields we write, with ``required`` lists), not copies of
Foxglove's files. The recording's own records (``/detection``, ``/estimate``, ...) have schemas
named ``ugv_recovery.*``.

Conventions of the builders:
- Times: a Foxglove ``timestamp`` is ``{"sec", "nsec"}`` of the same nanosecond count as the
  message's MCAP log time (:func:`timestamp`), so everything is on the run's one time base.
- Frames: ``world`` is F^W, ``ugv`` the estimated F^R (X starboard, Y forward, Z up),
  ``ugv_true`` the simulated true F^R, ``camera`` the calibrated camera (OpenCV optical frame:
  x right, y down, z forward, as Foxglove's camera frames), ``camera_true`` the simulated true
  camera. A ``FrameTransform`` from parent P to child C holds the pose of C in P (``T_P_C``).
- Image annotation points use Foxglove's pixel origin, the top-left corner of the top-left pixel:
  our pixels (centres at integers) plus 0.5.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Frame ids.
WORLD, CAMERA, UGV = "world", "camera", "ugv"
CAMERA_TRUE, UGV_TRUE = "camera_true", "ugv_true"
#: Foxglove's PointsAnnotationType values.
POINTS, LINE_LOOP = 1, 2

# ----------------------------------------------------------------- schema building blocks
_NUM: dict[str, Any] = {"type": "number"}
_INT: dict[str, Any] = {"type": "integer"}
_STR: dict[str, Any] = {"type": "string"}
_BOOL: dict[str, Any] = {"type": "boolean"}
_NUM_OR_NULL: dict[str, Any] = {"type": ["number", "null"]}


def _obj(title: str | None, props: dict[str, Any], required: list[str] | None = None,
         description: str | None = None, **extra: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props,
                           "required": list(props) if required is None else required}
    if title:
        out = {"title": title, **out}
    if description:
        out["description"] = description
    out.update(extra)
    return out


def _arr(items: dict[str, Any], n: int | None = None, description: str | None = None
         ) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "array", "items": items}
    if n is not None:
        out["minItems"] = out["maxItems"] = n
    if description:
        out["description"] = description
    return out


def _matrix(rows: int, cols: int, item: dict[str, Any] = _NUM, description: str = ""
            ) -> dict[str, Any]:
    return _arr(_arr(item, cols), rows, description or f"{rows}x{cols} matrix, row-major rows")


TIME = _obj("time", {"sec": {"type": "integer", "minimum": 0},
                     "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
DURATION = _obj("duration", {"sec": _INT, "nsec": {"type": "integer", "minimum": 0,
                                                   "maximum": 999_999_999}})
VECTOR3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
QUATERNION = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
POSE = _obj("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION})
POINT2 = _obj("foxglove.Point2", {"x": _NUM, "y": _NUM})
COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM},
             description="RGBA, each 0..1")
KEY_VALUE = _obj("foxglove.KeyValuePair", {"key": _STR, "value": _STR})

COMPRESSED_IMAGE = _obj("foxglove.CompressedImage", {
    "timestamp": TIME, "frame_id": _STR,
    "data": {"type": "string", "contentEncoding": "base64"},
    "format": {"type": "string", "description": "jpeg"}},
    description="A compressed camera image")

FRAME_TRANSFORM = _obj("foxglove.FrameTransform", {
    "timestamp": TIME, "parent_frame_id": _STR, "child_frame_id": _STR,
    "translation": VECTOR3, "rotation": QUATERNION},
    description="Pose of the child frame in the parent frame")

CAMERA_CALIBRATION = _obj("foxglove.CameraCalibration", {
    "timestamp": TIME, "frame_id": _STR,
    "width": {"type": "integer", "minimum": 0}, "height": {"type": "integer", "minimum": 0},
    "distortion_model": {"type": "string",
                         "description": "plumb_bob, rational_polynomial or kannala_brandt"},
    "D": _arr(_NUM, description="distortion coefficients in OpenCV's order"),
    "K": _arr(_NUM, 9, "3x3 intrinsic matrix, row-major"),
    "R": _arr(_NUM, 9, "3x3 rectification matrix, row-major (identity: a mono camera)"),
    "P": _arr(_NUM, 12, "3x4 projection matrix, row-major")},
    description="Intrinsics of the camera the images come from, at the images' size")

_POINTS_ANNOTATION = _obj("foxglove.PointsAnnotation", {
    "timestamp": TIME,
    "type": {"type": "integer", "description": "0 unknown, 1 points, 2 line loop, "
                                                "3 line strip, 4 line list"},
    "points": _arr(POINT2), "outline_color": COLOR, "outline_colors": _arr(COLOR),
    "fill_color": COLOR, "thickness": _NUM})
_TEXT_ANNOTATION = _obj("foxglove.TextAnnotation", {
    "timestamp": TIME, "position": POINT2, "text": _STR, "font_size": _NUM,
    "text_color": COLOR, "background_color": COLOR})
_CIRCLE_ANNOTATION = _obj("foxglove.CircleAnnotation", {
    "timestamp": TIME, "position": POINT2, "diameter": _NUM, "thickness": _NUM,
    "fill_color": COLOR, "outline_color": COLOR})
IMAGE_ANNOTATIONS = _obj("foxglove.ImageAnnotations", {
    "circles": _arr(_CIRCLE_ANNOTATION), "points": _arr(_POINTS_ANNOTATION),
    "texts": _arr(_TEXT_ANNOTATION)},
    description="Detected corners and quad on the camera image (pixel origin: the top-left "
                "corner of the top-left pixel)")

POSES_IN_FRAME = _obj("foxglove.PosesInFrame", {
    "timestamp": TIME, "frame_id": _STR, "poses": _arr(POSE)},
    description="Poses of F^R (X starboard, Y forward) along the reference path")

_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
_ARROW = _obj("foxglove.ArrowPrimitive", {
    "pose": POSE, "shaft_length": _NUM, "shaft_diameter": _NUM, "head_length": _NUM,
    "head_diameter": _NUM, "color": COLOR})
_CUBE = _obj("foxglove.CubePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
_SCENE_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": TIME, "frame_id": _STR, "id": _STR, "lifetime": DURATION,
    "frame_locked": _BOOL, "metadata": _arr(KEY_VALUE), "arrows": _arr(_ARROW),
    "cubes": _arr(_CUBE), "spheres": _arr(_SPHERE),
    **{k: {"type": "array", "description": "unused: always empty"}
       for k in ("cylinders", "lines", "triangles", "texts", "models")}})
SCENE_UPDATE = _obj("foxglove.SceneUpdate", {
    "deletions": _arr(_obj("foxglove.SceneEntityDeletion",
                           {"timestamp": TIME, "type": _INT, "id": _STR})),
    "entities": _arr(_SCENE_ENTITY)},
    description="The estimate: body, heading arrow and its 2-sigma position ellipse")

# ----------------------------------------------------------------- our own records
_CORNERS = _arr(_arr(_NUM_OR_NULL, 2), 4, "k1..k4 [x, y] px (pixel centres at integers), "
                                          "null where missing")
_BOOL4 = _arr(_BOOL, 4)

DETECTION = _obj("ugv_recovery.Detection", {
    "t": _NUM, "corners": {**_CORNERS, "type": ["array", "null"],
                           "description": "null: nothing detected"},
    "present": _BOOL4, "inferred": _BOOL4, "scores": _arr(_NUM_OR_NULL, 4), "score": _NUM,
    "image_size": _arr(_INT, 2, "[width, height] of the image the corners are in"),
    "roi": {"type": ["array", "null"], "items": _NUM, "minItems": 4, "maxItems": 4,
            "description": "the crop [x0, y0, x1, y1] px the detector searched; null: the "
                           "whole image"}},
    required=["t", "corners", "image_size"],
    description="The detection the live system was given at t (corners present when not null)")
ESTIMATE = _obj("ugv_recovery.Estimate", {
    "t": _NUM, "x": _NUM, "y": _NUM, "yaw": _NUM, "v": _NUM, "omega": _NUM,
    "cov": _matrix(5, 5, description="covariance of (x, y, yaw, v, omega)")},
    description="The live estimate in F^W (m, rad, m/s, rad/s)")
COMMAND = _obj("ugv_recovery.Command", {
    "t": _NUM, "v_left": _NUM, "v_right": _NUM, "mode": _STR, "status": _STR, "state": _STR},
    required=["t", "v_left", "v_right", "status", "state"],
    description="The track command (m/s) and the supervisor state after the step")
GROUND_TRUTH = _obj("ugv_recovery.GroundTruth", {"t": _NUM, "x": _NUM, "y": _NUM, "yaw": _NUM},
                    description="The simulated true pose in F^W (m, rad)")
CALIBRATION = _obj("ugv_recovery.Calibration", {
    "t": _NUM, "T_world_cam_true": _matrix(4, 4), "T_world_cam": _matrix(4, 4),
    "reproj_px": _NUM_OR_NULL, "n_frames": _INT,
    "n_corners": {"type": "integer", "minimum": 3, "maximum": 4,
                  "description": "corners the calibration used (3: exactly determined)"},
    "cov": {"type": ["array", "null"], "items": _arr(_NUM, 6), "minItems": 6, "maxItems": 6,
            "description": "6x6 covariance of the camera pose (recovery.calibration_cov)"},
    "bias_px": _NUM_OR_NULL},
    required=["t"],
    anyOf=[{"required": ["T_world_cam_true"]}, {"required": ["T_world_cam", "n_frames"]}],
    description="The simulated world's camera (T_world_cam_true, at t = 0) or the calibration "
                "the live system computed and used (T_world_cam, ...)")
TRACKS = _obj("ugv_recovery.TrackSpeeds", {"t": _NUM, "left": _NUM, "right": _NUM},
              description="Measured track speeds (m/s, UGV_STATUS) given to the live system")
CAN_FRAME = _obj("ugv_recovery.CanFrame", {
    "t": _NUM, "id": {"type": "integer", "minimum": 0, "maximum": 0x7FF},
    "name": {"type": ["string", "null"], "description": "DBC message name; null: unknown id"},
    "direction": {"type": "string", "enum": ["carrier->ugv", "ugv->carrier", "unknown"]},
    "signals": {"type": "object", "additionalProperties": _NUM,
                "description": "decoded signal values (physical units of the DBC)"},
    "dlc": _INT, "data": {"type": "string", "description": "payload, hex"},
    "error": {"type": ["string", "null"],
              "description": "why the protocol rejected the frame (CRC, DLC, range); null: ok"}},
    description="One CAN frame seen on the bus at t, decoded with the DBC")
SUPERVISOR = _obj("ugv_recovery.SupervisorState", {
    "t": _NUM, "state": _STR, "measurement": _STR,
    "transitions": _arr(_obj(None, {"t": _NUM, "from": _STR, "to": _STR, "reason": _STR}),
                        description="state changes since the previous frame")},
    description="The supervisor's state after the step at t")

#: topic -> its schema (the schema's title is its MCAP schema name).
TOPIC_SCHEMAS: dict[str, dict[str, Any]] = {
    "/camera/image": COMPRESSED_IMAGE,
    "/camera/calibration": CAMERA_CALIBRATION,
    "/camera/annotations": IMAGE_ANNOTATIONS,
    "/tf": FRAME_TRANSFORM,
    "/viz/estimate": SCENE_UPDATE,
    "/viz/reference_path": POSES_IN_FRAME,
    "/detection": DETECTION,
    "/estimate": ESTIMATE,
    "/command": COMMAND,
    "/ground_truth": GROUND_TRUTH,
    "/calibration": CALIBRATION,
    "/tracks": TRACKS,
    "/can": CAN_FRAME,
    "/supervisor": SUPERVISOR,
}
#: Topics whose messages are Foxglove messages (written as built, no "t" added).
FOXGLOVE_TOPICS = frozenset(t for t, s in TOPIC_SCHEMAS.items()
                            if s["title"].startswith("foxglove."))


# ----------------------------------------------------------------- message builders
def timestamp(ns: int) -> dict[str, int]:
    """Foxglove time of ``ns`` nanoseconds (the same count as the MCAP log time)."""
    return {"sec": int(ns) // 1_000_000_000, "nsec": int(ns) % 1_000_000_000}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def quaternion(R: np.ndarray) -> dict[str, float]:
    """Unit quaternion {x, y, z, w} of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, float)).as_quat()
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


def _vec3(p: Any) -> dict[str, float]:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def pose(T: np.ndarray) -> dict[str, Any]:
    """foxglove.Pose of a 4x4 transform."""
    T = np.asarray(T, float)
    return {"position": _vec3(T[:3, 3]), "orientation": quaternion(T[:3, :3])}


def frame_transform(ns: int, T_parent_child: np.ndarray, parent: str, child: str
                    ) -> dict[str, Any]:
    """foxglove.FrameTransform: the pose of ``child`` in ``parent`` (4x4)."""
    T = np.asarray(T_parent_child, float)
    return {"timestamp": timestamp(ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": _vec3(T[:3, 3]), "rotation": quaternion(T[:3, :3])}


def transform_matrix(message: dict[str, Any]) -> np.ndarray:
    """The 4x4 ``T_parent_child`` of a foxglove.FrameTransform message (the reader's side of
    :func:`frame_transform`)."""
    from scipy.spatial.transform import Rotation

    q, p = message["rotation"], message["translation"]
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).as_matrix()
    T[:3, 3] = [p["x"], p["y"], p["z"]]
    return T


def camera_calibration(ns: int, camera: Any, frame_id: str = CAMERA) -> dict[str, Any]:
    """foxglove.CameraCalibration of a ``recovery.geometry.CameraModel`` (K, distortion, width,
    height, model). Distortion model: ``kannala_brandt`` (fisheye, k1..k4), ``plumb_bob`` (4 or
    5 coefficients; 4 padded with k3 = 0), ``rational_polynomial`` (8; 12 and 14 keep their thin
    prism and tilt terms after the first 8, in OpenCV's order, which Foxglove ignores)."""
    K = np.asarray(camera.K, float)
    D = [float(v) for v in np.ravel(camera.distortion)]
    if camera.model == "fisheye":
        model = "kannala_brandt"
    elif len(D) <= 5:
        model, D = "plumb_bob", D + [0.0] * (5 - len(D))
    else:
        model = "rational_polynomial"
    P = np.hstack([K, np.zeros((3, 1))])
    return {"timestamp": timestamp(ns), "frame_id": frame_id, "width": int(camera.width),
            "height": int(camera.height), "distortion_model": model, "D": D,
            "K": K.ravel().tolist(), "R": np.eye(3).ravel().tolist(), "P": P.ravel().tolist()}


#: Colours of k1..k4 (the overlay's order: front port, rear port, rear starboard, front stb).
CORNER_COLORS = (_color(1.0, 0.2, 0.2), _color(0.2, 0.9, 0.2), _color(0.2, 0.5, 1.0),
                 _color(1.0, 0.9, 0.1))


def image_annotations(ns: int, detection: Any, roi: Any = None) -> dict[str, Any]:
    """foxglove.ImageAnnotations of a ``UgvDetection`` (or None: empty, which clears the
    overlay): the corners seen (POINTS, coloured k1..k4), the quad (LINE_LOOP, when all four
    corners are known, seen or inferred; inferred ones are drawn hollow), labels, and the ROI
    crop the detector searched (grey LINE_LOOP). Every annotation has the image's timestamp."""
    ts = timestamp(ns)
    points: list[dict[str, Any]] = []
    circles: list[dict[str, Any]] = []
    texts: list[dict[str, Any]] = []
    if roi is not None:
        x0, y0, x1, y1 = (float(v) for v in roi)
        points.append({"timestamp": ts, "type": LINE_LOOP,
                       "points": [{"x": x0, "y": y0}, {"x": x1, "y": y0}, {"x": x1, "y": y1},
                                  {"x": x0, "y": y1}],
                       "outline_color": _color(0.6, 0.6, 0.6, 0.8), "outline_colors": [],
                       "fill_color": _color(0, 0, 0, 0), "thickness": 1.0})
    if detection is not None:
        corners = np.asarray(detection.corners, float) + 0.5
        present = np.asarray(detection.present, bool)
        inferred = np.asarray(detection.inferred, bool)
        known = np.all(np.isfinite(corners), axis=1)
        seen = [i for i in range(4) if present[i] and known[i]]
        if seen:
            points.append({"timestamp": ts, "type": POINTS,
                           "points": [{"x": float(corners[i, 0]), "y": float(corners[i, 1])}
                                      for i in seen],
                           "outline_color": _color(1, 1, 1),
                           "outline_colors": [CORNER_COLORS[i] for i in seen],
                           "fill_color": _color(1, 1, 1), "thickness": 6.0})
        if known.all():
            points.append({"timestamp": ts, "type": LINE_LOOP,
                           "points": [{"x": float(x), "y": float(y)} for x, y in corners],
                           "outline_color": _color(0.1, 1.0, 0.6), "outline_colors": [],
                           "fill_color": _color(0.1, 1.0, 0.6, 0.15), "thickness": 2.0})
        for i in range(4):
            if not known[i]:
                continue
            pos = {"x": float(corners[i, 0]), "y": float(corners[i, 1])}
            if inferred[i]:
                circles.append({"timestamp": ts, "position": pos, "diameter": 10.0,
                                "thickness": 2.0, "fill_color": _color(0, 0, 0, 0),
                                "outline_color": CORNER_COLORS[i]})
            texts.append({"timestamp": ts, "position": {"x": pos["x"] + 6, "y": pos["y"] - 6},
                          "text": f"k{i + 1}" + (" (inferred)" if inferred[i] else ""),
                          "font_size": 12.0, "text_color": CORNER_COLORS[i],
                          "background_color": _color(0, 0, 0, 0.5)})
    return {"circles": circles, "points": points, "texts": texts}


def estimate_scene(ns: int, T_world_ugv: np.ndarray, cov: np.ndarray,
                   size_wlh: tuple[float, float, float]) -> dict[str, Any]:
    """foxglove.SceneUpdate of the estimate: the UGV body (a cube in F^R), a heading arrow
    (along F^R's +Y, the driving direction) and the 2-sigma ellipse of the (x, y) covariance
    (a flat sphere; 86 % of a 2-D Gaussian lies inside). Metadata: the standard deviations."""
    T = np.asarray(T_world_ugv, float)
    cov = np.asarray(cov, float)
    ts = timestamp(ns)
    P = 0.5 * (cov[:2, :2] + cov[:2, :2].T)
    vals, vecs = np.linalg.eigh(P)
    vals = np.clip(vals, 0.0, None)
    angle = math.atan2(vecs[1, 1], vecs[0, 1])  # the major axis
    ellipse = np.eye(4)
    c, s = math.cos(angle), math.sin(angle)
    ellipse[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    ellipse[:3, 3] = T[:3, 3]
    heading = T.copy()
    Rz90 = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # arrows point along +X
    heading[:3, :3] = T[:3, :3] @ Rz90
    heading[:3, 3] = T[:3, :3] @ [0.0, 0.0, size_wlh[2] / 2] + T[:3, 3]
    yaw_std = math.degrees(math.sqrt(max(float(cov[2, 2]), 0.0)))
    entity = {
        "timestamp": ts, "frame_id": WORLD, "id": "estimate", "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": "position_std_m", "value": f"{math.sqrt(max(np.trace(P), 0)):.4f}"},
                     {"key": "yaw_std_deg", "value": f"{yaw_std:.3f}"}],
        "arrows": [{"pose": pose(heading), "shaft_length": 0.4, "shaft_diameter": 0.03,
                    "head_length": 0.12, "head_diameter": 0.08,
                    "color": _color(0.1, 1.0, 0.6)}],
        "cubes": [{"pose": pose(T), "size": {"x": size_wlh[0], "y": size_wlh[1],
                                             "z": size_wlh[2]},
                   "color": _color(0.1, 1.0, 0.6, 0.3)}],
        "spheres": [{"pose": pose(ellipse),
                     "size": {"x": 4 * math.sqrt(vals[1]), "y": 4 * math.sqrt(vals[0]),
                              "z": 0.005},
                     "color": _color(1.0, 0.6, 0.1, 0.4)}],
        **{k: [] for k in ("cylinders", "lines", "triangles", "texts", "models")}}
    return {"deletions": [], "entities": [entity]}


def poses_in_frame(ns: int, T_world_ugv: list[np.ndarray]) -> dict[str, Any]:
    """foxglove.PosesInFrame in ``world`` (the reference path: poses of F^R)."""
    return {"timestamp": timestamp(ns), "frame_id": WORLD, "poses": [pose(T) for T in T_world_ugv]}


def missing_required(schema: dict[str, Any], value: Any, where: str = "") -> list[str]:
    """Paths of required fields absent from ``value`` (recursing into objects and arrays of the
    schema), a light check of what the schemas promise (no jsonschema dependency)."""
    out: list[str] = []
    if isinstance(value, dict) and schema.get("type") == "object":
        for key in schema.get("required", []):
            if key not in value:
                out.append(f"{where}.{key}")
        for key, sub in schema.get("properties", {}).items():
            if key in value:
                out += missing_required(sub, value[key], f"{where}.{key}")
    elif isinstance(value, list) and "items" in schema:
        for i, item in enumerate(value):
            out += missing_required(schema["items"], item, f"{where}[{i}]")
    return out
