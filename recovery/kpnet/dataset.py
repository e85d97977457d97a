"""COCO keypoint files -> network inputs and targets (a torch ``Dataset``).

Reads through :func:`recovery.coco.load_coco_keypoints` (the docs/data.md reader API). Per sample:
BGR image -> letterbox to the input size (as the detector does: INTER_AREA when shrinking) ->
(in a share of the frames, plate mixing: one UGV wears another frame's top plate) ->
random affine crop / scale / rotation -> photometric changes -> RGB, /255, ImageNet
normalisation; targets drawn at stride 8 in the crop's pixels. Deterministic: the randomness of
sample ``i`` in epoch ``e`` comes from ``np.random.default_rng([seed, e, i])``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from recovery.coco import polygon_area
from recovery.kpnet import MEAN_RGB, STD_RGB
from recovery.kpnet.augment import (
    AugmentSpec,
    apply_affine,
    letterbox_affine,
    paste_plate,
    photometric,
    sample_affine,
    valid_cells,
    warp_image,
)
from recovery.kpnet.targets import TargetSpec, make_targets, output_size

#: Plate mixing takes donor plates at least this large (sqrt of the quad's area, px): a smaller
#: one would be a blur when stretched over a near UGV.
MIN_DONOR_PLATE_PX = 24.0
#: Donor samples drawn before plate mixing gives up on a frame.
DONOR_TRIES = 4

#: Padding colour (BGR) of the letterbox and of warped-in borders: the ImageNet mean.
PAD_BGR = tuple(int(round(255 * m)) for m in MEAN_RGB[::-1])
_MEAN = np.array(MEAN_RGB, np.float32).reshape(3, 1, 1)
_STD = np.array(STD_RGB, np.float32).reshape(3, 1, 1)


def normalise_rgb(img_bgr: np.ndarray) -> np.ndarray:
    """BGR uint8 (H, W, 3) -> float32 (3, H, W) RGB in [0, 1], ImageNet-normalised."""
    rgb = img_bgr[:, :, ::-1].transpose(2, 0, 1).astype(np.float32) / 255.0
    return (rgb - _MEAN) / _STD


def letterbox_image(img: np.ndarray, input_hw: tuple[int, int]) -> np.ndarray:
    """Aspect-keeping resize of a BGR image into ``input_hw``, centred, mean-colour padding."""
    h, w = img.shape[:2]
    ih, iw = input_hw
    a = letterbox_affine((w, h), input_hw)
    s = a[0, 0]
    if abs(s - 1.0) < 1e-9 and (h, w) == (ih, iw):
        return img
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    if abs(a[0, 2] - (s * 0.5 - 0.5)) < 1e-6 and abs(a[1, 2] - (s * 0.5 - 0.5)) < 1e-6:
        return cv2.resize(img, (iw, ih), interpolation=interp)  # same aspect: plain resize
    nw, nh = int(round(w * s)), int(round(h * s))
    small = cv2.resize(img, (nw, nh), interpolation=interp)
    canvas = np.empty((ih, iw, 3), np.uint8)
    canvas[:] = PAD_BGR
    ox, oy = (iw - nw) // 2, (ih - nh) // 2
    canvas[oy:oy + nh, ox:ox + nw] = small
    return canvas


@dataclass(frozen=True)
class Sample:
    """One frame's UGVs in original pixels (see :meth:`from_coco`)."""

    path: Path
    width: int
    height: int
    corners: tuple[np.ndarray, ...]   # (4, 2) per UGV, true positions where known
    heat: tuple[np.ndarray, ...]      # (4,) bool: labelled in the image (v > 0)
    known: tuple[np.ndarray, ...]     # (4,) bool: position known (v > 0 or ugv_gt corner)
    #: (4,) bool per UGV: visible (v == 2: in the image and not covered)
    visible: tuple[np.ndarray, ...] = ()


def samples_from_coco(path: str | Path, check_images: bool = True,
                      images_root: str | Path | None = None) -> list[Sample]:
    """Read a COCO keypoint file into :class:`Sample` records (raises ``CocoError``);
    ``images_root`` is searched first for the image files (``recovery.coco``)."""
    from recovery.coco import load_coco_keypoints

    ds = load_coco_keypoints(path, check_images=check_images, images_root=images_root)
    out = []
    for im in ds.images:
        cs, hs, ks, vs = [], [], [], []
        for u in im.ugvs:
            kp = np.asarray(u.keypoints, np.float64).reshape(4, 2).copy()
            vis = np.asarray(u.visibility).reshape(4)
            heat = vis > 0
            vs.append(vis == 2)
            known = heat.copy()
            if u.true_corners is not None:
                tc = np.asarray(u.true_corners, np.float64).reshape(4, 2)
                fill = (~heat) & np.all(np.isfinite(tc), axis=1)
                kp[fill] = tc[fill]
                known |= fill
            cs.append(kp)
            hs.append(heat)
            ks.append(known)
        out.append(Sample(Path(im.path), int(im.width), int(im.height), tuple(cs), tuple(hs),
                          tuple(ks), tuple(vs)))
    return out


class KeypointDataset(Dataset):
    """Augmented (image, heatmaps, pafs) tensors; call :meth:`set_epoch` before each epoch."""

    def __init__(self, samples: list[Sample], augment: AugmentSpec | None = None,
                 targets: TargetSpec | None = None, seed: int = 0) -> None:
        if not samples:
            raise ValueError("dataset has no images")
        augment = augment if augment is not None else AugmentSpec()
        targets = targets if targets is not None else TargetSpec()
        self.samples = samples
        self.augment = augment
        self.targets = targets
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.samples)

    def load(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
        """Numpy sample ``i``: image (3, h, w), heatmaps (5, h/8, w/8), pafs (8, h/8, w/8), info."""
        s = self.samples[i]
        rng = np.random.default_rng([self.seed, self.epoch, i])
        img = cv2.imread(str(s.path), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(f"cannot read image {s.path}")
        if self.augment.enabled and self.augment.plate_mix > 0 and \
                rng.random() < self.augment.plate_mix:
            img = self.mix_plate(img, s, rng)
        base_img = letterbox_image(img, self.augment.input_hw)
        base = letterbox_affine((img.shape[1], img.shape[0]), self.augment.input_hw)
        # the affine below maps ORIGINAL pixels; compose with the inverse of the letterbox so
        # that the warp is applied to the letterboxed image (already shrunk with INTER_AREA)
        ugv = rng.integers(len(s.corners)) if s.corners else None
        centre = extent = None
        if ugv is not None:
            kn = s.known[ugv] | s.heat[ugv]
            pts = s.corners[ugv][kn]
            vis_pts = s.corners[ugv][s.heat[ugv]]
            if len(vis_pts):
                centre = vis_pts.mean(axis=0)
                extent = pts
        a, out_hw = sample_affine(rng, (img.shape[1], img.shape[0]), self.augment, centre, extent)
        a_h = np.vstack([a, [0, 0, 1]])
        b_h = np.vstack([base, [0, 0, 1]])
        warp = (a_h @ np.linalg.inv(b_h))[:2]
        crop = cv2.warpAffine(base_img, warp, (out_hw[1], out_hw[0]), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=PAD_BGR)
        crop = photometric(rng, crop, self.augment)
        stride = self.targets.stride
        valid = valid_cells(a, (img.shape[1], img.shape[0]), out_hw, stride)
        corners = [apply_affine(a, c) for c in s.corners]
        hm, paf = make_targets(corners, list(s.heat), list(s.known),
                               output_size(*out_hw, stride), self.targets, valid)
        return normalise_rgb(crop), hm, paf, {"affine": a, "index": i}

    def mix_plate(self, img: np.ndarray, s: Sample, rng: np.random.Generator) -> np.ndarray:
        """``img`` (sample ``s``, original pixels) with one of its fully visible UGVs wearing
        the top plate of a fully visible UGV of another sample (at least
        :data:`MIN_DONOR_PLATE_PX` across; up to :data:`DONOR_TRIES` draws); ``img`` itself
        when either has none."""
        mine = [k for k, v in enumerate(s.visible) if v.all()]
        if not mine:
            return img
        corners = s.corners[mine[int(rng.integers(len(mine)))]]
        for _ in range(DONOR_TRIES):
            d = self.samples[int(rng.integers(len(self.samples)))]
            theirs = [c for c, v in zip(d.corners, d.visible, strict=True)
                      if v.all() and np.sqrt(polygon_area(c)) >= MIN_DONOR_PLATE_PX]
            if not theirs or d.path == s.path:
                continue
            donor = cv2.imread(str(d.path), cv2.IMREAD_COLOR)
            if donor is None:
                raise FileNotFoundError(f"cannot read image {d.path}")
            return paste_plate(img, corners, donor, theirs[int(rng.integers(len(theirs)))])
        return img

    def __getitem__(self, i: int):
        x, hm, paf, _ = self.load(i)
        return torch.from_numpy(x), torch.from_numpy(hm), torch.from_numpy(paf)


__all__ = ["KeypointDataset", "Sample", "samples_from_coco", "normalise_rgb",
           "letterbox_image", "warp_image", "PAD_BGR"]
