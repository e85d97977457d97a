"""Keypoint detection at run time: ONNX detector, PAF assembly, the paper's metrics, overlays.

Run time uses onnxruntime only (never torch). Import the submodules directly; this package import
stays light (no onnxruntime at import time):

- :mod:`recovery.keypoints.types` — ``UgvDetection``, ``DetectionResult`` (docs/data.md contract).
- :mod:`recovery.keypoints.assembly` — ``QuadAssembler``: NMS, sub-pixel refinement, PAF grouping.
- :mod:`recovery.keypoints.detector` — ``KeypointDetector`` (full frame and ROI mode).
- :mod:`recovery.keypoints.metrics` — IoU / TP / FP / FN / Precision / Recall / Dist, OKS AP.
- :mod:`recovery.keypoints.overlay` — drawings in the style of the paper's figures.
"""
