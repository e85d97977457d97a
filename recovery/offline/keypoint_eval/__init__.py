"""Offline evaluation of the keypoint detector; the run time is in :mod:`recovery.keypoints`.

- :mod:`recovery.offline.keypoint_eval.evaluation` — a model on a COCO set, assembler tuning.
- :mod:`recovery.offline.keypoint_eval.metrics` — IoU / TP / FP / FN / Precision / Recall / Dist,
  OKS AP.
- :mod:`recovery.offline.keypoint_eval.breakdown` — the metrics per domain / split.
- :mod:`recovery.offline.keypoint_eval.graph_stats` — parameters and FLOPs of an ONNX graph
  (needs ``onnx``).
"""
