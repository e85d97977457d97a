"""COCO keypoint dataset writer for rendered frames (the contract is in docs/data.md).

Layout: ``DIR/images/<split>/<image_id:06d>.jpg`` and ``DIR/<split>.json`` per split. Work in
progress lives in ``DIR/.render/`` (a manifest of the arguments and one record per finished
frame), so an interrupted run resumes where it stopped when started again with the same
arguments. Frames are rendered in parallel processes; each frame's look is a pure function of
(seed, frame index), so the output bytes do not depend on the number of workers.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from estimators.camera import CameraModel
from hil.poses import FrameSample, UgvPlacement, check_mix, sample_frames
from hil.render.domains import (
    BACKDROP_SHARE,
    Domain,
    DomainFilter,
    liveries_for,
    place_in_view,
    sample_domain,
)
from hil.render.photos import BACKDROP_PHOTOS, photos_available
from hil.render.renderer import RenderedFrame, Renderer
from hil.render.sampling import jitter_camera, random_scene
from hil.render.spec import SceneSpec
from recovery.coco import coco_document, corner_annotation, write_coco
from recovery.geometry import EDGES, Scene, ground_z, invert_transform

log = logging.getLogger(__name__)

WORK_DIR = ".render"
FORMAT_VERSION = 1
#: Bumped whenever the renderer's pictures change, so a resumed run never mixes two looks.
RENDERER_VERSION = 19


class DatasetError(ValueError):
    """Bad output directory or arguments for the dataset writer."""


def _parse_shares(text: str, option: str, example: str, allow_zero: bool) -> dict[str, float]:
    """``"a:0.75,b:0.25"`` -> {"a": 0.75, "b": 0.25}; errors name ``option`` and the item."""
    out: dict[str, float] = {}
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        name, sep, share = item.partition(":")
        name = name.strip()
        if not sep or not name or not name.replace("_", "").replace("-", "").isalnum():
            raise DatasetError(f"{option} item {item!r}: expected NAME:SHARE, e.g. {example}")
        try:
            value = float(share)
        except ValueError:
            raise DatasetError(f"{option} item {item!r}: share {share!r} is not a number") \
                from None
        if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
            raise DatasetError(f"{option} item {item!r}: share must be "
                               f"{'>= 0' if allow_zero else '> 0'}")
        if name in out:
            raise DatasetError(f"{option}: {name!r} given twice")
        out[name] = value
    if not out:
        raise DatasetError(f"{option}: nothing given")
    return out


def parse_splits(text: str) -> dict[str, float]:
    """``"train:0.75,val:0.25"`` -> {"train": 0.75, "val": 0.25} (shares normalised to 1)."""
    out = _parse_shares(text, "--split", "train:0.75", allow_zero=False)
    total = sum(out.values())
    return {k: v / total for k, v in out.items()}


def parse_mix(text: str) -> dict[str, float]:
    """``"random:0.3,dock:0.15"`` -> the frame-kind shares of :func:`hil.poses.sample_frames`
    (checked by :func:`hil.poses.check_mix`; a kind left out gets no frames)."""
    try:
        return check_mix(_parse_shares(text, "--mix", "dock:0.15", allow_zero=True))
    except ValueError as exc:
        if isinstance(exc, DatasetError):
            raise
        raise DatasetError(f"--mix: {exc}") from None


def assign_splits(samples: Sequence[FrameSample], splits: dict[str, float], seed: int
                  ) -> list[str]:
    """Split name per sample; all frames of one group (drive) go to the same split.

    Groups are dealt so that each split's frame count follows its share (largest deficit first,
    in a seeded random group order)."""
    names = list(splits)
    groups: dict[int, list[int]] = {}
    for i, s in enumerate(samples):
        groups.setdefault(s.group, []).append(i)
    order = list(groups)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5B1])
    rng.shuffle(order)
    counts = dict.fromkeys(names, 0)
    out = [""] * len(samples)
    total = 0
    for g in order:
        members = groups[g]
        total += len(members)
        name = max(names, key=lambda n: splits[n] * total - counts[n])
        counts[name] += len(members)
        for i in members:
            out[i] = name
    return out


# ---------------------------------------------------------------------- one frame
def frame_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of frame ``index``'s look (scene, photometrics, camera jitter)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(index), 0xF4A3])


def sample_inputs(scene: Scene, sample: FrameSample, seed: int, camera_jitter: bool = True
                  ) -> tuple[list[np.ndarray], SceneSpec, list[np.ndarray], np.ndarray]:
    """The :meth:`Renderer.render` arguments of one sampled frame: (poses ``T_world_ugv``,
    scene spec, velocities m/s, ``T_cam_world``), a pure function of (seed, sample.index)."""
    rng = frame_rng(seed, sample.index)
    T_world_cam = invert_transform(scene.T_cam_world)
    Twc = jitter_camera(T_world_cam, rng) if camera_jitter else T_world_cam
    spec = random_scene(rng, [(u.x, u.y) for u in sample.ugvs],
                        camera_xy=(float(Twc[0, 3]), float(Twc[1, 3])), occlude=sample.occluded,
                        negative=not sample.ugvs, seed=int(rng.integers(0, 2**31 - 1)),
                        camera_height=float(Twc[2, 3] - ground_z(scene.ugv, scene.frame)))
    poses = [scene.ugv_pose(u.x, u.y, u.yaw) for u in sample.ugvs]
    vel = [np.array([u.vx, u.vy, 0.0]) for u in sample.ugvs]
    return poses, spec, vel, invert_transform(Twc)


def render_sample(renderer: Renderer, sample: FrameSample, seed: int,
                  camera_jitter: bool = True) -> RenderedFrame:
    """Render one sampled frame deterministically from (seed, sample.index)."""
    poses, spec, vel, Tcw = sample_inputs(renderer.scene, sample, seed, camera_jitter)
    return renderer.render(poses, spec, velocities=vel, T_cam_world=Tcw)


@dataclass(frozen=True)
class DomainInputs:
    """A domain-randomised frame's render arguments, its camera and its domain record."""

    poses: list[np.ndarray]
    spec: SceneSpec
    velocities: list[np.ndarray]
    T_cam_world: np.ndarray
    camera: CameraModel
    domain: Domain


def sample_domain_inputs(scene: Scene, sample: FrameSample, seed: int, filt: DomainFilter
                         ) -> DomainInputs:
    """The render arguments of a domain-randomised frame (:mod:`hil.render.domains`), a pure
    function of (seed, sample.index). On the "carrier" mount the sample's own placements are
    kept; a free mount re-places the sample's UGVs in its own view (an "edge" sample needs only
    one corner in view). Placements that find no view are dropped."""
    rng = frame_rng(seed, sample.index)
    dom = sample_domain(rng, scene, filt)
    if dom.camera is None:
        camera = scene.camera
        Twc = jitter_camera(invert_transform(scene.T_cam_world), rng)
        ugvs = list(sample.ugvs)
    else:
        camera, Twc = dom.camera, dom.T_world_cam
        ugvs = []
        for _ in sample.ugvs:
            edge = sample.kind == "edge"
            placed = place_in_view(rng, scene, camera, Twc, need=1 if edge else dom.need,
                                   distance_m=dom.distance_m, margin=0.0 if edge else dom.margin,
                                   elevation_deg=None if edge else dom.elevation_deg,
                                   front_share=0.0 if edge else dom.front_share,
                                   tries=40 if dom.elevation_deg is None else 120)
            if placed is not None:
                x, y, yaw = placed
                speed = rng.uniform(0.0, 0.6) if rng.random() < 0.5 else 0.0
                ugvs.append(UgvPlacement(x, y, yaw, -speed * np.sin(yaw), speed * np.cos(yaw)))
    height = float(Twc[2, 3] - ground_z(scene.ugv, scene.frame))
    spec = random_scene(rng, [(u.x, u.y) for u in ugvs],
                        camera_xy=(float(Twc[0, 3]), float(Twc[1, 3])),
                        kind=dom.ground, occlude=sample.occluded and bool(ugvs) and dom.occluders,
                        negative=not ugvs, seed=int(rng.integers(0, 2**31 - 1)),
                        camera_height=height)
    backdrop = BACKDROP_PHOTOS[int(rng.integers(len(BACKDROP_PHOTOS)))] \
        if rng.random() < BACKDROP_SHARE else ""
    if not dom.backdrops:
        backdrop = ""
    spec = dataclasses.replace(spec, liveries=liveries_for(rng, dom.appearance, len(ugvs)),
                               backdrop=backdrop, backdrop_seed=int(rng.integers(0, 2**31 - 1)),
                               show_frame=spec.show_frame if dom.camera is None
                               else bool(rng.random() < 0.5))
    poses = [scene.ugv_pose(u.x, u.y, u.yaw) for u in ugvs]
    vel = [np.array([u.vx, u.vy, 0.0]) for u in ugvs]
    return DomainInputs(poses, spec, vel, invert_transform(Twc), camera, dom)


def coco_records(frame: RenderedFrame, image_id: int, file_name: str, seed: int
                 ) -> tuple[dict, list[dict]]:
    """The COCO image entry (with the ``ugv_gt`` record) and annotations of one frame.

    A UGV with no part of its corner quad inside the image gets no annotation (its ``ugv_gt``
    entry has ``annotation_id`` null)."""
    h, w = frame.image.shape[:2]
    anns: list[dict] = []
    ugvs_gt: list[dict] = []
    for k, u in enumerate(frame.ugvs):
        px = u.corners_px
        front = np.all(np.isfinite(px), axis=1)
        ann = corner_annotation(image_id * 10 + k + 1, image_id, px, u.visibility, w, h)
        if ann is not None:
            anns.append(ann)
        ann_id = None if ann is None else ann["id"]
        ugvs_gt.append({
            "annotation_id": ann_id,
            "T_world_ugv": np.round(u.T_world_ugv, 9).tolist(),
            "T_cam_ugv": np.round(u.T_cam_ugv, 9).tolist(),
            "corners_px": [None if not front[c] else [round(float(px[c, 0]), 4),
                                                      round(float(px[c, 1]), 4)]
                           for c in range(4)],
            "visibility": [int(v) for v in u.visibility]})
    return {"id": image_id, "file_name": file_name, "width": int(w), "height": int(h),
            "ugv_gt": {"scene": frame.spec.kind, "seed": int(seed), "ugvs": ugvs_gt,
                       "T_cam_world": np.round(frame.T_cam_world, 9).tolist()}}, anns


# ---------------------------------------------------------------------- writer
@dataclass(frozen=True)
class WriteOptions:
    """Arguments of one dataset; a resumed run must match them exactly."""

    n: int
    seed: int
    splits: dict[str, float]
    image_format: str = "jpg"
    jpeg_quality: int = 95
    camera_jitter: bool = True
    mix: dict[str, float] | None = None
    #: domain randomisation (:mod:`hil.render.domains`); None = the configured camera only
    domains: DomainFilter | None = None

    def manifest(self) -> dict:
        out = {"format_version": FORMAT_VERSION, "renderer_version": RENDERER_VERSION,
               "n": self.n, "seed": self.seed,
               "splits": self.splits, "image_format": self.image_format,
               "jpeg_quality": self.jpeg_quality, "camera_jitter": self.camera_jitter}
        if self.mix is not None:  # absent for the default mix (older renders stay resumable)
            out["mix"] = self.mix
        if self.domains is not None:
            out["domains"] = self.domains.manifest()
        return out


def _prepare_out(out: Path, opts: WriteOptions, force: bool) -> bool:
    """Check/create the output directory. Returns True when resuming a matching run."""
    if out.exists() and not out.is_dir():
        raise DatasetError(f"--out {out}: exists and is not a directory")
    manifest_path = out / WORK_DIR / "manifest.json"
    if out.exists() and any(out.iterdir()):
        if not force:
            if manifest_path.exists():
                try:
                    old = json.loads(manifest_path.read_text(encoding="utf-8"))
                except (OSError, json.JSONDecodeError):
                    old = None
                if old == json.loads(json.dumps(opts.manifest())):
                    return True
                raise DatasetError(f"--out {out}: holds a render with other arguments "
                                   f"({old}); use --force to replace it")
            raise DatasetError(f"--out {out}: directory is not empty; use --force to write "
                               "into it (replaces images/, the split JSON files and .render/)")
        for name in ("images", WORK_DIR):
            if (out / name).is_dir():
                shutil.rmtree(out / name)
        for split in opts.splits:
            (out / f"{split}.json").unlink(missing_ok=True)
    try:
        (out / WORK_DIR / "records").mkdir(parents=True, exist_ok=True)
        probe = out / WORK_DIR / ".write_probe"
        probe.write_text("ok", encoding="utf-8")
        probe.unlink()
    except OSError as exc:
        raise DatasetError(f"--out {out}: not writable ({exc.strerror or exc})") from None
    manifest_path.write_text(json.dumps(opts.manifest(), indent=1), encoding="utf-8")
    return False


_WORKER: dict = {}


def _worker_init(config_path: str | None) -> None:
    cv2.setNumThreads(1)
    from recovery.config import load_config
    scene = Scene.from_config(load_config(config_path) if config_path else load_config())
    _WORKER["renderer"] = Renderer(scene)


def render_with_options(base: Renderer, sample: FrameSample, seed: int, camera_jitter: bool,
                        domains: DomainFilter | None
                        ) -> tuple[RenderedFrame, Renderer, dict | None]:
    """Render one sampled frame as the dataset writer does: with the configured camera
    (``domains`` None) or a domain-randomised appearance, ground and mount within ``domains``.
    Returns the frame, the renderer that drew it (a domain's own lens has its own) and the
    frame's domain record (None without ``domains``)."""
    if domains is None:
        return render_sample(base, sample, seed, camera_jitter=camera_jitter), base, None
    inputs = sample_domain_inputs(base.scene, sample, seed, domains)
    renderer = base if inputs.camera is base.scene.camera else \
        Renderer(dataclasses.replace(base.scene, camera=inputs.camera))
    frame = renderer.render(inputs.poses, inputs.spec, velocities=inputs.velocities,
                            T_cam_world=inputs.T_cam_world)
    return frame, renderer, inputs.domain.record()


def _worker_job(job: tuple) -> int:
    sample, seed, split, out, opts = job
    image_id = sample.index + 1
    frame, renderer, domain = render_with_options(_WORKER["renderer"], sample, seed,
                                                  opts.camera_jitter, opts.domains)
    rel = f"images/{split}/{image_id:06d}.{opts.image_format}"
    path = Path(out) / rel
    params = [cv2.IMWRITE_JPEG_QUALITY, opts.jpeg_quality] if opts.image_format == "jpg" else \
        [cv2.IMWRITE_PNG_COMPRESSION, 3]
    ok, buf = cv2.imencode("." + opts.image_format, frame.image, params)
    if not ok:
        raise RuntimeError(f"encoding image {image_id} failed")
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(buf.tobytes())
    os.replace(tmp, path)
    image, anns = coco_records(frame, image_id, rel, seed)
    image["ugv_gt"]["camera"] = _camera_record(renderer.scene)
    image["ugv_gt"]["sample"] = {"kind": sample.kind, "group": sample.group,
                                 "occluded": sample.occluded}
    if domain is not None:
        image["ugv_gt"]["domain"] = domain
    rec = Path(out) / WORK_DIR / "records" / f"{image_id:06d}.json"
    tmp = rec.with_suffix(".tmp")
    tmp.write_text(json.dumps({"split": split, "image": image, "annotations": anns}),
                   encoding="utf-8")
    os.replace(tmp, rec)
    return image_id


def _camera_record(scene: Scene) -> dict:
    K = scene.camera.K
    return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]),
            "cy": float(K[1, 2]), "distortion": [float(v) for v in scene.camera.distortion],
            "width": int(scene.camera.width), "height": int(scene.camera.height)}


def write_dataset(out: str | Path, n: int, seed: int = 0, splits: dict[str, float] | None = None,
                  force: bool = False, workers: int = 2, config_path: str | None = None,
                  image_format: str = "jpg", jpeg_quality: int = 95, camera_jitter: bool = True,
                  progress: bool = True, mix: dict[str, float] | None = None,
                  domains: DomainFilter | None = None) -> dict[str, Path]:
    """Render ``n`` frames into ``out`` as COCO keypoint files; returns {split: json path}.

    Resumes a previous run with the same arguments; a non-empty ``out`` that is not such a run
    is a :class:`DatasetError` unless ``force``. ``workers`` processes render in parallel
    (1 = in this process). ``mix``: frame-kind shares for :func:`hil.poses.sample_frames`
    (None: its default mix). ``domains``: draw every frame's appearance, ground and camera
    mount from :mod:`hil.render.domains` within this filter (None: the configured camera).
    """
    if n <= 0:
        raise DatasetError(f"--n must be > 0, got {n}")
    if image_format not in ("jpg", "png"):
        raise DatasetError(f"image format must be jpg or png, got {image_format!r}")
    if not 1 <= jpeg_quality <= 100:
        raise DatasetError(f"JPEG quality must be in 1..100, got {jpeg_quality}")
    splits = splits or {"train": 0.75, "val": 0.25}
    if domains is not None and not photos_available():
        raise DatasetError("--domains draws real photographs, which need scikit-image "
                           "(pip install -e '.[train]')")
    try:  # before anything is written to ``out``
        mix = None if mix is None else check_mix(mix)
    except ValueError as exc:
        raise DatasetError(f"mix: {exc}") from None
    opts = WriteOptions(n=n, seed=seed, splits=dict(splits), image_format=image_format,
                        jpeg_quality=jpeg_quality, camera_jitter=camera_jitter, mix=mix,
                        domains=domains)
    out = Path(out)
    resuming = _prepare_out(out, opts, force)
    from recovery.config import load_config
    scene = Scene.from_config(load_config(config_path) if config_path else load_config())
    samples = sample_frames(n, seed, scene, mix=opts.mix)
    split_of = assign_splits(samples, opts.splits, seed)
    for name in opts.splits:
        (out / "images" / name).mkdir(parents=True, exist_ok=True)
    rec_dir = out / WORK_DIR / "records"
    todo = [s for s in samples if not (rec_dir / f"{s.index + 1:06d}.json").exists()]
    if resuming:
        log.info("resuming %s: %d of %d frames left", out, len(todo), n)
    jobs = [(s, seed, split_of[s.index], str(out), opts) for s in todo]
    bar = _progress(len(jobs), progress)
    if workers <= 1 or len(jobs) < 8:
        _worker_init(config_path)
        for job in jobs:
            _worker_job(job)
            bar.update(1)
    else:
        import multiprocessing as mp
        ctx = mp.get_context("spawn" if os.name == "nt" else "fork")
        with ctx.Pool(workers, initializer=_worker_init, initargs=(config_path,)) as pool:
            for _ in pool.imap_unordered(_worker_job, jobs, chunksize=4):
                bar.update(1)
    bar.close()
    return _assemble(out, samples, split_of, opts)


def _progress(total: int, enabled: bool):
    try:
        from tqdm import tqdm
        return tqdm(total=total, unit="frame", disable=not enabled, desc="render")
    except ImportError:   # pragma: no cover - tqdm is a dependency
        class _Null:
            def update(self, k): ...
            def close(self): ...
        return _Null()


def _assemble(out: Path, samples: Sequence[FrameSample], split_of: list[str],
              opts: WriteOptions) -> dict[str, Path]:
    # renderer_version: a re-render of the same seed by a renderer that draws differently is
    # another test set; eval reports it beside every figure
    info = {"description": "ugv-recovery synthetic renders", "seed": opts.seed,
            "version": FORMAT_VERSION, "renderer_version": RENDERER_VERSION}
    images: dict[str, list[dict]] = {name: [] for name in opts.splits}
    annotations: dict[str, list[dict]] = {name: [] for name in opts.splits}
    for s in samples:
        image_id = s.index + 1
        rec = json.loads((out / WORK_DIR / "records" / f"{image_id:06d}.json")
                         .read_text(encoding="utf-8"))
        images[rec["split"]].append(rec["image"])
        annotations[rec["split"]].extend(rec["annotations"])
    paths = {name: write_coco(out / f"{name}.json",
                              coco_document(images[name], annotations[name], info))
             for name in opts.splits}
    return paths


# ---------------------------------------------------------------------- preview
COLOURS = ((0, 0, 255), (0, 200, 0), (255, 80, 0), (0, 220, 255))   # k1 red .. k4 yellow


def draw_ground_truth(image: np.ndarray, corners: np.ndarray, visibility: np.ndarray
                      ) -> np.ndarray:
    """Copy of ``image`` with the quad, corners (filled = visible, ring = occluded) and a k1
    label drawn; corners with v = 0 are not drawn."""
    im = image.copy()
    for a, b in EDGES:
        if visibility[a] > 0 and visibility[b] > 0:
            cv2.line(im, tuple(int(v) for v in np.round(corners[a] * 16)),
                     tuple(int(v) for v in np.round(corners[b] * 16)), (255, 255, 255), 1,
                     cv2.LINE_AA, 4)
    for c in range(4):
        if visibility[c] == 0:
            continue
        p = tuple(int(v) for v in np.round(corners[c]))
        cv2.circle(im, p, 4, COLOURS[c], -1 if visibility[c] == 2 else 1, cv2.LINE_AA)
        if c == 0:
            cv2.putText(im, "k1", (p[0] + 5, p[1] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        COLOURS[0], 1, cv2.LINE_AA)
    return im


def contact_sheet(tiles: Iterable[tuple[np.ndarray, str]], path: str | Path, cols: int = 4,
                  scale: float = 0.5) -> Path:
    """Save a grid of (image, caption) tiles as one PNG/JPEG at ``path``."""
    ims = []
    for img, caption in tiles:
        t = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        (tw, th), _ = cv2.getTextSize(caption, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
        band = t[0:th + 8, 0:tw + 8]
        band[...] = (band.astype(np.uint16) * 2 // 5).astype(np.uint8)   # darken behind text
        cv2.putText(t, caption, (4, th + 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1,
                    cv2.LINE_AA)
        ims.append(t)
    if not ims:
        raise DatasetError("contact sheet: no images")
    h, w = ims[0].shape[:2]
    while len(ims) % cols:
        ims.append(np.zeros((h, w, 3), np.uint8))
    rows = [np.hstack(ims[i:i + cols]) for i in range(0, len(ims), cols)]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.vstack(rows), [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise DatasetError(f"could not write the contact sheet to {path}")
    return path


def preview_from_dataset(out: str | Path, path: str | Path, count: int = 16, seed: int = 0
                         ) -> Path:
    """Contact sheet of ``count`` random frames of a written dataset, ground truth drawn."""
    from recovery.coco import load_coco_keypoints
    out = Path(out)
    items = []
    for js in sorted(out.glob("*.json")):
        ds = load_coco_keypoints(js)
        items += [(img, js.stem) for img in ds.images]
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(items), size=min(count, len(items)), replace=False)
    tiles = []
    for i in sorted(pick):
        img, split = items[int(i)]
        im = cv2.imread(str(img.path), cv2.IMREAD_COLOR)
        for u in img.ugvs:
            corners = u.true_corners if u.true_corners is not None else u.keypoints
            im = draw_ground_truth(im, np.nan_to_num(corners), u.visibility)
        scene = (img.extra or {}).get("scene", "?")
        vis = " ".join("".join(str(int(v)) for v in u.visibility) for u in img.ugvs) or "neg"
        tiles.append((im, f"{split} {img.image_id} {scene} v={vis}"))
    return contact_sheet(tiles, path)


def preview_rendered(path: str | Path, count: int = 16, seed: int = 0,
                     config_path: str | None = None, mix: dict[str, float] | None = None,
                     domains: DomainFilter | None = None, camera_jitter: bool = True) -> Path:
    """Contact sheet of ``count`` freshly rendered frames, sampled and drawn as
    :func:`write_dataset` would with the same ``seed``, ``mix``, ``domains`` and
    ``camera_jitter``; each caption names the frame kind and scene (and, with ``domains``,
    the frame's appearance / ground / mount)."""
    from recovery.config import load_config
    if domains is not None and not photos_available():
        raise DatasetError("--domains draws real photographs, which need scikit-image "
                           "(pip install -e '.[train]')")
    try:
        mix = None if mix is None else check_mix(mix)
    except ValueError as exc:
        raise DatasetError(f"mix: {exc}") from None
    scene = Scene.from_config(load_config(config_path) if config_path else load_config())
    base = Renderer(scene)
    samples = sample_frames(max(count * 4, 64), seed, scene, mix=mix)
    rng = np.random.default_rng(seed)
    pick = sorted(int(i) for i in rng.choice(len(samples), size=count, replace=False))
    tiles = []
    for i in pick:
        fr, _, domain = render_with_options(base, samples[i], seed, camera_jitter, domains)
        im = fr.image
        for u in fr.ugvs:
            im = draw_ground_truth(im, np.nan_to_num(u.corners_px), u.visibility)
        vis = " ".join("".join(str(int(v)) for v in u.visibility) for u in fr.ugvs) or "neg"
        where = fr.spec.kind if domain is None else \
            f"{domain['appearance']}/{domain['ground']}/{domain['mount']}"
        tiles.append((im, f"{samples[i].kind} {where} v={vis}"))
    return contact_sheet(tiles, path)
