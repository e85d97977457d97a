"""Keypoint detection at run time: ONNX detector, preprocessing, PAF assembly, ROI zoom.

Run time uses onnxruntime only (never torch). Import the submodules directly; this package import
stays light (no onnxruntime at import time). The offline code (evaluation, metrics, overlays) is
in :mod:`recovery.offline`; nothing here imports it.

- :mod:`recovery.keypoints.types` — ``UgvDetection``, ``DetectionResult`` (docs/data.md contract).
- :mod:`recovery.keypoints.model` — the shipped models, their checksums, the onnxruntime session.
- :mod:`recovery.keypoints.preprocess` — letterbox and ROI crops to the network input.
- :mod:`recovery.keypoints.assembly` — ``QuadAssembler``: NMS, sub-pixel refinement, PAF grouping.
- :mod:`recovery.keypoints.zoom` — two-pass zoom for small, far UGVs (full-frame mode).
- :mod:`recovery.keypoints.detector` — ``KeypointDetector`` (full frame and ROI mode).
- :mod:`recovery.keypoints.posing` — pose measurements from a detection (PnP).
"""
