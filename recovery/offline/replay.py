"""Offline replay: re-run a tracker on the detections of an MCAP recording and score it.

A recording (written by :class:`recovery.offline.recording.RecordingWriter`, e.g. from the
simulated world's ``hil.scenario.Scenario``) holds, per camera frame at time ``t`` (s):
the measured track speeds the live system was given (``/tracks``), the detection it saw
(``/detection``, with the size of the image its corners are in), its estimate (``/estimate``) and
the true pose (``/ground_truth``); ``/calibration`` holds the camera-to-world calibration the live
system computed, at the frame it did so. Replay feeds the same inputs in the same order through
the same code (:meth:`recovery.system.RecoverySystem.observe` / ``observe_tracks`` and the
tracker's ``predict``/``estimate`` as ``control`` calls them), so with the live tracker and
configuration it reproduces the live estimates exactly; with another tracker or other noise
parameters it shows what they would have estimated from the same data.

Scores (:class:`ReplayMetrics`): position and yaw RMSE against ground truth, NEES of the pose
(x, y, yaw; 3 degrees of freedom) and NIS of the corner updates, each with its chi-square 95 %
interval, and outlier counts (gated measurements, corners rejected by the single-corner gate).
Frames: poses in F^W (m, rad), pixels of the recorded images.

Re-detection (``replay(..., redetect=True)``, ``ugv-recovery replay --redetect``): the detector
(the configured model or another) runs again on the recorded camera images (/camera/image), each
in the region the live system searched (:meth:`RecoverySystem.detection_roi` with the recorded
state of the frame before), and the trackers are fed from those detections; the comparison with
the recorded detections is :class:`RedetectStats`. Recording versions 1 and 2 are read
(``recovery.offline.recording``); a newer one is refused naming its version.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from recovery.config import Config
from recovery.offline.recording import RecordingError

if TYPE_CHECKING:
    from estimators.base import Tracker
    from estimators.types import Estimate, TrackerStats, UpdateOutcome

#: Config keys a replay may override ("section.key"), with the sections they live in.
OVERRIDABLE_SECTIONS = ("noise", "tracker")

__all__ = ["RecordingError", "Recording", "RecordedFrame", "load_recording", "replay",
           "replay_many", "override_config", "ReplayResult", "ReplayMetrics", "RedetectStats",
           "make_detector", "camera_mismatch"]


@dataclass(frozen=True)
class RecordedFrame:
    """One camera frame of a recording (t in s on the run's clock).

    Attributes:
        t: frame time, s (the exact float the live system used).
        detection: the UgvDetection the live system was given, or None (nothing seen).
        image_size: (width, height) px of the image the corners are in; None: the camera's.
        tracks: measured (left, right) track speeds, m/s, given before the detection; or None.
        truth: true (x, y, yaw) in F^W (m, rad), or None.
        live: the live estimate (x, y, yaw, v, omega) and its 5x5 covariance, or None.
        state: the supervisor state after the live step at ``t`` (/supervisor, or /command in
            version 1), or None.
        image: the /camera/image record (foxglove.CompressedImage, base64 JPEG) of the frame,
            loaded only with ``load_recording(..., images=True)``; None otherwise or if none.
    """

    t: float
    detection: Any = None
    image_size: tuple[int, int] | None = None
    tracks: tuple[float, float] | None = None
    truth: tuple[float, float, float] | None = None
    live: tuple[np.ndarray, np.ndarray] | None = None
    state: str | None = None
    image: dict[str, Any] | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Recording:
    """The frames of one recording and the calibration the live system used (None: unrecorded,
    replay recomputes it from the calibration frames as the live system did).

    ``truncated_at``: byte offset where a file whose writer was killed (no footer) stops, None
    for a finished file; ``lost_bytes``: what lay after it. ``calibration_cov``: the 6x6
    covariance of the recorded calibration, None where unrecorded; ``calibration_bias_px``: the
    detector bias the live system assumed for it (a recomputed calibration uses it too)."""

    path: str
    frames: tuple[RecordedFrame, ...]
    calibration: Any = None
    calibration_t: float | None = None
    truncated_at: int | None = None
    lost_bytes: int = 0
    calibration_cov: np.ndarray | None = None
    calibration_bias_px: float | None = None
    version: int = 1
    camera: dict[str, Any] | None = None
    images: int = 0


class _Fields:
    """Typed access to one recorded JSON record; every failure names the record's position."""

    def __init__(self, where: str, rec: Mapping[str, Any]) -> None:
        self.where, self.rec = where, rec

    def fail(self, key: str, what: str) -> RecordingError:
        value = self.rec.get(key, "<missing>")
        return RecordingError(f"{self.where}: '{key}' {what}, got {str(value)[:60]}")

    def num(self, key: str, optional: bool = False) -> float:
        v = self.rec.get(key)
        if v is None and optional:
            return math.nan
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(key, "must be a finite number")
        return float(v)

    def array(self, key: str, shape: tuple[int, ...], kind: str = "num",
              nullable: bool = False) -> np.ndarray:
        v = self.rec.get(key)
        try:
            if kind == "bool":
                arr = np.array(v, dtype=object)
                if arr.shape != shape or not all(isinstance(x, bool) for x in arr.flat):
                    raise ValueError
                return arr.astype(bool)
            arr = np.array(v, dtype=object)
            if arr.shape != shape:
                raise ValueError
            out = np.empty(shape, float)
            for i, x in np.ndenumerate(arr):
                if x is None and nullable:
                    out[i] = math.nan
                elif isinstance(x, bool) or not isinstance(x, (int, float)) \
                        or not math.isfinite(x):
                    raise ValueError
                else:
                    out[i] = float(x)
            return out
        except (ValueError, TypeError):
            what = "true/false" if kind == "bool" else "finite numbers" + \
                (" or null" if nullable else "")
            raise self.fail(key, f"must be {'x'.join(map(str, shape))} {what}") from None


def _detection(f: _Fields) -> tuple[Any, tuple[int, int] | None]:
    from recovery.keypoints.types import UgvDetection

    size = f.rec.get("image_size")
    if size is not None:
        wh = f.array("image_size", (2,))
        if not np.all(wh >= 1) or not np.all(wh == np.round(wh)):
            raise f.fail("image_size", "must be [width, height] in whole pixels >= 1")
        size = (int(wh[0]), int(wh[1]))
    if f.rec.get("corners") is None:
        return None, size
    return UgvDetection(corners=f.array("corners", (4, 2), nullable=True),
                        present=f.array("present", (4,), "bool"),
                        inferred=f.array("inferred", (4,), "bool"),
                        scores=f.array("scores", (4,), nullable=True),
                        score=f.num("score")), size


def load_recording(path: str | Path, images: bool = False) -> Recording:
    """Read a Scenario recording into frames (grouped by their time, to the nanosecond).

    Reads recording versions 1 (untyped, before the Foxglove channels) and 2 (``version``);
    a newer one is refused naming its version. ``images``: also keep each frame's
    /camera/image record (for :func:`replay` with ``redetect``; ``images`` counts them).
    ``camera``: the first /camera/calibration (foxglove.CameraCalibration), None in version 1.

    A file whose writer was killed (no footer) is read up to its last complete chunk
    (``truncated_at``). Raises :class:`RecordingError`, naming the byte offset of the record,
    when the file is not readable as MCAP, a CRC does not match, a record lacks a field replay
    needs or holds a wrong value, or there are no detections.
    """
    from recovery.calibration import Calibration
    from recovery.offline.recording import RECORDING_VERSION, scan_recording

    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording (`ugv-recovery demo --out DIR` records "
                             f"one as DIR/run.mcap)")
    topics = ("/detection", "/tracks", "/ground_truth", "/estimate", "/calibration", "/command",
              "/supervisor", "/camera/calibration") + (("/camera/image",) if images else ())
    scan = scan_recording(path, topics=topics)
    if scan.version > RECORDING_VERSION:
        raise RecordingError(f"{path}: recording version {scan.version} is newer than this "
                             f"ugv-recovery reads (versions 1 to {RECORDING_VERSION}); update "
                             f"ugv-recovery to replay it")
    by_ns: dict[int, dict[str, Any]] = {}
    calibration, calibration_t, calibration_cov, bias_px = None, None, None, None
    camera: dict[str, Any] | None = None
    n_images = 0
    for msg in scan.messages:
        f = _Fields(f"{path}: {msg.topic} record at byte {msg.offset} (t={msg.t:.3f} s)",
                    msg.record)
        t = f.num("t") if "t" in msg.record else msg.t
        if msg.topic == "/calibration":
            if "T_world_cam" in msg.record and calibration is None:
                n = msg.record.get("n_frames", 0)
                if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                    raise f.fail("n_frames", "must be a whole number >= 0")
                corners = msg.record.get("n_corners", 4)   # older recordings: 4
                if corners not in (3, 4) or isinstance(corners, bool):
                    raise f.fail("n_corners", "must be 3 or 4")
                calibration = Calibration(f.array("T_world_cam", (4, 4)),
                                          f.num("reproj_px", optional=True), n, corners)
                calibration_t = t
                if msg.record.get("cov") is not None:
                    calibration_cov = f.array("cov", (6, 6))
                if msg.record.get("bias_px") is not None:
                    bias_px = f.num("bias_px")
            continue
        if msg.topic == "/camera/calibration":
            if camera is None:
                camera = _camera_calibration(f)
            continue
        g = by_ns.setdefault(int(round(t * 1e9)), {})
        if msg.topic == "/detection":
            g["t"] = t
            g["/detection"] = _detection(f)
        elif msg.topic == "/tracks":
            g["/tracks"] = (f.num("left"), f.num("right"))
        elif msg.topic == "/ground_truth":
            g["/ground_truth"] = (f.num("x"), f.num("y"), f.num("yaw"))
        elif msg.topic == "/estimate":
            g["/estimate"] = (np.array([f.num(k) for k in ("x", "y", "yaw", "v", "omega")]),
                              f.array("cov", (5, 5)))
        elif msg.topic in ("/supervisor", "/command"):
            state = msg.record.get("state")
            if not isinstance(state, str):
                raise f.fail("state", "must be a supervisor state name")
            g.setdefault("state", state)  # /supervisor comes after /command: same value
        elif msg.topic == "/camera/image":
            if not isinstance(msg.record.get("data"), str):
                raise f.fail("data", "must be the base64 image")
            g["image"] = msg.record
    frames = []
    for ns in sorted(by_ns):
        g = by_ns[ns]
        if "/detection" not in g:
            continue
        det, size = g["/detection"]
        n_images += "image" in g
        frames.append(RecordedFrame(t=g["t"], detection=det, image_size=size,
                                    tracks=g.get("/tracks"), truth=g.get("/ground_truth"),
                                    live=g.get("/estimate"), state=g.get("state"),
                                    image=g.get("image")))
    if not frames:
        raise RecordingError(f"{path}: no /detection messages: not a recovery run recording")
    return Recording(str(path), tuple(frames), calibration, calibration_t,
                     scan.truncated_at, scan.lost_bytes, calibration_cov, bias_px,
                     scan.version, camera, n_images)


def _camera_calibration(f: _Fields) -> dict[str, Any]:
    """The fields of a foxglove.CameraCalibration replay checks against the configuration."""
    w, h = f.num("width"), f.num("height")
    model = f.rec.get("distortion_model")
    if not isinstance(model, str):
        raise f.fail("distortion_model", "must be a string")
    d = f.rec.get("D")
    if not isinstance(d, list):
        raise f.fail("D", "must be a list of numbers")
    return {"width": int(w), "height": int(h), "distortion_model": model,
            "K": f.array("K", (9,)).reshape(3, 3), "D": f.array("D", (len(d),))}


def camera_mismatch(recording: Recording, config: Config) -> str | None:
    """Why the recorded camera (/camera/calibration) is not the configuration's camera (K
    scaled to the recorded size, distortion), or None (the same, or not recorded)."""
    from recovery.geometry import camera_model

    rec = recording.camera
    if rec is None:
        return None
    cam = camera_model(config.camera)
    if (rec["width"], rec["height"]) != (cam.width, cam.height):
        cam = cam.scaled(rec["width"], rec["height"])
    d = np.ravel(cam.distortion)
    rd = np.pad(rec["D"], (0, max(0, len(d) - len(rec["D"]))))[:len(d)]
    if not np.allclose(rec["K"], cam.K, rtol=1e-6, atol=1e-6):
        return (f"recorded K {np.round(rec['K'], 2).tolist()} differs from the "
                f"configuration's {np.round(cam.K, 2).tolist()}")
    if not np.allclose(rd, d, rtol=1e-6, atol=1e-9) or np.any(rec["D"][len(d):] != 0):
        return (f"recorded distortion {rec['D'].tolist()} differs from the configuration's "
                f"{d.tolist()}")
    return None


def override_config(config: Config, overrides: Mapping[str, float] | None) -> Config:
    """``config`` with "section.key" values replaced (sections: noise, tracker).

    Raises ValueError naming an unknown or non-numeric key, or a non-finite value.
    """
    if not overrides:
        return config
    sections: dict[str, dict[str, Any]] = {}
    for name, value in overrides.items():
        section, _, key = name.partition(".")
        if section not in OVERRIDABLE_SECTIONS or not key:
            raise ValueError(f"override {name!r}: must be 'section.key' with section in "
                             f"{OVERRIDABLE_SECTIONS}")
        current = getattr(config, section)
        if key not in {f.name for f in dataclasses.fields(current)}:
            raise ValueError(f"override {name!r}: {section} has no key {key!r}")
        if not isinstance(getattr(current, key), (int, float)) or isinstance(value, bool) \
                or not math.isfinite(float(value)):
            raise ValueError(f"override {name!r}: needs a finite number, got {value!r}")
        sections.setdefault(section, {})[key] = float(value)
    from recovery.config import replace

    return replace(config, **{s: dataclasses.replace(getattr(config, s), **kv)
                              for s, kv in sections.items()})


class _OutcomeTap:
    """A tracker (:class:`estimators.base.Tracker`) that keeps the outcome of its last corner
    update (for NIS and gating); every other call goes to the wrapped tracker unchanged.

    It stands in for the system's tracker, so it offers the whole Tracker interface the system
    and the replay use, and nothing else.
    """

    def __init__(self, tracker: Tracker) -> None:
        self._tracker = tracker
        self.last: UpdateOutcome | None = None

    def update_corners(self, t: float, pixels: Any, visible: Any,
                       sigma_px: Any = 2.2) -> UpdateOutcome:
        self.last = self._tracker.update_corners(t, pixels, visible, sigma_px)
        return self.last

    def update_pose(self, t: float, pose_xy_yaw: Any, cov: Any) -> UpdateOutcome:
        return self._tracker.update_pose(t, pose_xy_yaw, cov)

    def update_control(self, t: float, v_left: float, v_right: float) -> None:
        self._tracker.update_control(t, v_left, v_right)

    def predict(self, t: float) -> None:
        self._tracker.predict(t)

    def estimate(self, t: float | None = None) -> Estimate:
        return self._tracker.estimate(t)

    def reset(self, t: float | None = None, pose_xy_yaw: Any = None, cov: Any = None,
              v: float = 0.0, omega: float = 0.0, slip: tuple[float, float] = (1.0, 1.0)
              ) -> None:
        self._tracker.reset(t, pose_xy_yaw, cov, v, omega, slip)

    @property
    def initialised(self) -> bool:
        return self._tracker.initialised

    @property
    def time(self) -> float:
        return self._tracker.time

    @property
    def stats(self) -> TrackerStats:
        return self._tracker.stats


@dataclass
class ReplayResult:
    """Per-frame output of one replay (times s, poses F^W m/rad).

    ``t``, ``est`` (N, 5: x, y, yaw, v, omega), ``cov`` (N, 5, 5) for the frames with an
    estimate; ``truth`` (N, 3) NaN where unrecorded; ``live`` (N, 5) the recorded live estimate,
    NaN where none; ``updates``: (t, accepted, reason, nis, dof, rejected_corners) per corner
    update; ``skipped``: frames without an update by cause ("none", "too few corners").
    """

    tracker: str
    t: np.ndarray
    est: np.ndarray
    cov: np.ndarray
    truth: np.ndarray
    live: np.ndarray
    live_cov: np.ndarray
    updates: list[tuple[float, bool, str, float, int, int]] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)
    calibration_t: float | None = None
    redetect: RedetectStats | None = None

    def metrics(self) -> ReplayMetrics:
        return ReplayMetrics.of(self)


@dataclass(frozen=True)
class ReplayMetrics:
    """Scores of a replay.

    Attributes:
        frames: frames with an estimate and ground truth (the ones scored).
        position_rmse_m, yaw_rmse_deg: RMSE of (x, y) and of the wrapped yaw against ground truth.
        nees_mean: mean NEES of (x, y, yaw) with the estimate's 3x3 covariance (3 if consistent);
            nees_interval: its chi-square 95 % interval for that many independent frames
            (frames are correlated, so the interval is nominal).
        nis_per_dof: sum of NIS / sum of degrees of freedom over applied corner updates (1 if
            consistent), nis_interval its 95 % interval; nis_updates: updates counted.
        updates, gated: corner updates tried, and rejected whole by the gate.
        rejected_corners: single corners rejected by the per-corner gate.
        no_detection, too_few_corners: frames that gave the tracker nothing.
        live_max_abs_diff: max |replay - live| over the recorded estimates and covariances
            (0 when replaying the live tracker and configuration); NaN if none recorded.
    """

    frames: int
    position_rmse_m: float
    yaw_rmse_deg: float
    nees_mean: float
    nees_interval: tuple[float, float]
    nis_per_dof: float
    nis_interval: tuple[float, float]
    nis_updates: int
    updates: int
    gated: int
    rejected_corners: int
    no_detection: int
    too_few_corners: int
    live_max_abs_diff: float

    @classmethod
    def of(cls, r: ReplayResult) -> ReplayMetrics:
        from estimators.consistency import chi2_interval, nees, state_error

        ok = np.all(np.isfinite(r.truth), axis=1) if len(r.t) else np.zeros(0, bool)
        n = int(ok.sum())
        nan2 = (math.nan, math.nan)
        if n:
            err = state_error(r.truth[ok], r.est[ok, :3])
            pos = float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1))))
            yaw = math.degrees(float(np.sqrt(np.mean(err[:, 2] ** 2))))
            nees_vals = [nees(e, P[:3, :3]) for e, P in zip(err, r.cov[ok], strict=True)]
            nees_mean, nees_int = float(np.mean(nees_vals)), chi2_interval(3, n)
        else:
            pos = yaw = nees_mean = math.nan
            nees_int = nan2
        applied = [(u[3], u[4]) for u in r.updates if u[1] and u[4] > 0 and math.isfinite(u[3])]
        dof = sum(d for _, d in applied)
        nis_per_dof = sum(v for v, _ in applied) / dof if dof else math.nan
        live_ok = np.all(np.isfinite(r.live), axis=1) if len(r.t) else np.zeros(0, bool)
        if live_ok.any():
            diff = max(float(np.max(np.abs(r.est[live_ok] - r.live[live_ok]))),
                       float(np.max(np.abs(r.cov[live_ok] - r.live_cov[live_ok]))))
        else:
            diff = math.nan
        return cls(frames=n, position_rmse_m=pos, yaw_rmse_deg=yaw, nees_mean=nees_mean,
                   nees_interval=nees_int, nis_per_dof=nis_per_dof,
                   nis_interval=chi2_interval(1, dof) if dof else nan2, nis_updates=len(applied),
                   updates=len(r.updates), gated=sum(u[2] == "gated" for u in r.updates),
                   rejected_corners=sum(u[5] for u in r.updates),
                   no_detection=r.skipped.get("none", 0),
                   too_few_corners=r.skipped.get("too few corners", 0),
                   live_max_abs_diff=diff)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly (NaN -> None, rounded for reading; the diff stays exact)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                v = [None if not math.isfinite(x) else round(x, 4) for x in v]
            elif isinstance(v, float):
                v = None if not math.isfinite(v) else (v if f.name == "live_max_abs_diff"
                                                       else round(v, 5))
            out[f.name] = v
        return out


@dataclass(frozen=True)
class RedetectStats:
    """How the re-run detector compares with the recorded (live) detections.

    Attributes:
        frames: frames re-detected (every frame with a recorded image).
        compared: frames where both the recorded and the new detection have a UGV.
        corners: corners known (seen or inferred) in both, over the compared frames.
        median_px, p95_px, max_px: their distance (px of the recorded image) between the
            recorded and the new detection; NaN without corners.
        only_recorded, only_new: frames with a UGV in the recorded detection only / the new.
        model: the detector model that re-detected.
    """

    frames: int
    compared: int
    corners: int
    median_px: float
    p95_px: float
    max_px: float
    only_recorded: int
    only_new: int
    model: str

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        for k in ("median_px", "p95_px", "max_px"):
            out[k] = None if not math.isfinite(out[k]) else round(out[k], 4)
        return out


class _Redetector:
    """Re-runs the detector on recorded images, choosing each frame's search region as the live
    system did (:meth:`RecoverySystem.detection_roi`: the supervisor state before the frame is
    the recorded state of the frame before), and compares with the recorded detections."""

    def __init__(self, detector: Any, config: Config, model: str) -> None:
        from recovery.geometry import Scene

        self.detector, self.model = detector, model
        self._mount = Scene.from_config(config)  # the live system's scene before calibration
        self.frames = self.only_recorded = self.only_new = 0
        self.distances: list[float] = []
        self.compared = 0

    def detect(self, system: Any, f: RecordedFrame, previous_state: str | None,
               calibrating: bool) -> tuple[Any, tuple[int, int] | None]:
        from recovery.offline.recording import decode_image
        from recovery.supervisor import State

        if f.image is None:
            return f.detection, f.image_size
        try:
            image = decode_image(f.image)
        except (ValueError, TypeError) as exc:
            raise RecordingError(f"{f.t:.3f} s: recorded camera image: {exc}") from None
        h, w = image.shape[:2]
        if calibrating:  # the live system was in CALIBRATE: it looked where the mount puts it
            px, _ = self._mount.project_corners(np.eye(4))
            scale = np.array([w / self._mount.camera.width, h / self._mount.camera.height])
            roi = (px + 0.5) * scale - 0.5
        else:
            state = State(previous_state) if previous_state else None
            roi = system.detection_roi(f.t, w, h, state=state)
        result = self.detector.detect(image, roi=roi)
        self.frames += 1
        self._compare(f.detection, result.best)
        return result.best, result.image_size

    def _compare(self, recorded: Any, new: Any) -> None:
        if recorded is None or new is None:
            self.only_recorded += recorded is not None
            self.only_new += new is not None
            return
        self.compared += 1
        a, b = np.asarray(recorded.corners, float), np.asarray(new.corners, float)
        both = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
        self.distances += np.linalg.norm(a[both] - b[both], axis=1).tolist()

    def stats(self) -> RedetectStats:
        d = np.asarray(self.distances, float)
        q = (lambda p: float(np.percentile(d, p))) if d.size else (lambda p: math.nan)
        return RedetectStats(self.frames, self.compared, int(d.size), q(50), q(95), q(100),
                             self.only_recorded, self.only_new, self.model)


def make_detector(config: Config, model: str | None = None) -> tuple[Any, str]:
    """The configuration's detector, or ``model`` ("full", "star", "star-authors" or a path)
    instead of the configured one; and the model's name."""
    from recovery import components
    from recovery.config import replace

    det_cfg = config.detector if model is None else dataclasses.replace(config.detector,
                                                                         model=model)
    detector = components.make_detector(replace(config, detector=det_cfg))
    return detector, str(det_cfg.model or "full")


def replay(recording: Recording, config: Config, tracker: str = "ekf",
           overrides: Mapping[str, float] | None = None, redetect: Any = None,
           model: str | None = None) -> ReplayResult:
    """Re-run ``tracker`` ("ekf" or "smoother") on ``recording`` with ``config`` (and
    "section.key" ``overrides`` of its noise/tracker values).

    The calibration is the recorded one (from the frame after it was made on); without one it is
    recomputed from the recorded calibration frames exactly as the live system did.

    ``redetect``: a KeypointDetector (or True: :func:`make_detector` of ``config`` and
    ``model``) re-runs on the recorded camera images (``load_recording(..., images=True)``),
    in the region the live system would have searched, and the trackers get its detections
    instead of the recorded ones (frames without an image keep theirs); the comparison is
    ``ReplayResult.redetect``. Raises RecordingError when the recording has no images.
    """
    import logging

    from recovery.system import RecoverySystem

    why = camera_mismatch(recording, config)
    if why is not None:
        logging.getLogger(__name__).warning("%s: the recorded camera is not the configured "
                                            "one: %s", recording.path, why)
    redetector = None
    if redetect is not None and redetect is not False:
        if recording.images == 0:
            raise RecordingError(f"{recording.path}: no /camera/image frames loaded (a "
                                 f"synthetic-perception run, or loaded without images=True): "
                                 f"nothing to re-detect")
        if redetect is True:
            redetect, name = make_detector(config, model)
        else:
            name = model or str(config.detector.model or "full")
        redetector = _Redetector(redetect, config, name)

    cfg = override_config(config, overrides)
    cal_cov = recording.calibration_cov if recording.calibration is not None else None
    knobs = ({} if recording.calibration_bias_px is None
             else {"calibration_bias_px": recording.calibration_bias_px})
    if recording.calibration is not None:   # what the live system used: replayed as it was,
        knobs.update(calibration_max_mount_shift_m=0.0,   # not checked against [mount] again
                    calibration_max_mount_turn_deg=0.0)
    system = RecoverySystem(cfg, calibration=recording.calibration, calibration_cov=cal_cov,
                            tracker=tracker, controller="baseline", **knobs)
    tap = _OutcomeTap(system.tracker) if system.tracker is not None else None
    if tap is not None:
        system.tracker = tap
    calibration_t = recording.calibration_t
    ts, est, cov, truth, live, live_cov = [], [], [], [], [], []
    updates: list[tuple[float, bool, str, float, int, int]] = []
    skipped: dict[str, int] = {}
    nan5, nan55 = np.full(5, math.nan), np.full((5, 5), math.nan)
    previous_state: str | None = None
    for f in recording.frames:
        state_before, previous_state = previous_state, f.state
        if calibration_t is not None and f.t <= calibration_t:
            if redetector is not None:  # compared, not used: the recorded calibration is
                redetector.detect(system, f, state_before, calibrating=True)
            continue  # the live system spent this frame on calibration
        if f.tracks is not None and system.tracker is not None:
            system.observe_tracks(f.t, *f.tracks)
        if tap is not None:
            tap.last = None
        detection, size = f.detection, f.image_size
        if redetector is not None:
            detection, size = redetector.detect(system, f, state_before,
                                                calibrating=system.calibration is None)
        measurement, _ = system.observe(detection, f.t, size)
        if tap is None and system.tracker is not None:  # calibrated on this frame
            tap = _OutcomeTap(system.tracker)
            system.tracker = tap
            calibration_t = f.t
            continue
        if tap is None:
            continue
        if tap.last is not None:
            o = tap.last
            updates.append((f.t, bool(o.accepted), str(o.reason), float(o.nis), int(o.dof),
                            int(o.rejected_corners)))
        elif measurement in ("none", "too few corners"):
            skipped[measurement] = skipped.get(measurement, 0) + 1
        if not tap.initialised:
            continue
        if f.t > tap.time:
            tap.predict(f.t)
        e = system.world_estimate(tap.estimate())
        ts.append(f.t)
        est.append(e.state5)
        cov.append(np.asarray(e.cov))
        truth.append(np.asarray(f.truth, float) if f.truth is not None else np.full(3, math.nan))
        live.append(f.live[0] if f.live is not None else nan5)
        live_cov.append(f.live[1] if f.live is not None else nan55)

    def stack(rows: list, shape: tuple[int, ...]) -> np.ndarray:
        return np.array(rows, dtype=float) if rows else np.zeros((0, *shape))

    return ReplayResult(tracker=tracker, t=np.array(ts, float), est=stack(est, (5,)),
                        cov=stack(cov, (5, 5)), truth=stack(truth, (3,)), live=stack(live, (5,)),
                        live_cov=stack(live_cov, (5, 5)), updates=updates, skipped=skipped,
                        calibration_t=calibration_t,
                        redetect=None if redetector is None else redetector.stats())


def replay_many(recordings: Iterable[Recording], config: Config, tracker: str = "ekf",
                overrides: Mapping[str, float] | None = None) -> list[ReplayMetrics]:
    """:func:`replay` each recording and score it."""
    return [replay(r, config, tracker, overrides).metrics() for r in recordings]
