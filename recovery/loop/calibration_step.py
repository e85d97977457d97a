"""CALIBRATE: gated detections of the docked UGV averaged into the camera-to-world calibration.

Before the first UGV track the UGV stands on the frame, and ``frames`` detections with at least
``min_corners`` found corners (4, or 3 when one corner may stay hidden) give the camera-to-world
transform (the paper's definition, :mod:`recovery.calibration`). The configured mount says where
the docked UGV's corners must appear (:func:`expected_docked_corners`): only detections whose
found corners all lie within ``gate_px`` of those pixels count, so a stray detection elsewhere
never enters the calibration. A detection read end for end (k1..k4 as k3, k4, k1, k2: the
front taken for the rear, the corner identity being the network's weakest point on real
frames) is relabelled when only that labelling lies within the gate: the top face is a
rectangle, so the docked UGV read half a turn round shows the same four corner pixels, and
the mount says which is which. Corners the network inferred (the assembly's completion) are
not measurements and never count. While it is not complete, every
:data:`REPORT_EVERY_FRAMES` frames a warning says how it stands (usable detections so far, the
most corners any detection found, and, for the frames of :meth:`CalibrationStep.note_image`,
their median brightness, with a hint when it says the camera is under- or over-exposed), so a
camera that never calibrates is not a silent wait. A calibration that cannot be made (PnP finds
no pose) or that puts the camera beyond the mount tolerance
(:func:`recovery.calibration.check_against_mount`) is refused: its frames are discarded and
CALIBRATE starts over (the vehicle waits), with a warning the first time (of each kind: no
pose, beyond the mount) and the count and the last reason in every report after. Pixels are
those of the camera's working size (``camera.width`` x ``camera.height``).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from typing import Any

import numpy as np

from recovery.calibration import Calibration, CalibrationError, calibrate, check_against_mount
from recovery.loop.corners import HALF_TURN, labelling_gaps

log = logging.getLogger(__name__)

#: CALIBRATE says how it stands every this many frames while it is not complete.
REPORT_EVERY_FRAMES = 50
#: Median frame brightness (mean grey level, 0..255) below / above which the report calls the
#: camera under- / over-exposed: a detector trained on exposed frames finds little there.
DARK_BRIGHTNESS = 25.0
BRIGHT_BRIGHTNESS = 230.0


def expected_docked_corners(scene: Any) -> np.ndarray:
    """Pixels (4, 2) of k1..k4 of the UGV docked on the frame, seen from ``scene``'s camera."""
    px, _ = scene.project_corners(np.eye(4))  # F^W is F^R of the docked UGV
    return px


class CalibrationStep:
    """Collects the CALIBRATE frames and computes the calibration and its covariance.

    Args:
        frames: gated detections averaged (``[supervisor] calibration_frames``).
        gate_px: each found corner within this many px of where the mount puts it
            (``[supervisor] calibration_gate_px``).
        bias_px: the detector's systematic corner error (px, per coordinate) that averaging
            does not remove; it enters the covariance (``[noise] calibration_bias_px``).
        min_corners: found corners a detection needs to count, 3 or 4
            (``[supervisor] calibration_min_corners``).
        max_residual_px: 4 averaged corners fitting the UGV's rectangle worse than this (px)
            leave the least sure corner out when 3 may count (``[supervisor]
            calibration_max_residual_px``, :func:`recovery.calibration.calibrate`; 0: no check).
        max_mount_shift_m, max_mount_turn_deg: a calibration whose camera lies farther (m) or
            turned more (degrees) from the configured mount is refused (``[supervisor]
            calibration_max_mount_shift_m`` / ``calibration_max_mount_turn_deg``; 0: no check).
    """

    def __init__(self, frames: int, gate_px: float, bias_px: float,
                 min_corners: int = 4, max_residual_px: float = 0.0,
                 max_mount_shift_m: float = 0.0, max_mount_turn_deg: float = 0.0) -> None:
        if int(frames) < 1:
            raise ValueError(f"calibration_frames must be >= 1, got {frames}")
        if min_corners not in (3, 4):
            raise ValueError(f"calibration_min_corners must be 3 or 4, got {min_corners!r}")
        if not gate_px > 0:
            raise ValueError(f"calibration_gate_px must be > 0, got {gate_px}")
        if not (math.isfinite(bias_px) and bias_px >= 0):
            raise ValueError(f"calibration_bias_px must be finite and >= 0, got {bias_px}")
        if not (math.isfinite(max_residual_px) and max_residual_px >= 0):
            raise ValueError(f"calibration_max_residual_px must be finite and >= 0, got "
                             f"{max_residual_px}")
        for name, limit in (("calibration_max_mount_shift_m", max_mount_shift_m),
                            ("calibration_max_mount_turn_deg", max_mount_turn_deg)):
            if not (math.isfinite(limit) and limit >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {limit}")
        self.frames, self.gate_px, self.bias_px = int(frames), float(gate_px), float(bias_px)
        self.min_corners, self.max_residual_px = int(min_corners), float(max_residual_px)
        self.max_mount_shift_m = float(max_mount_shift_m)
        self.max_mount_turn_deg = float(max_mount_turn_deg)
        self.refused = 0         # calibrations refused so far (each started CALIBRATE over)
        self.half_turns = 0      # detections relabelled half a turn round by the gate
        self._last_refusal = ""
        self._warned: set[type] = set()   # kinds of refusal warned about (the first of each)
        self._collected: list[np.ndarray] = []
        self._scores: list[np.ndarray] = []
        self._gate_warned = False
        self._seen = 0           # frames offered while calibrating (with or without a detection)
        self._most_found = 0     # the most found corners of any detection so far
        self._brightness: deque[float] = deque(maxlen=REPORT_EVERY_FRAMES)  # recent frames'

    def note_image(self, image: np.ndarray) -> None:
        """Note a CALIBRATE frame's brightness (BGR or grey uint8 image; the mean grey level of
        every 4th pixel in each direction) for the report."""
        self._brightness.append(float(np.mean(image[::4, ::4])))

    def offer(self, px: np.ndarray, visible: np.ndarray, scene: Any,
              scores: np.ndarray | None = None) -> np.ndarray | None:
        """One detection's corners ``px`` (4, 2) with their ``visible`` mask (found, not
        inferred) and heatmap ``scores`` (4,; None: unknown); returns the collected frames
        (n, 4, 2, NaN rows for corners not found) once there are enough, else None."""
        visible = np.asarray(visible, dtype=bool)
        self._most_found = max(self._most_found, int(visible.sum()))
        enough = int(visible.sum()) >= self.min_corners
        expected = expected_docked_corners(scene)
        if enough:
            px, visible, scores = self._labelled_to_fit(np.asarray(px, float), visible, scores,
                                                        expected)
        gap = np.linalg.norm(px - expected, axis=1)[visible]
        if enough and bool(np.all(gap <= self.gate_px)):
            self._collected.append(np.where(visible[:, None], px, np.nan))
            self._scores.append(np.where(visible, np.nan if scores is None else scores, np.nan))
        elif enough and not self._gate_warned:
            self._gate_warned = True
            log.warning("CALIBRATE: a detection lies %.0f px from where the configured "
                        "[mount] puts the docked UGV (gate %.0f px); it is not used. Check the "
                        "mount if calibration does not complete.", float(gap.max()), self.gate_px)
        if len(self._collected) >= self.frames:
            return np.stack(self._collected)
        self._count_frame()
        return None

    def _labelled_to_fit(self, px: np.ndarray, visible: np.ndarray, scores: np.ndarray | None,
                         expected: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                        np.ndarray | None]:
        """The detection as given, or relabelled half a turn round (:data:`HALF_TURN`) when
        that labelling puts its found corners within the gate of the ``expected`` docked
        corners and the given one does not, or both do and the turned one lies nearer on
        average (a gate wider than half the quad's diagonal; module doc); counted in
        :attr:`half_turns`, the first one logged. ``visible`` must have a corner."""
        given, turned = labelling_gaps(px, visible, expected)
        turned_fits = bool(np.all(turned <= self.gate_px))
        given_fits = bool(np.all(given <= self.gate_px))
        if not turned_fits or (given_fits and given.mean() <= turned.mean()):
            return px, visible, scores
        if not self.half_turns:
            log.info("CALIBRATE: a detection of the docked UGV read end for end (its front "
                     "taken for the rear) is relabelled by where the [mount] puts its corners")
        self.half_turns += 1
        return (px[HALF_TURN], visible[HALF_TURN],
                None if scores is None else np.asarray(scores)[HALF_TURN])

    def missed(self) -> None:
        """A frame in which nothing was detected."""
        self._count_frame()

    def _count_frame(self) -> None:
        self._seen += 1
        if self._seen % REPORT_EVERY_FRAMES:
            return
        found = (f"the best found {self._most_found} corner(s)" if self._most_found
                 else "no UGV detected at all")
        log.warning("CALIBRATE: %d frames, %d of %d usable detections (each needs >= %d found "
                    "corners within %.0f px of where the configured [mount] puts the docked "
                    "UGV); %s%s%s. Check that the UGV stands on the frame in view, the "
                    "lighting and the mount.", self._seen, len(self._collected), self.frames,
                    self.min_corners, self.gate_px, found, self._exposure_note(),
                    f"; {self.refused} calibration(s) refused, the last: {self._last_refusal}"
                    if self.refused else "")

    def _exposure_note(self) -> str:
        if not self._brightness:
            return ""
        b = float(np.median(self._brightness))
        hint = (" (under-exposed: raise the camera's exposure or gain, or light the scene)"
                if b < DARK_BRIGHTNESS else
                " (over-exposed: lower the camera's exposure or gain)"
                if b > BRIGHT_BRIGHTNESS else "")
        return f"; median frame brightness {b:.0f}/255{hint}"

    def calibrate(self, frames: np.ndarray, scene: Any) -> Calibration:
        """The camera-to-world calibration from the collected frames (recovery.calibration),
        with the corner scores of the frames :meth:`offer` collected when ``frames`` are
        those; once a calibration was refused, the fit check's action is logged at debug level
        (each retry of a static scene would repeat it; a corner it leaves out in the calibration
        finally used is still logged, by :func:`log_calibration`)."""
        scores = np.stack(self._scores) if len(self._scores) == len(frames) else None
        if scores is not None and np.all(np.isnan(scores)):
            scores = None
        return calibrate(frames, scene, min_corners=self.min_corners, scores=scores,
                         max_residual_px=self.max_residual_px, warn=not self.refused)

    def finish(self, frames: np.ndarray, scene: Any) -> tuple[Calibration, np.ndarray] | None:
        """The calibration and its 6x6 covariance from the ``frames`` :meth:`offer` returned,
        ``scene`` being that of the configured mount; None when it is refused (no pose, or
        beyond the mount tolerance): the frames are discarded and collecting starts over."""
        try:
            calibration = self.calibrate(frames, scene)
            self.check_mount(calibration, scene)
        except CalibrationError as exc:
            self._refuse(exc)
            return None
        calibrated = scene.with_camera(calibration.T_world_cam)
        return calibration, self.covariance(frames, calibrated, calibration.left_out)

    def check_mount(self, calibration: Calibration, scene: Any) -> None:
        """CalibrationError if ``calibration`` lies beyond the mount tolerance from ``scene``'s
        camera, the configured mount (:func:`recovery.calibration.check_against_mount`)."""
        check_against_mount(calibration, scene, self.max_mount_shift_m, self.max_mount_turn_deg)

    def admit(self, calibration: Calibration, cov: Any, scene: Any) -> np.ndarray | None:
        """A calibration given to the system (made by CALIBRATE or loaded from a file), checked
        against the configured mount of ``scene`` (:meth:`check_mount`: a saved calibration
        of a camera that moved since is refused too); returns its 6x6 covariance ``cov`` as
        floats (:func:`check_covariance`; None: unknown)."""
        cov = check_covariance(cov)
        self.check_mount(calibration, scene)
        return cov

    def _refuse(self, exc: CalibrationError) -> None:
        self.refused += 1
        self._last_refusal = str(exc)
        self._collected.clear()
        self._scores.clear()
        if type(exc) not in self._warned:      # the first refusal of each kind warns
            self._warned.add(type(exc))
            log.warning("CALIBRATE: %s; collecting new frames (the vehicle waits)", exc)

    def covariance(self, frames: np.ndarray, calibrated_scene: Any,
                   left_out: int | None = None) -> np.ndarray:
        """6x6 covariance of the calibrated camera pose (recovery.calibration_cov), for the
        scene of the calibrated camera, without the corner the calibration ``left_out``
        (:attr:`recovery.calibration.Calibration.left_out`)."""
        from recovery.calibration_cov import calibration_covariance

        if left_out is not None:
            frames = np.array(frames, dtype=float)
            frames[:, left_out] = np.nan
        return calibration_covariance(frames, calibrated_scene, bias_px=self.bias_px)


def check_covariance(cov: Any) -> np.ndarray | None:
    """A saved calibration's 6x6 covariance as floats (None: unknown); ValueError otherwise."""
    if cov is None:
        return None
    cov = np.asarray(cov, float)
    if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
        raise ValueError(f"calibration covariance must be a finite 6x6, got {cov.shape}")
    return cov


def log_calibration(calibration: Calibration) -> None:
    how = ("4 corners" if calibration.n_corners == 4
           else f"{calibration.n_corners} corners, exactly determined: no residual to check it")
    if calibration.left_out is not None:
        how += f"; k{calibration.left_out + 1} left out by the fit check"
    log.info("calibrated: camera at %s m in F^W (%.2f px over %d frames, %s)",
             np.round(calibration.T_world_cam[:3, 3], 3), calibration.reproj_px,
             calibration.n_frames, how)


def with_calibration_cov(estimate: Any, scene: Any, cov: np.ndarray | None) -> Any:
    """The tracker's estimate with the calibration's uncertainty added to its (x, y, yaw)
    covariance (:func:`recovery.calibration_cov.world_pose_covariance`): the trackers work in
    the F^W the calibration defines, so their covariance leaves out how far that F^W may lie
    from the real one. Unchanged when the calibration's 6x6 covariance ``cov`` is unknown."""
    import dataclasses

    from recovery.calibration_cov import world_pose_covariance

    if cov is None:
        return estimate
    full = np.array(estimate.cov, float)
    full[:3, :3] += world_pose_covariance(scene, cov, estimate.x, estimate.y, estimate.yaw)
    full.setflags(write=False)
    return dataclasses.replace(estimate, cov=full)
