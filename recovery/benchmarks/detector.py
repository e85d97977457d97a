"""``ugv-recovery bench detector``: latency of the ONNX detector, full frame and ROI mode.

For each model (default: the shipped ugv_kpnet.onnx and ugv_kpnet_star.onnx that exist) on
``--threads`` onnxruntime threads: preprocess, network and assembly times (median and p95, ms),
the total, and FPS, at the full-frame input (360 x 640) and in ROI mode (192 x 320 crop around a
predicted region, fallback disabled so that the ROI path itself is timed). The paper says the
assembly costs two orders of magnitude less than the CNN: ``assembly_over_network`` checks it.

Frames: with --data, images of a COCO keypoint set (the region is the ground-truth quad shifted by
up to --roi-jitter px) and the accuracy of both modes (the paper's metrics) on those frames;
otherwise a seeded synthetic frame (textured ground, a dark box at the projection of a UGV pose).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from recovery.json_safe import json_safe

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", type=str, action="append", default=None,
                        help="ONNX model (repeatable; default: the shipped models)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--providers", type=str, nargs="+", default=None, metavar="PROVIDER",
                        help="onnxruntime execution providers in priority order (default: the "
                             "config's detector.providers)")
    parser.add_argument("--config", type=Path, default=None,
                        help="configuration TOML for the providers (default: shipped)")
    parser.add_argument("--frames", type=int, default=30, help="timed calls per mode")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--data", type=Path, default=None, metavar="COCO_JSON",
                        help="real frames (and an accuracy check of both modes)")
    parser.add_argument("--roi-jitter", type=float, default=8.0, metavar="PX")
    parser.add_argument("--seed", type=int, default=0)


def synthetic_frame(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 640 x 360 BGR frame with a UGV-sized dark box, and the box's projected top quad (px)."""
    import cv2

    from recovery.config import load_config
    from recovery.geometry import Scene

    scene = Scene.from_config(load_config())
    rng = np.random.default_rng(seed)
    w, h = scene.camera.width, scene.camera.height
    noise = rng.normal(0, 1, (h // 8 + 1, w // 8 + 1)).astype(np.float32)
    ground = cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    img = np.clip(110 + 25 * ground[..., None] + rng.normal(0, 4, (h, w, 3)), 0, 255).astype(
        np.uint8)
    quad, _ = scene.project_corners(scene.ugv_pose(0.1, 1.2, 0.3))
    cv2.fillConvexPoly(img, np.round(quad).astype(np.int32), (40, 45, 50), cv2.LINE_AA)
    return img, quad


def _stats(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95))}


def _time_mode(det, frames, rois, n: int, warmup: int) -> dict:
    keys = ("preprocess", "network", "assembly")
    rec: dict[str, list[float]] = {k: [] for k in (*keys, "total")}
    for i in range(warmup + n):
        img, roi = frames[i % len(frames)], rois[i % len(rois)] if rois else None
        res = det.detect(img, roi=roi, fallback=False)
        if i < warmup:
            continue
        for k in keys:
            rec[k].append(res.timings_ms[k])
        rec["total"].append(sum(res.timings_ms[k] for k in keys))
    out = {f"{k}_ms": _stats(v) for k, v in rec.items()}
    out["fps"] = 1000.0 / out["total_ms"]["median"]
    out["assembly_over_network"] = out["assembly_ms"]["median"] / out["network_ms"]["median"]
    return out


def run(args: argparse.Namespace) -> dict:
    from recovery.config import load_config
    from recovery.keypoints.detector import KeypointDetector
    from recovery.keypoints.model import ModelError, default_model_path, resolve_model

    providers = getattr(args, "providers", None)
    if providers is None:
        providers = list(load_config(getattr(args, "config", None)).detector.providers) or None
    models = [resolve_model(m) for m in args.model] if args.model else [
        p for p in (default_model_path("full"), default_model_path("star")) if p.is_file()]
    if not models:
        raise SystemExit("bench detector: no shipped model in recovery/data/models/ "
                         "(export one, or pass --model)")
    rng = np.random.default_rng(args.seed)
    dataset = None
    if args.data:
        import cv2

        from recovery.coco import load_coco_keypoints
        from recovery.offline.keypoint_eval.evaluation import ground_truth, jittered_roi

        dataset = load_coco_keypoints(args.data)
        frames, rois = [], []
        for im in dataset.images[:max(args.frames, 1)]:
            gt = ground_truth(im)
            roi = jittered_roi(gt, args.roi_jitter, rng)
            if roi is None:
                continue
            frames.append(cv2.imread(str(im.path), cv2.IMREAD_COLOR))
            rois.append(roi)
        if not frames:
            raise SystemExit(f"bench detector: no positive image in {args.data}")
        source = f"{len(frames)} frames of {args.data}"
    else:
        img, quad = synthetic_frame(args.seed)
        frames, rois = [img], [quad + rng.uniform(-args.roi_jitter, args.roi_jitter, 2)]
        source = "synthetic frame (seeded)"
    figures: dict = {"threads": args.threads, "frames": source, "models": {}}
    for path in models:
        try:
            det = KeypointDetector(path, threads=args.threads, providers=providers)
        except ModelError as exc:
            raise SystemExit(f"bench detector: {exc}") from exc
        h, w = det.input_size
        rh, rw = det.roi_input_size
        full = _time_mode(det, frames, None, args.frames, args.warmup)
        roi = _time_mode(det, frames, rois, args.frames, args.warmup)
        entry = {"variant": det.info.variant, "providers": list(det.info.providers),
                 "input": f"{h}x{w}", "roi_input": f"{rh}x{rw}",
                 "full": full, "roi": roi,
                 "roi_speedup": full["total_ms"]["median"] / roi["total_ms"]["median"]}
        if dataset is not None:
            from recovery.offline.keypoint_eval.evaluation import evaluate

            n = min(len(dataset.images), max(args.frames, 1))
            ef = evaluate(det, dataset, limit=n, progress=False).metrics
            er = evaluate(det, dataset, roi_jitter_px=args.roi_jitter, seed=args.seed, limit=n,
                          progress=False)
            entry["accuracy"] = {
                "images": n,
                "full": {"precision": ef.precision, "recall": ef.recall, "iou": ef.iou,
                         "dist_px": ef.dist_px},
                "roi": {"precision": er.metrics.precision, "recall": er.metrics.recall,
                        "iou": er.metrics.iou, "dist_px": er.metrics.dist_px,
                        "roi_used": er.roi_used}}
        figures["models"][path.name] = entry
    _print_table(figures)
    return json_safe(figures)


def _print_table(f: dict) -> None:
    print(f"detector latency, {f['threads']} threads, {f['frames']}")
    print(f"{'model':24s} {'mode':5s} {'input':8s} {'prep ms':>8s} {'net ms':>8s} {'net p95':>8s} "
          f"{'asm ms':>7s} {'total':>8s} {'p95':>8s} {'FPS':>6s} {'asm/net':>8s}")
    for name, e in f["models"].items():
        for mode in ("full", "roi"):
            m = e[mode]
            size = e["input"] if mode == "full" else e["roi_input"]
            print(f"{name:24s} {mode:5s} {size:8s} {m['preprocess_ms']['median']:8.2f} "
                  f"{m['network_ms']['median']:8.1f} {m['network_ms']['p95']:8.1f} "
                  f"{m['assembly_ms']['median']:7.2f} {m['total_ms']['median']:8.1f} "
                  f"{m['total_ms']['p95']:8.1f} {m['fps']:6.2f} {m['assembly_over_network']:8.4f}")
        print(f"{'':24s} ROI speed-up x{e['roi_speedup']:.2f}, onnxruntime providers: "
              f"{', '.join(e.get('providers', []))}")
        if "accuracy" in e:
            for mode in ("full", "roi"):
                a = e["accuracy"][mode]
                print(f"{'':24s} accuracy {mode}: P {a['precision']}, R {a['recall']}, "
                      f"IoU {a['iou']}, Dist {a['dist_px']} px")
