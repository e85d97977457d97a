"""The training loop: AdamW + bf16 autocast + channels_last on crops (default), or the paper's
SGD schedule; checkpoints every epoch (resumable mid-epoch), CSV/JSON log, seeded.

An "epoch" is ``epoch_size`` training samples (default: the whole training set), drawn from a
per-epoch seeded permutation that cycles through the set; the background-sampling share grows
per epoch (5 % + 2 % per epoch by default). Validation runs on whole frames at the input size
(no augmentation): the loss with every pixel counted and a quick corner metric (per-channel
argmax + weighted centroid; no PAF assembly), on the first ``val_limit`` validation frames.
"""

from __future__ import annotations

import contextlib
import csv
import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from recovery.kpnet.augment import AugmentSpec
from recovery.kpnet.dataset import KeypointDataset, Sample, samples_from_coco
from recovery.kpnet.loss import background_fraction, kpnet_loss
from recovery.kpnet.model import KPNetSpec, UGVKPNet, spec_for
from recovery.kpnet.targets import TargetSpec

log = logging.getLogger(__name__)

LOG_FIELDS = ("epoch", "steps", "samples_seen", "lr", "bg_fraction", "train_loss", "train_hm",
              "train_paf", "val_loss", "val_hm", "val_paf", "val_median_err_px",
              "val_mean_err_px", "val_recall_8px", "val_false_peaks", "elapsed_min")


@dataclass
class TrainConfig:
    """Everything a run needs; saved in every checkpoint. Lengths in input pixels."""

    data: str | tuple[str, ...]
    out: str
    val: str | None = None
    model: str = "full"
    isb: bool = True
    mc: bool = True
    ra: bool = True
    stages: int | None = None
    epochs: int = 30
    epoch_size: int | None = None
    batch: int = 16
    input_hw: tuple[int, int] = (360, 640)
    crop: tuple[int, int] | None = (160, 256)
    optimizer: str = "adamw"
    lr: float | None = None
    weight_decay: float | None = None
    momentum: float = 0.9
    warmup_steps: int = 100
    plateau_patience: int = 5
    bf16: bool = True
    channels_last: bool = True
    target_kind: str = "circle"
    radius: float = 8.0
    sigma: float = 6.0
    paf_width: float = 6.0
    bg_start: float = 0.05
    bg_step: float = 0.02
    w_paf: float = 0.1
    seed: int = 0
    threads: int = 2
    workers: int = 0
    val_limit: int = 100
    time_limit_min: float | None = None
    schedule: str = "steps"
    augment: bool = True
    init: str | None = None
    images: str | None = None   # folder searched first for the COCO files' images

    def __post_init__(self) -> None:
        if isinstance(self.data, (list, tuple)):
            if not self.data:
                raise ValueError("data needs at least one COCO keypoint file")
            self.data = tuple(str(d) for d in self.data)
        if self.optimizer not in ("adamw", "sgd"):
            raise ValueError(f"optimizer must be 'adamw' or 'sgd', got {self.optimizer!r}")
        if self.schedule not in ("steps", "time"):
            raise ValueError(f"schedule must be 'steps' or 'time', got {self.schedule!r}")
        if self.schedule == "time" and not self.time_limit_min:
            raise ValueError("schedule 'time' needs time_limit_min")
        if self.epochs < 1 or self.batch < 1:
            raise ValueError("epochs and batch must be >= 1")
        self.input_hw = tuple(int(v) for v in self.input_hw)  # type: ignore[assignment]
        if self.crop is not None:
            self.crop = tuple(int(v) for v in self.crop)  # type: ignore[assignment]
            if self.crop[0] > self.input_hw[0] or self.crop[1] > self.input_hw[1]:
                raise ValueError(f"crop {self.crop} larger than input {self.input_hw}")

    @property
    def base_lr(self) -> float:
        """AdamW 2e-3 (the measured fast recipe); SGD 0.5 (the paper)."""
        if self.lr is not None:
            return self.lr
        return 2e-3 if self.optimizer == "adamw" else 0.5

    @property
    def wd(self) -> float:
        """AdamW 1e-2 (decoupled); SGD 1e-4 (the paper)."""
        if self.weight_decay is not None:
            return self.weight_decay
        return 1e-2 if self.optimizer == "adamw" else 1e-4

    def spec(self) -> KPNetSpec:
        return spec_for(self.model, isb=self.isb, mc=self.mc, ra=self.ra, stages=self.stages)

    def target_spec(self) -> TargetSpec:
        return TargetSpec(kind=self.target_kind, radius=self.radius, sigma=self.sigma,
                          paf_width=self.paf_width)

    def augment_spec(self, train: bool = True) -> AugmentSpec:
        if train:
            return AugmentSpec(input_hw=self.input_hw, crop=self.crop, enabled=self.augment)
        return AugmentSpec(input_hw=self.input_hw, crop=None, enabled=False)


def _autocast(enabled: bool):
    return torch.autocast("cpu", dtype=torch.bfloat16) if enabled else contextlib.nullcontext()


def decode_peaks(hm: np.ndarray, threshold: float = 0.3, floor: float = 0.1) -> np.ndarray:
    """Quick decoder: (5, h, w) heatmaps -> (4, 3) [x, y, score] input px, NaN below threshold.

    Per corner channel: argmax, then the weighted centroid of max(h - floor * peak, 0) in a 5 x 5
    window, mapped to input pixels ((g + 0.5) * 8 - 0.5).
    """
    out = np.full((4, 3), np.nan)
    _, h, w = hm.shape
    for c in range(4):
        m = hm[c]
        iy, ix = np.unravel_index(int(np.argmax(m)), m.shape)
        peak = float(m[iy, ix])
        if peak < threshold:
            continue
        y0, y1, x0, x1 = max(iy - 2, 0), min(iy + 3, h), max(ix - 2, 0), min(ix + 3, w)
        win = np.maximum(m[y0:y1, x0:x1] - floor * peak, 0)
        gy, gx = np.mgrid[y0:y1, x0:x1]
        t = win.sum()
        cx, cy = (float((win * gx).sum() / t), float((win * gy).sum() / t)) if t > 0 else (ix, iy)
        out[c] = ((cx + 0.5) * 8 - 0.5, (cy + 0.5) * 8 - 0.5, peak)
    return out


@torch.no_grad()
def validate(model: UGVKPNet, ds: KeypointDataset, limit: int, bf16: bool,
             channels_last: bool, batch: int = 4) -> dict[str, float]:
    """Whole-frame validation: loss (all pixels), corner errors of labelled visible corners."""
    model.eval()
    n = min(limit, len(ds))
    losses, hms, pafs, errs = [], [], [], []
    n_gt = n_hit = false_peaks = 0
    for start in range(0, n, batch):
        items = [ds.load(i) for i in range(start, min(start + batch, n))]
        x = torch.from_numpy(np.stack([it[0] for it in items]))
        hm_t = torch.from_numpy(np.stack([it[1] for it in items]))
        paf_t = torch.from_numpy(np.stack([it[2] for it in items]))
        if channels_last:
            x = x.to(memory_format=torch.channels_last)
        with _autocast(bf16):
            outs = model(x)
        outs = [(h.float(), p.float()) for h, p in outs]
        loss, parts = kpnet_loss(outs, hm_t, paf_t, 1.0)
        losses.append(float(loss))
        hms.append(parts["hm"])
        pafs.append(parts["paf"])
        pred_hm = outs[-1][0].numpy()
        for k, it in enumerate(items):
            a = it[3]["affine"]
            s = ds.samples[it[3]["index"]]
            peaks = decode_peaks(pred_hm[k])
            if not s.corners:
                false_peaks += int(np.isfinite(peaks[:, 0]).sum())
                continue
            from recovery.kpnet.augment import apply_affine
            gt = apply_affine(a, s.corners[0])
            for c in range(4):
                if not s.heat[0][c]:
                    continue
                n_gt += 1
                if np.isfinite(peaks[c, 0]):
                    e = float(np.hypot(*(peaks[c, :2] - gt[c])))
                    errs.append(e)
                    n_hit += e <= 8.0
    model.train()
    e = np.array(errs) if errs else np.array([np.nan])
    return {"val_loss": float(np.mean(losses)), "val_hm": float(np.mean(hms)),
            "val_paf": float(np.mean(pafs)), "val_median_err_px": float(np.median(e)),
            "val_mean_err_px": float(np.mean(e)),
            "val_recall_8px": float(n_hit / n_gt) if n_gt else float("nan"),
            "val_false_peaks": float(false_peaks)}


class Trainer:
    """One training run (see :class:`TrainConfig`); ``run()`` returns the last log row."""

    def __init__(self, cfg: TrainConfig, train_samples: list[Sample] | None = None,
                 val_samples: list[Sample] | None = None, resume: str | None = None) -> None:
        self.cfg = cfg
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.out = Path(cfg.out)
        self.out.mkdir(parents=True, exist_ok=True)
        if train_samples is None:
            files = cfg.data if isinstance(cfg.data, tuple) else (cfg.data,)
            train_samples = [s for f in files
                             for s in samples_from_coco(f, images_root=cfg.images)]
        if val_samples is None and cfg.val:
            val_samples = samples_from_coco(cfg.val, images_root=cfg.images)
        self.train_ds = KeypointDataset(train_samples, cfg.augment_spec(True), cfg.target_spec(),
                                        cfg.seed)
        self.val_ds = KeypointDataset(val_samples, cfg.augment_spec(False), cfg.target_spec(),
                                      cfg.seed) if val_samples else None
        self.spec = cfg.spec()
        self.model = UGVKPNet(self.spec)
        if cfg.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        if cfg.optimizer == "adamw":
            self.opt: torch.optim.Optimizer = torch.optim.AdamW(
                self.model.parameters(), lr=cfg.base_lr, weight_decay=cfg.wd)
        else:
            self.opt = torch.optim.SGD(self.model.parameters(), lr=cfg.base_lr,
                                       momentum=cfg.momentum, weight_decay=cfg.wd)
        self.plateau = torch.optim.lr_scheduler.ReduceLROnPlateau(
            self.opt, mode="min", factor=0.5, patience=cfg.plateau_patience)
        self.epoch_size = cfg.epoch_size or len(self.train_ds)
        self.steps_per_epoch = max(1, self.epoch_size // cfg.batch)
        self.total_steps = self.steps_per_epoch * cfg.epochs
        self.epoch = 0
        self.next_batch = 0
        self.step = 0
        self.elapsed = 0.0
        self.history: list[dict] = []
        self.best = math.inf
        self.epoch_loss: list[float] = []
        self.epoch_parts: list[tuple[float, float]] = []
        if resume and cfg.init:
            raise ValueError("give either resume (continue a run) or init (start from weights)")
        if resume:
            self._load(resume)
        elif cfg.init:
            self._init_weights(cfg.init)

    # ------------------------------------------------------------------ schedule / data
    def lr_at(self, step: int) -> float:
        """AdamW: linear warm-up then cosine to 1 % over all steps; SGD: plateau-driven.

        With ``schedule="time"`` the cosine runs over the time limit instead of the steps (for
        a fixed wall-clock budget on a shared machine; the pacing then depends on the machine's
        speed, so such a run is not bit-reproducible).
        """
        base = self.cfg.base_lr
        if self.cfg.optimizer == "sgd":
            return self.opt.param_groups[0]["lr"]
        if step < self.cfg.warmup_steps:
            return base * (step + 1) / self.cfg.warmup_steps
        if self.cfg.schedule == "time":
            t = min(1.0, self.elapsed / (60.0 * float(self.cfg.time_limit_min or 1.0)))
        else:
            t = min(1.0, (step - self.cfg.warmup_steps) / max(1, self.total_steps
                                                              - self.cfg.warmup_steps))
        return base * (0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * t)))

    def epoch_indices(self, epoch: int) -> np.ndarray:
        """The samples of ``epoch``: a cycling walk over seeded permutations of the set."""
        n = len(self.train_ds)
        start = epoch * self.epoch_size
        first, last = start // n, (start + self.epoch_size - 1) // n
        perms = [np.random.default_rng([self.cfg.seed, 7919, p]).permutation(n)
                 for p in range(first, last + 1)]
        walk = np.concatenate(perms)
        off = start - first * n
        return walk[off:off + self.epoch_size]

    # ------------------------------------------------------------------ checkpoints
    def _state(self) -> dict:
        return {"model": self.model.state_dict(), "optimizer": self.opt.state_dict(),
                "plateau": self.plateau.state_dict(), "spec": self.spec.to_dict(),
                "config": asdict(self.cfg), "target": asdict(self.cfg.target_spec()),
                "epoch": self.epoch, "next_batch": self.next_batch, "step": self.step,
                "elapsed_s": self.elapsed, "history": self.history, "best": self.best,
                "epoch_loss": self.epoch_loss, "epoch_parts": self.epoch_parts,
                "torch_rng": torch.get_rng_state()}

    def save(self, name: str = "last.pt") -> Path:
        path = self.out / name
        tmp = path.with_suffix(".tmp")
        torch.save(self._state(), tmp)
        tmp.replace(path)
        return path

    def _load(self, path: str) -> None:
        ck = torch.load(path, map_location="cpu", weights_only=False)
        if KPNetSpec.from_dict(ck["spec"]) != self.spec:
            raise ValueError(f"checkpoint {path} has another architecture than this config")
        self.model.load_state_dict(ck["model"])
        self.opt.load_state_dict(ck["optimizer"])
        self.plateau.load_state_dict(ck["plateau"])
        self.epoch, self.next_batch, self.step = ck["epoch"], ck["next_batch"], ck["step"]
        self.elapsed, self.history, self.best = ck["elapsed_s"], ck["history"], ck["best"]
        self.epoch_loss = list(ck.get("epoch_loss", []))
        self.epoch_parts = [tuple(p) for p in ck.get("epoch_parts", [])]
        torch.set_rng_state(ck["torch_rng"])
        log.info("resumed %s at epoch %d batch %d (%.1f min trained)", path, self.epoch,
                 self.next_batch, self.elapsed / 60)

    def _init_weights(self, path: str) -> None:
        """Start from the model weights of checkpoint ``path`` (a fine-tune): the optimizer,
        the schedule, the epoch count and the log start afresh."""
        ck = torch.load(path, map_location="cpu", weights_only=False)
        if KPNetSpec.from_dict(ck["spec"]) != self.spec:
            raise ValueError(f"checkpoint {path} has another architecture than this config")
        self.model.load_state_dict(ck["model"])
        log.info("initialised from the weights of %s (%.1f min trained there)", path,
                 ck.get("elapsed_s", 0.0) / 60)

    def _write_log(self) -> None:
        with open(self.out / "log.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS, extrasaction="ignore")
            w.writeheader()
            for row in self.history:
                w.writerow(row)
        (self.out / "log.json").write_text(json.dumps(
            {"config": asdict(self.cfg), "spec": self.spec.to_dict(), "epochs": self.history},
            indent=1))

    # ------------------------------------------------------------------ loop
    def run(self, progress: bool = True) -> dict:
        from tqdm import tqdm

        cfg = self.cfg
        limit_s = cfg.time_limit_min * 60 if cfg.time_limit_min else math.inf
        t_start = time.monotonic() - self.elapsed
        stop = False
        while self.epoch < cfg.epochs and not stop:
            self.train_ds.set_epoch(self.epoch)
            idx = self.epoch_indices(self.epoch)[self.next_batch * cfg.batch:
                                                 self.steps_per_epoch * cfg.batch]
            loader = DataLoader(torch.utils.data.Subset(self.train_ds, idx.tolist()),
                                batch_size=cfg.batch, shuffle=False, num_workers=cfg.workers,
                                drop_last=True)
            bg = background_fraction(self.epoch, cfg.bg_start, cfg.bg_step)
            gen = torch.Generator().manual_seed(cfg.seed * 1000003 + self.epoch * 7877
                                                + self.next_batch)
            bar = tqdm(loader, desc=f"epoch {self.epoch + 1}/{cfg.epochs}", disable=not progress,
                       initial=self.next_batch, total=self.steps_per_epoch, dynamic_ncols=True)
            self.model.train()
            for x, hm_t, paf_t in bar:
                for g in self.opt.param_groups:
                    g["lr"] = self.lr_at(self.step)
                if cfg.channels_last:
                    x = x.to(memory_format=torch.channels_last)
                with _autocast(cfg.bf16):
                    outs = self.model(x)
                loss, parts = kpnet_loss(outs, hm_t, paf_t, bg, w_paf=cfg.w_paf, generator=gen)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"loss is {float(loss)} at step {self.step}")
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), 5.0)
                self.opt.step()
                self.step += 1
                self.next_batch += 1
                self.epoch_loss.append(float(loss.detach()))
                self.epoch_parts.append((parts["hm"], parts["paf"]))
                bar.set_postfix(loss=f"{self.epoch_loss[-1]:.4f}", hm=f"{parts['hm']:.4f}",
                                paf=f"{parts['paf']:.4f}")
                self.elapsed = time.monotonic() - t_start
                if self.elapsed > limit_s:
                    stop = True
                    break
            bar.close()
            if stop and self.next_batch < self.steps_per_epoch:
                log.info("time limit reached in epoch %d at batch %d: closing the epoch early",
                         self.epoch + 1, self.next_batch)
            self._end_epoch(bg)
        self.elapsed = time.monotonic() - t_start
        self.save()
        return self.history[-1] if self.history else {}

    def _end_epoch(self, bg: float) -> None:
        row: dict = {"epoch": self.epoch + 1, "steps": self.step,
                     "samples_seen": self.step * self.cfg.batch,
                     "lr": self.opt.param_groups[0]["lr"], "bg_fraction": bg,
                     "train_loss": float(np.mean(self.epoch_loss)) if self.epoch_loss else None}
        if self.val_ds is not None:
            v = validate(self.model, self.val_ds, self.cfg.val_limit, self.cfg.bf16,
                         self.cfg.channels_last)
            row.update(v)
            if self.cfg.optimizer == "sgd":
                self.plateau.step(v["val_loss"])
        elif self.cfg.optimizer == "sgd":
            self.plateau.step(row["train_loss"])
        row["elapsed_min"] = round(self.elapsed / 60, 2)
        if self.epoch_parts:
            row["train_hm"] = float(np.mean([p[0] for p in self.epoch_parts]))
            row["train_paf"] = float(np.mean([p[1] for p in self.epoch_parts]))
        self.history.append(row)
        self.epoch += 1
        self.next_batch = 0
        self.epoch_loss = []
        self.epoch_parts = []
        self._write_log()
        self.save()
        key = row.get("val_loss", row["train_loss"])
        if key is not None and key < self.best:
            self.best = key
            self.save("best.pt")
        log.info("epoch %d: %s", row["epoch"], json.dumps(
            {k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}))


def load_checkpoint_model(path: str | Path) -> tuple[UGVKPNet, dict]:
    """The network of a checkpoint (eval mode, fp32, contiguous) and the checkpoint dict."""
    ck = torch.load(str(path), map_location="cpu", weights_only=False)
    if "spec" not in ck or "model" not in ck:
        raise ValueError(f"{path} is not a UGV-KPNet checkpoint (no 'spec'/'model')")
    model = UGVKPNet(KPNetSpec.from_dict(ck["spec"]))
    model.load_state_dict(ck["model"])
    model = model.to(memory_format=torch.contiguous_format).eval()
    return model, ck
