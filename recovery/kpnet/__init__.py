"""UGV-KPNet: the paper's keypoint network, its targets, loss, training and ONNX export.

Everything here except :mod:`recovery.kpnet.targets` and :mod:`recovery.kpnet.augment` needs
torch (the optional ``train`` extra). The run-time path (``recovery.keypoints``) never imports this
package; it reads the exported ONNX files in ``recovery/data/models/``.

Modules, one job each:

- ``blocks``: shuffle units (improved / vanilla), strided down-sampling, dense upsampling
  convolution (DUC), residual adapters.
- ``model``: :class:`KPNetSpec` and :func:`build_model` (``"full"`` = UGV-KPNet, ``"star"`` =
  UGV-KPNet*), with the ablation flags ``isb``, ``mc``, ``ra`` and ``stages``.
- ``flops``: parameter and multiply-accumulate counts.
- ``targets``: circle-mask (or Gaussian) heatmaps, background channel, PAFs (numpy).
- ``augment``: the affine crop / scale / rotation and brightness / contrast (numpy, OpenCV).
- ``dataset``: COCO keypoint files -> training samples (torch ``Dataset``).
- ``loss``: MSE with background sampling over every refinement stage.
- ``train``: the training loop (checkpoints, resume, CSV/JSON log, validation).
- ``export``: checkpoint -> ONNX with the metadata of the detection contract.
- ``from_onnx``: an exported ONNX -> a checkpoint to fine-tune from (``train --init``).
- ``finetune``: a few real labelled frames: the fine-tuning recipe and its leave-one-out score.
"""

#: Network output stride in input pixels (the ONNX contract's "stride" metadata).
STRIDE = 8
#: Heatmap channels: k1..k4 then background.
NUM_HEATMAPS = 5
#: PAF channels: 4 edges (k1->k2, k2->k3, k3->k4, k4->k1) x (x, y).
NUM_PAFS = 8
#: Normalisation of the RGB input scaled to [0, 1] (ONNX contract).
MEAN_RGB = (0.485, 0.456, 0.406)
STD_RGB = (0.229, 0.224, 0.225)
