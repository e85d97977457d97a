"""``ugv-recovery bench render``: synthetic camera frames per second on one core.

Renders ``--frames`` frames of the dataset sampler (poses, scenes, photometrics; the same as
``ugv-recovery render``) at the configured camera size with OpenCV limited to one thread, after
``--warmup`` frames that fill the texture caches. Reports wall-clock and process CPU frames per
second (the machine may be shared: CPU time is the steadier figure), the per-frame percentiles,
and the JPEG encoding time the dataset writer adds.
"""

from __future__ import annotations

import argparse
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=300, help="timed frames (default 300)")
    parser.add_argument("--warmup", type=int, default=120,
                        help="untimed frames first, to build the texture caches (default 120)")
    parser.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    parser.add_argument("--config", help="configuration TOML (default: shipped defaults)")


def run(args: argparse.Namespace) -> dict:
    import cv2
    import numpy as np

    from hil.dataset import render_sample, sample_inputs
    from hil.poses import sample_frames
    from hil.render.renderer import Renderer
    from recovery.config import load_config
    from recovery.geometry import Scene

    if args.frames <= 0 or args.warmup < 0:
        raise SystemExit("--frames must be > 0 and --warmup >= 0")
    cv2.setNumThreads(1)
    scene = Scene.from_config(load_config(args.config) if args.config else load_config())
    renderer = Renderer(scene)
    samples = sample_frames(args.warmup + args.frames, args.seed, scene)
    for s in samples[:args.warmup]:
        render_sample(renderer, s, args.seed)
    # Prepare the frames' inputs (sampler + scene specs), then time the renderer alone.
    jobs = []
    for s in samples[args.warmup:]:
        jobs.append(sample_inputs(scene, s, args.seed))
    wall_ms, cpu_ms, jpeg_ms = [], [], []
    for poses, spec, vel, Tcw in jobs:
        w0, c0 = time.perf_counter(), time.process_time()
        frame = renderer.render(poses, spec, velocities=vel, T_cam_world=Tcw)
        w1, c1 = time.perf_counter(), time.process_time()
        cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, 95])
        jpeg_ms.append((time.process_time() - c1) * 1e3)
        wall_ms.append((w1 - w0) * 1e3)
        cpu_ms.append((c1 - c0) * 1e3)
    # The whole per-frame path of the dataset writer (sampling the scene too), for reference.
    t0 = time.process_time()
    for s in samples[args.warmup:args.warmup + min(args.frames, 100)]:
        render_sample(renderer, s, args.seed)
    full_ms = (time.process_time() - t0) * 1e3 / min(args.frames, 100)
    wall = np.array(wall_ms)
    cpu = np.array(cpu_ms)
    figures = {
        "frames": args.frames,
        "width": scene.camera.width,
        "height": scene.camera.height,
        "fps_wall": round(1e3 * len(wall) / wall.sum(), 2),
        "fps_cpu": round(1e3 * len(cpu) / cpu.sum(), 2),
        "ms_median": round(float(np.median(cpu)), 2),
        "ms_p90": round(float(np.percentile(cpu, 90)), 2),
        "ms_max": round(float(cpu.max()), 2),
        "jpeg_ms_median": round(float(np.median(jpeg_ms)), 2),
        "sample_and_render_fps_cpu": round(1e3 / full_ms, 2),
        "target_fps": 60,
    }
    print(f"render: {figures['width']}x{figures['height']}, {args.frames} frames, 1 thread")
    print(f"  frames/s wall {figures['fps_wall']:8.1f}   frames/s CPU {figures['fps_cpu']:8.1f}"
          f"   (target >= 60)")
    print(f"  per frame CPU ms: median {figures['ms_median']:.2f}  p90 {figures['ms_p90']:.2f}  "
          f"max {figures['ms_max']:.2f};  JPEG encode median {figures['jpeg_ms_median']:.2f} ms")
    print(f"  with scene sampling (the dataset writer's path): "
          f"{figures['sample_and_render_fps_cpu']:.1f} frames/s CPU")
    return figures

