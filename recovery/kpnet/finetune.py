"""Fine-tuning a sim-pretrained UGV-KPNet on a user's few real, labelled frames (needs torch).

One command from the sim-pretrained weights to an ONNX model for the detector::

    ugv-recovery finetune --data labels.json --init recovery/data/checkpoints/ugv_kpnet_star_dr.pt \
        --assembler-from star-dr --out runs/ft [--images ROOT]

and its honest score on few frames, leave-one-out (train on all but one frame, test on that one,
for every frame)::

    ugv-recovery finetune --data labels.json --init CKPT --out runs/loo --leave-one-out --json

The recipe (:data:`FINETUNE_RECIPE`) is the training recipe at a lower learning rate, with every
background pixel counted from the start, on crops around the labelled UGVs with the usual
geometric and photometric augmentation. The fine-tuned model is a separate model: the shipped
default never sees a real frame.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

log = logging.getLogger(__name__)

#: TrainConfig fields of the fine-tuning recipe (the rest: the checkpoint's recipe, its
#: architecture, targets and augmentation; :func:`recovery.kpnet.train.config_for_init`).
FINETUNE_RECIPE = {"lr": 3e-4, "epochs": 30, "epoch_size": 64, "batch": 8, "bg_start": 1.0,
                   "bg_step": 0.0, "warmup_steps": 20, "schedule": "steps", "val_limit": 0,
                   "crop": (160, 256)}


def _subset(coco: dict, keep_ids: set[int]) -> dict:
    """A copy of a COCO dict with only the images ``keep_ids`` and their annotations."""
    return {**coco, "images": [im for im in coco["images"] if im["id"] in keep_ids],
            "annotations": [a for a in coco["annotations"] if a["image_id"] in keep_ids]}


def finetune(data: str | Path, init: str | Path, out: str | Path, images: str | None = None,
             threads: int = 2, seed: int = 0, assembler: dict | None = None,
             **overrides) -> Path:
    """Fine-tune checkpoint ``init`` on COCO file ``data``; returns the exported ONNX path
    (``out/model.onnx``; the checkpoint is ``out/last.pt``). ``assembler``: the assembly
    thresholds the ONNX carries (None: the library's defaults; :func:`model_assembler_params`
    reads a shipped model's). ``overrides``: TrainConfig fields that replace
    :data:`FINETUNE_RECIPE`'s."""
    from recovery.kpnet.export import export_checkpoint
    from recovery.kpnet.train import TrainConfig, Trainer, config_for_init

    check_assembler(assembler)
    recipe = {**FINETUNE_RECIPE, **overrides}
    given = TrainConfig(data=str(data), out=str(out), images=images, threads=threads, seed=seed,
                        **recipe)
    trainer = Trainer(config_for_init(init, given, replace=set(recipe)))
    trainer.run(progress=False)
    onnx_path = Path(out) / "model.onnx"
    export_checkpoint(Path(out) / "last.pt", onnx_path, assembler=assembler)
    return onnx_path


def check_assembler(params: dict | None) -> None:
    """ValueError naming an unknown, out-of-range or fixed (``stride``: the network's) assembly
    threshold of ``params`` (None: the library's defaults, nothing to check)."""
    from recovery.keypoints.assembly import QuadAssembler

    if params is None:
        return
    if not isinstance(params, dict):
        raise ValueError(f"assembler thresholds must be a JSON object, got {params!r}")
    if "stride" in params:
        raise ValueError("assembler: 'stride' is the network's, not a threshold")
    try:
        QuadAssembler(**params)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"assembler: {exc}") from None


def model_assembler_params(model: str | Path) -> dict:
    """The assembly thresholds an ONNX model carries (its ``assembler`` metadata; a path or a
    shipped name such as "star-dr"); ValueError when it carries none."""
    from recovery.keypoints.detector import model_assembler
    from recovery.keypoints.model import open_session

    _, info = open_session(model, threads=1)
    if not info.metadata.get("assembler"):
        raise ValueError(f"model {info.path} carries no assembly thresholds (no 'assembler' "
                         f"metadata: it runs with the library's defaults, which a fine-tune "
                         f"without --assembler-from gets too)")
    model_assembler(info)   # a malformed entry is a ModelError naming the file
    return dict(json.loads(info.metadata["assembler"]))


def shipped_zoom(override: dict | None = None) -> dict:
    """The two-pass zoom keywords of the shipped configuration (``[detector]`` of default.toml:
    the detector a user runs), ``override``'s on top; ValueError naming a bad key or value."""
    from recovery.config import load_config
    from recovery.keypoints.zoom import zoom_keywords

    try:
        return zoom_keywords(load_config().detector, override)
    except ValueError as exc:
        raise ValueError(f"zoom: {exc}") from None


def leave_one_out(data: str | Path, init: str | Path, out: str | Path, images: str | None = None,
                  threads: int = 2, seed: int = 0, assembler: dict | None = None,
                  zoom: dict | None = None, **overrides) -> dict:
    """Leave-one-out over the images of ``data``: per fold, fine-tune on the others and score
    on the one left out (the paper's metrics and the 8-px corner check); also the
    sim-pretrained model's score on the same frames, both exported with ``assembler``'s
    thresholds and run with the shipped configuration's second looks (the two-pass zoom and
    the zoom out), ``zoom``'s keywords on
    top (:func:`shipped_zoom`). Returns {"folds": [...], "summary": ..., "recipe": ...,
    "assembler": ..., "zoom": ...}; each fold's scores carry the detector's ``zoom_stats`` and
    ``zoom_out_stats``."""
    from recovery.coco import load_coco_keypoints, to_coco_dict
    from recovery.keypoints.detector import KeypointDetector
    from recovery.kpnet.export import export_checkpoint
    from recovery.offline.keypoint_eval.breakdown import breakdown
    from recovery.offline.keypoint_eval.evaluation import evaluate

    check_assembler(assembler)
    zoom = shipped_zoom(zoom)
    dataset = load_coco_keypoints(data, images_root=images)
    coco = to_coco_dict(dataset)
    paths = {im.image_id: str(im.path.resolve()) for im in dataset.images}
    for entry in coco["images"]:   # the folds' files live elsewhere: absolute image paths
        entry["file_name"] = paths[entry["id"]]
    ids = [im.image_id for im in dataset.images]
    if len(ids) < 2:
        raise ValueError(f"{data}: leave-one-out needs at least 2 images, has {len(ids)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base_onnx = out / "pretrained.onnx"
    export_checkpoint(init, base_onnx, assembler=assembler)
    folds = []
    for k, held in enumerate(ids):
        fold = out / f"fold{k}"
        fold.mkdir(exist_ok=True)
        train_json, test_json = fold / "train.json", fold / "test.json"
        train_json.write_text(json.dumps(_subset(coco, set(ids) - {held})), encoding="utf-8")
        test_json.write_text(json.dumps(_subset(coco, {held})), encoding="utf-8")
        model = finetune(train_json, init, fold, threads=threads, seed=seed + k,
                         assembler=assembler, **overrides)
        test = load_coco_keypoints(test_json)
        row = {"image": str(test.images[0].path.name)}
        for name, path in (("pretrained", base_onnx), ("finetuned", model)):
            detector = KeypointDetector(str(path), threads=threads, sha256=None, **zoom)
            res = evaluate(detector, test, progress=False)
            cc = breakdown(res.records)["corner_check"]
            row[name] = {"tp": res.metrics.tp, "fp": res.metrics.fp, "fn": res.metrics.fn,
                         "dist_px": res.metrics.dist_px, "found_8px": cc["found"],
                         "worst_corner_px": cc["worst_corner_px"][0] if cc["n_gt"] else None,
                         "zoom_stats": dict(detector.zoom_stats),
                         "zoom_out_stats": dict(detector.zoom_out_stats)}
        folds.append(row)
        log.info("fold %d (%s): %s", k, row["image"], row)
    summary = {name: {"tp": sum(f[name]["tp"] for f in folds),
                      "fp": sum(f[name]["fp"] for f in folds),
                      "found_8px": sum(f[name]["found_8px"] for f in folds),
                      "n": len(folds)} for name in ("pretrained", "finetuned")}
    return {"folds": folds, "summary": summary, "recipe": {**FINETUNE_RECIPE, **overrides},
            "assembler": assembler, "zoom": zoom}
