"""The run-time UGV keypoint detector: onnxruntime + PAF assembly, full frame or ROI.

Per call: check the BGR uint8 image -> letterbox to the network input (full frame, 360 x 640 by
default; or a crop around a predicted region scaled to the smaller ROI input, 192 x 320 by default)
-> ``session.run`` -> :class:`~recovery.keypoints.assembly.QuadAssembler` on the output grid -> map
the corners back to the ORIGINAL image's pixels. No torch at run time.

Full-frame mode can take second looks (:mod:`recovery.keypoints.zoom`; off unless asked for,
on in the shipped configuration): at small, far UGVs (two-pass zoom: candidates under
``zoom_small_px`` are re-detected on a crop around them upsampled by ``zoom_factor``, at most
``zoom_max_passes`` crops per frame, and the two looks fused), and at big, near ones (zoom out:
the whole frame again at ``zoom_out_scale`` of the full-frame scale, its detections of at least
``zoom_out_min_px`` added where the full frame missed their UGV).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path

import numpy as np

from recovery.keypoints.assembly import QuadAssembler
from recovery.keypoints.model import (
    HEATMAPS,
    INPUT_NAME,
    PAFS,
    ModelError,
    ModelInfo,
    check_outputs,
    open_session,
)
from recovery.keypoints.preprocess import Letterbox, check_image, grid_to_input, letterbox, roi_box
from recovery.keypoints.types import DetectionResult, UgvDetection
from recovery.keypoints.zoom import (
    ZOOM_KEYS,
    ZoomSettings,
    add_coarse,
    merge_duplicates,
    pick_replacement,
    present_points,
    same_ugv,
    select_candidates,
)

log = logging.getLogger(__name__)

__all__ = ["KeypointDetector", "ModelError"]


def model_assembler(info: ModelInfo) -> QuadAssembler:
    """The assembler for a model: its metadata ``assembler`` (JSON of QuadAssembler keyword
    arguments, tuned for that model and written at export) over the defaults. A malformed entry
    is a ModelError naming the file."""
    raw = info.metadata.get("assembler")
    if not raw:
        return QuadAssembler(stride=info.stride)
    try:
        params = json.loads(raw)
        if not isinstance(params, dict):
            raise ValueError("not a JSON object")
        return QuadAssembler(stride=info.stride, **params)
    except (ValueError, TypeError) as exc:
        raise ModelError(f"model {info.path}: bad 'assembler' metadata {raw!r}: {exc}") from None


class KeypointDetector:
    """UGV-KPNet over onnxruntime.

    Arguments:
        model_path: ONNX file, or "full" / "star" (shipped in recovery/data/models/); None =
            the shipped full model.
        threads: onnxruntime intra-op threads (CPU provider).
        input_size: (height, width) of the full-frame input; None = the model's (metadata).
        roi_input_size: smallest (height, width) of the ROI input, multiples of the stride. With a
            model exported with dynamic H, W the crop keeps the full-frame scale and its input
            grows in steps of ``roi_multiple`` px when the predicted region needs more (so the
            ROI result matches full frame when the prediction is right, at a fraction of the
            cost). With a static model the ROI crop is fed at the static size (still a zoom, but
            not faster) and a warning is logged.
        roi_multiple: ROI input sizes are multiples of this (px).
        assembler: the QuadAssembler (thresholds); None = the thresholds the model file
            carries (metadata ``assembler``, tuned for that model), else the defaults.
        roi_margin, roi_min_margin_px: growth of the predicted region (fraction of its larger
            side, and at least this many original pixels).
        roi_min_corners: an ROI result is accepted when its best UGV has at least this many
            corners seen by the network and none of them within ``roi_border_px`` (original px)
            of a crop edge that is not an image edge; otherwise the call falls back to full frame.
        validate: run one zero image at load to check the output shapes (catches models whose
            channel counts are only known at run time).
        providers: onnxruntime execution providers in priority order (None = CPU); one that
            this onnxruntime build lacks raises ModelError.
        sha256: the model file's expected SHA-256 (hex); shipped models are always checked
            against recovery/data/models/SHA256SUMS.
        zoom_small_px: two-pass zoom in full-frame mode (0 = off): after the full-frame pass,
            each UGV whose quad is under this size (sqrt of its area, original px), or a partial
            one (2-3 corners) whose corners span less, is detected again on a crop around it
            (the ROI crop rule, ``roi_box``, with the same margins) at ``zoom_factor`` times the
            full-frame input scale; the second pass's detection of that UGV (not cut by the crop
            edge) is fused with it when both are complete (mean corners), replaces it when only
            the second is complete or scores higher (``zoom.pick_replacement``); duplicates
            merge. At most
            ``zoom_max_passes`` crops per frame, best-scoring candidates first. ROI calls that
            are accepted are not zoomed (a fallback to full frame is). Timings of the passes:
            "zoom_preprocess", "zoom_network", "zoom_assembly" (present whenever zoom is on);
            counts in ``zoom_stats``. Off here unless asked for; the configuration turns it
            on (``[detector]`` zoom keys, defaults 45 px, x1.25, 3 passes; from_config).
        zoom_out_scale: zoom out in full-frame mode (0 = off): after the full-frame
            pass (and the zoom), the whole frame is detected again with an input of this share
            of ``input_size`` (rounded up to the stride), which shows a near UGV at a size the
            network reads (its view is a few cells wide); detections of that pass at least
            ``zoom_out_min_px`` big (original px) that are no full-frame detection's UGV are
            added, and a complete one replaces partial full-frame detections of its UGV
            (``zoom.add_coarse``). In [0.1, 1), and the zoom out's input at least 2 output
            cells a side (else ValueError). Needs a model with dynamic H, W (a static one: a
            warning, and the zoom out stays off). Timings "zoom_out_preprocess", "zoom_out_network",
            "zoom_out_assembly" (present whenever it is on); counts in ``zoom_out_stats``. The
            configuration turns it on (x0.5, 60 px; MODELS.md "Zoom out").
    """

    def __init__(self, model_path: str | Path | None = None, threads: int = 2,
                 input_size: tuple[int, int] | None = None,
                 roi_input_size: tuple[int, int] = (192, 320),
                 assembler: QuadAssembler | None = None, roi_margin: float = 0.25,
                 roi_min_margin_px: float = 16.0, roi_min_corners: int = 3,
                 roi_border_px: float = 4.0, roi_multiple: int = 32,
                 validate: bool = True, providers: tuple[str, ...] | list[str] | None = None,
                 sha256: str | None = None, zoom_small_px: float = 0.0,
                 zoom_factor: float = 1.25, zoom_max_passes: int = 3,
                 zoom_out_scale: float = 0.0, zoom_out_min_px: float = 60.0) -> None:
        self.session, self.info = open_session(model_path, threads, providers=providers,
                                               sha256=sha256)
        s = self.info.stride
        self.input_size = tuple(input_size) if input_size else (self.info.input_height,
                                                                 self.info.input_width)
        self.roi_input_size = tuple(roi_input_size)
        for name, (h, w) in (("input_size", self.input_size),
                             ("roi_input_size", self.roi_input_size)):
            if h <= 0 or w <= 0 or h % s or w % s:
                raise ValueError(f"{name} {h}x{w} must be positive multiples of the stride {s}")
        if not self.info.dynamic_hw:
            static = (self.info.input_height, self.info.input_width)
            if self.input_size != static:
                raise ModelError(f"model {self.info.path} has a static input {static}; "
                                 f"input_size {self.input_size} is not possible")
            if self.roi_input_size != static:
                log.warning("model %s has a static input %s: ROI crops run at that size (export "
                            "with dynamic H, W for a faster ROI mode)", self.info.path, static)
                self.roi_input_size = static
        self.assembler = assembler or model_assembler(self.info)
        self.roi_margin = float(roi_margin)
        self.roi_min_margin_px = float(roi_min_margin_px)
        self.roi_min_corners = int(roi_min_corners)
        self.roi_border_px = float(roi_border_px)
        if roi_multiple < 1 or roi_multiple % s:
            raise ValueError(f"roi_multiple {roi_multiple} must be a multiple of the stride {s}")
        self.roi_multiple = int(roi_multiple)
        self.threads = int(threads)
        self.zoom = ZoomSettings(float(zoom_small_px), float(zoom_factor), zoom_max_passes,
                                 float(zoom_out_scale), float(zoom_out_min_px))
        if self.zoom.out_enabled and not self.info.dynamic_hw:
            log.warning("model %s has a static input: the zoom out (zoom_out_scale %g) needs "
                        "dynamic H, W and stays off", self.info.path, self.zoom.out_scale)
            self.zoom = dataclasses.replace(self.zoom, out_scale=0.0)
        if self.zoom.out_enabled:
            oh, ow = self.zoom.out_input_size(self.input_size, s)
            if oh < 2 * s or ow < 2 * s:
                raise ValueError(f"zoom_out_scale {self.zoom.out_scale:g} makes the zoom out's "
                                 f"input {oh}x{ow} for a {self.input_size[0]}x"
                                 f"{self.input_size[1]} input: under 2 output cells a side")
        #: running counts of the zoom: frames (full-frame calls with zoom on), candidates,
        #: passes (crops run), fused (two complete looks averaged), replaced (candidates replaced
        #: by the second look), capped (candidates left unlooked at by the pass cap), merged
        #: (detections dropped as duplicates)
        self.zoom_stats = dict.fromkeys(("frames", "candidates", "passes", "fused", "replaced",
                                         "capped", "merged"), 0)
        #: running counts of the zoom out: frames (full-frame calls with it on), added
        #: (detections of UGVs the full frame missed), replaced (partial full-frame detections
        #: replaced by a complete coarse one)
        self.zoom_out_stats = dict.fromkeys(("frames", "added", "replaced"), 0)
        if validate:
            h, w = self.input_size
            self.run_network(np.zeros((1, 3, h, w), dtype=np.float32))

    @classmethod
    def from_config(cls, detector_config, **overrides) -> KeypointDetector:
        """The detector that ``load_config().detector`` describes, as the system runs it: the
        model ("full" / "star" / "star-dr" / ... shipped, "" the shipped full model, or a
        path), its SHA-256, threads, providers, input sizes and second looks (:data:`ZOOM_KEYS`).

        overrides: keywords of the constructor that replace the configuration's, e.g.
        ``model_path="m.onnx", threads=1, zoom_small_px=0``. A ``model_path`` given without a
        ``sha256`` drops the configuration's checksum (it is the configured model's)."""
        c = detector_config
        kwargs = {"model_path": c.model or None, "threads": c.threads,
                  "input_size": (c.input_height, c.input_width),
                  "roi_input_size": (c.roi_input_height, c.roi_input_width),
                  "providers": getattr(c, "providers", None) or None,
                  "sha256": getattr(c, "sha256", "") or None}
        kwargs.update({name: getattr(c, name) for name in ZOOM_KEYS if hasattr(c, name)})
        if overrides.get("model_path") is not None and "sha256" not in overrides:
            kwargs["sha256"] = None
        kwargs.update({k: v for k, v in overrides.items()
                       if not (k in ("model_path", "threads") and v is None)})
        return cls(**kwargs)

    # ----------------------------------------------------------------------------- network
    def run_network(self, blob: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw outputs (N, 5, h, w) heatmaps and (N, 8, h, w) PAFs for a normalised blob."""
        try:
            heatmaps, pafs = self.session.run([HEATMAPS, PAFS], {INPUT_NAME: blob})
        except Exception as exc:
            raise ModelError(f"model {self.info.path} failed on a {blob.shape} input: {exc}") \
                from exc
        check_outputs(self.info, heatmaps, pafs, blob.shape[2:])
        return heatmaps, pafs

    # ----------------------------------------------------------------------------- detect
    def detect(self, image: np.ndarray, roi: np.ndarray | None = None, return_maps: bool = False,
               fallback: bool = True) -> DetectionResult:
        """Detect UGVs in a BGR uint8 image of any size.

        roi: optional predicted region in original pixels, a box [x0, y0, x1, y1] or (N, 2)
        points such as the tracker's predicted quad. When given, the network runs on a crop
        around it (see the class doc for its size); if that finds no acceptable UGV (see the
        class doc) and
        ``fallback`` is true, the full frame is run instead (result.roi is then None and
        timings_ms carries "roi_rejected"). Corners are returned in original-image pixels.
        """
        image = check_image(image)
        h, w = image.shape[:2]
        full_scale = min(self.input_size[1] / w, self.input_size[0] / h)
        rejected_ms = None
        if roi is not None:
            plan = roi_box(roi, w, h, self.roi_input_size[1], self.roi_input_size[0], full_scale,
                           self.info.stride, self.roi_margin, self.roi_min_margin_px,
                           full_input=self.input_size if self.info.dynamic_hw else None,
                           multiple=self.roi_multiple)
            if plan is not None:
                box, size = plan
                result = self._run(image, box, size, return_maps)
                if not fallback or self._roi_accepted(result, box, w, h):
                    return result
                rejected_ms = sum(result.timings_ms.values())
        result = self._run(image, None, self.input_size, return_maps)
        if self.zoom.enabled:
            result = self._zoom(image, result, full_scale)
        if self.zoom.out_enabled:
            result = self._zoom_out(image, result)
        if rejected_ms is not None:
            result.timings_ms["roi_rejected"] = rejected_ms
        return result

    def _run(self, image: np.ndarray, box: tuple[int, int, int, int] | None,
             size: tuple[int, int], return_maps: bool) -> DetectionResult:
        t0 = time.perf_counter()
        blob, lb = letterbox(image, size[0], size[1], crop=box)
        t1 = time.perf_counter()
        heatmaps, pafs = self.run_network(blob)
        t2 = time.perf_counter()
        quads = self.assembler(heatmaps[0], pafs[0])
        ugvs = tuple(self._to_original(q, lb) for q in quads)
        t3 = time.perf_counter()
        return DetectionResult(
            ugvs=ugvs, image_size=(image.shape[1], image.shape[0]),
            heatmaps=heatmaps[0] if return_maps else None, pafs=pafs[0] if return_maps else None,
            roi=box, timings_ms={"preprocess": 1e3 * (t1 - t0), "network": 1e3 * (t2 - t1),
                                 "assembly": 1e3 * (t3 - t2)})

    def _to_original(self, det: UgvDetection, lb: Letterbox) -> UgvDetection:
        corners = lb.to_original(grid_to_input(det.corners, self.info.stride))
        return UgvDetection(corners=corners, present=det.present, inferred=det.inferred,
                            scores=det.scores, score=det.score)

    def _zoom(self, image: np.ndarray, result: DetectionResult, full_scale: float
              ) -> DetectionResult:
        """The second passes on the small candidates of a full-frame result (class doc)."""
        t_start = time.perf_counter()
        h, w = image.shape[:2]
        ugvs = list(result.ugvs)
        zoomed = [False] * len(ugvs)
        stats = self.zoom_stats
        stats["frames"] += 1
        times = {"zoom_preprocess": 0.0, "zoom_network": 0.0, "zoom_assembly": 0.0}
        candidates = select_candidates(ugvs, self.zoom.small_px)
        stats["candidates"] += len(candidates)
        passes = 0
        for n, i in enumerate(candidates):
            if any(zoomed[k] and same_ugv(ugvs[k], ugvs[i]) for k in range(len(ugvs))):
                continue  # already seen by an earlier pass: merged below
            if passes >= self.zoom.max_passes:
                stats["capped"] += len(candidates) - n
                break
            plan = roi_box(present_points(ugvs[i]), w, h, self.roi_input_size[1],
                           self.roi_input_size[0], full_scale * self.zoom.factor,
                           self.info.stride, self.roi_margin, self.roi_min_margin_px,
                           full_input=self.input_size if self.info.dynamic_hw else None,
                           multiple=self.roi_multiple)
            if plan is None:
                continue
            box, size = plan
            second = self._run(image, box, size, False)
            passes += 1
            for k in ("preprocess", "network", "assembly"):
                times["zoom_" + k] += second.timings_ms[k]
            whole = [z for z in second.ugvs if not self._cut(z, box, w, h)]
            better = pick_replacement(ugvs[i], whole)
            if better is not None:
                both = ugvs[i].n_present >= 4 and better.n_present >= 4
                stats["fused" if both else "replaced"] += 1
                ugvs[i], zoomed[i] = better, True
        stats["passes"] += passes
        merged = merge_duplicates(ugvs, zoomed) if any(zoomed) else ugvs
        stats["merged"] += len(ugvs) - len(merged)
        spent = 1e3 * (time.perf_counter() - t_start)
        times["zoom_assembly"] += max(spent - sum(times.values()), 0.0)  # selection and merge
        return dataclasses.replace(result, ugvs=tuple(merged),
                                   timings_ms={**result.timings_ms, **times})

    def _zoom_out(self, image: np.ndarray, result: DetectionResult) -> DetectionResult:
        """The coarse pass on the whole frame and its merge (class doc, ``zoom_out_scale``)."""
        size = self.zoom.out_input_size(self.input_size, self.info.stride)
        coarse = self._run(image, None, size, False)
        t0 = time.perf_counter()
        ugvs, added, replaced = add_coarse(result.ugvs, coarse.ugvs, self.zoom.out_min_px)
        stats = self.zoom_out_stats
        stats["frames"] += 1
        stats["added"] += added
        stats["replaced"] += replaced
        times = {"zoom_out_preprocess": coarse.timings_ms["preprocess"],
                 "zoom_out_network": coarse.timings_ms["network"],
                 "zoom_out_assembly": coarse.timings_ms["assembly"]
                 + 1e3 * (time.perf_counter() - t0)}
        return dataclasses.replace(result, ugvs=tuple(ugvs),
                                   timings_ms={**result.timings_ms, **times})

    def _cut(self, det: UgvDetection, box: tuple[int, int, int, int], w: int, h: int) -> bool:
        """A seen corner within ``roi_border_px`` of a crop edge that is not an image edge."""
        x0, y0, x1, y1 = box
        seen = det.corners[det.visible_mask()]
        b = self.roi_border_px
        cut = ((x0 > 0) & (seen[:, 0] < x0 + b)) | ((y0 > 0) & (seen[:, 1] < y0 + b)) \
            | ((x1 < w) & (seen[:, 0] > x1 - 1 - b)) | ((y1 < h) & (seen[:, 1] > y1 - 1 - b))
        return bool(cut.any())

    def _roi_accepted(self, result: DetectionResult, box: tuple[int, int, int, int],
                      w: int, h: int) -> bool:
        best = result.best
        if best is None or best.visible_mask().sum() < self.roi_min_corners:
            return False
        return not self._cut(best, box, w, h)
