"""The training loop: AdamW + bf16 autocast + channels_last on crops (default), or the paper's
SGD schedule; checkpoints every epoch (resumable mid-epoch), CSV/JSON log, seeded.

An "epoch" is ``epoch_size`` training samples (default: the whole training set), drawn from a
per-epoch seeded permutation that cycles through the set; the background-sampling share grows
per epoch (5 % + 2 % per epoch by default). Validation runs on whole frames at the input size
(no augmentation): the loss with every pixel counted and a quick corner metric (per-channel
argmax + weighted centroid; no PAF assembly), on the first ``val_limit`` validation frames.

Devices and precision (:func:`choose_precision`): ``device`` cpu, cuda or auto (cuda when
available); ``precision`` auto picks bf16 autocast on a CPU with AMX (faster there) and fp32 on
one without (bf16 is about 1.7x slower there), bf16 on a CUDA device that supports it, else fp16
with a GradScaler; channels_last unless disabled. The choice and its reason are logged and kept
in the checkpoint (``precision``, and one ``segments`` entry per start or resume). Every
convolution is first checked in that precision and memory format (:mod:`recovery.kpnet.kernels`;
a layer whose kernel is wrong here computes in the contiguous format: ``routed_convolutions``
in the segment and in log.json). Checkpoints hold CPU tensors only, so a run moves between CPU
and CUDA machines. With ``ddp`` the run is one process of a torchrun job
(:mod:`recovery.kpnet.distributed`).

Resume (``Trainer(cfg, resume=path)``): the model, optimizer, schedule state, epoch, batch within
the epoch, elapsed time, log and best score come from the checkpoint; everything else from
``cfg``, so a resume may read other ``data``/``val`` files and take another ``epochs`` or
``time_limit_min`` (a total for the whole run, the checkpoint's minutes counted in). The
architecture, the optimizer kind and, mid-epoch, the batch must match.
:func:`config_for_resume` builds that ``cfg`` from the checkpoint's own with some fields
replaced (what ``ugv-recovery train --resume`` does with the options given on its command line).
"""

from __future__ import annotations

import contextlib
import csv
import json
import logging
import math
import platform
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from recovery.kpnet.augment import AugmentSpec
from recovery.kpnet.dataset import KeypointDataset, Sample, samples_from_coco
from recovery.kpnet.distributed import DistEnv, Sync, init_process_group, shard_steps
from recovery.kpnet.kernels import guard_convolutions
from recovery.kpnet.loss import background_fraction, kpnet_loss
from recovery.kpnet.model import PREDICTION_MODULES, KPNetSpec, UGVKPNet, spec_for, widen
from recovery.kpnet.targets import TargetSpec

log = logging.getLogger(__name__)

LOG_FIELDS = ("epoch", "steps", "samples_seen", "lr", "bg_fraction", "train_loss", "train_hm",
              "train_paf", "val_loss", "val_hm", "val_paf", "val_median_err_px",
              "val_mean_err_px", "val_recall_8px", "val_false_peaks", "elapsed_min",
              "precision", "device", "world_size", "skipped_steps")

#: Consecutive steps with a non-finite loss or gradient (skipped, weights kept) before a run
#: is declared diverged. One skip is harmless. (The rare skips of bf16 runs before session 10
#: were a wrong kernel's overflowing weight gradient: recovery.kpnet.kernels.)
MAX_SKIPPED_IN_A_ROW = 5

PRECISIONS = ("auto", "bf16", "fp16", "fp32")
DEVICES = ("auto", "cpu", "cuda")
#: TrainConfig fields that describe the machine, not the recipe: on resume they come from the
#: new command line (its defaults when not given), never from the checkpoint.
MACHINE_FIELDS = ("device", "precision", "bf16", "channels_last", "ddp", "threads", "workers")


@dataclass
class TrainConfig:
    """Everything a run needs; saved in every checkpoint. Lengths in input pixels."""

    data: str | tuple[str, ...]
    out: str
    val: str | tuple[str, ...] | None = None
    model: str = "full"
    isb: bool = True
    mc: bool = True
    ra: bool = True
    stages: int | None = None
    #: every channel width multiplied by this (rounded to even): a wider or narrower network
    width: float = 1.0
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
    photometric: str = "camera"  # basic | camera (recovery.kpnet.augment.PHOTOMETRIC_MODES)
    plate_mix: float = 0.25      # share of frames whose UGV wears another frame's top plate
    hue_spin: float = 0.0        # share of crops whose hue turns by any angle ("camera" mode)
    squash: float = 0.0          # share of crops squashed vertically (x 0.6-0.95)
    shrink: float = 0.0          # share of crops whose UGV above 70 px is shrunk x 0.4-0.7
    enlarge: float = 0.0         # share of crops whose UGV below 45 px is enlarged x 1.5-2.5
    init: str | None = None
    fresh_heads: bool = False    # with init: new prediction stages (e.g. for another target kind)
    images: str | None = None   # folder searched first for the COCO files' images
    precision: str = "auto"     # auto | bf16 | fp16 | fp32 (choose_precision)
    device: str = "auto"        # auto | cpu | cuda | cuda:N
    ddp: bool = False           # one process of a torchrun job

    def __post_init__(self) -> None:
        if isinstance(self.data, (list, tuple)):
            if not self.data:
                raise ValueError("data needs at least one COCO keypoint file")
            self.data = tuple(str(d) for d in self.data)
        if isinstance(self.val, (list, tuple)):  # one file is kept as a name, as before
            vals = tuple(str(v) for v in self.val)
            self.val = vals if len(vals) > 1 else (vals[0] if vals else None)
        if self.optimizer not in ("adamw", "sgd"):
            raise ValueError(f"optimizer must be 'adamw' or 'sgd', got {self.optimizer!r}")
        if self.schedule not in ("steps", "time"):
            raise ValueError(f"schedule must be 'steps' or 'time', got {self.schedule!r}")
        if self.schedule == "time" and not self.time_limit_min:
            raise ValueError("schedule 'time' needs time_limit_min")
        if self.epochs < 1 or self.batch < 1:
            raise ValueError("epochs and batch must be >= 1")
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if not (self.device in DEVICES or str(self.device).startswith("cuda:")):
            raise ValueError(f"device must be one of {DEVICES} (or cuda:N), got {self.device!r}")
        if not self.bf16:  # the older switch (--no-bf16) means fp32
            if self.precision in ("bf16", "fp16"):
                raise ValueError(f"bf16=False (--no-bf16) contradicts precision "
                                 f"{self.precision!r}")
            self.precision = "fp32"
        self.input_hw = tuple(int(v) for v in self.input_hw)  # type: ignore[assignment]
        if self.crop is not None:
            self.crop = tuple(int(v) for v in self.crop)  # type: ignore[assignment]
            if self.crop[0] > self.input_hw[0] or self.crop[1] > self.input_hw[1]:
                raise ValueError(f"crop {self.crop} larger than input {self.input_hw}")
        self.spec()               # the architecture options (widen checks the width)
        if self.fresh_heads and not self.init:
            raise ValueError("fresh_heads needs init (the weights whose backbone is kept)")
        self.augment_spec(True)   # AugmentSpec checks the augmentation options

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
        return widen(spec_for(self.model, isb=self.isb, mc=self.mc, ra=self.ra,
                              stages=self.stages), self.width)

    def target_spec(self) -> TargetSpec:
        return TargetSpec(kind=self.target_kind, radius=self.radius, sigma=self.sigma,
                          paf_width=self.paf_width)

    def augment_spec(self, train: bool = True) -> AugmentSpec:
        if train:
            return AugmentSpec(input_hw=self.input_hw, crop=self.crop, enabled=self.augment,
                               photometric=self.photometric, plate_mix=self.plate_mix,
                               hue_spin=self.hue_spin, squash_prob=self.squash,
                               shrink_prob=self.shrink, enlarge_prob=self.enlarge)
        return AugmentSpec(input_hw=self.input_hw, crop=None, enabled=False)


# ---------------------------------------------------------------------- devices and precision
@dataclass(frozen=True)
class Precision:
    """How a run computes: device, autocast dtype ("bf16", "fp16" or "fp32" = no autocast),
    memory format, and why that was chosen (logged and kept in the checkpoint)."""

    device: str
    autocast: str
    channels_last: bool
    reason: str

    @property
    def device_type(self) -> str:
        return torch.device(self.device).type

    @property
    def grad_scaler(self) -> bool:
        """fp16 needs loss scaling; bf16 has fp32's range and does not."""
        return self.autocast == "fp16"

    @property
    def dtype(self) -> torch.dtype | None:
        """The autocast dtype (None: fp32, no autocast)."""
        return {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}[self.autocast]

    def context(self):
        if self.dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(self.device_type, dtype=self.dtype)

    def label(self) -> str:
        mode = "fp32" if self.autocast == "fp32" else f"{self.autocast} autocast"
        return f"{mode}{' + channels_last' if self.channels_last else ''} on {self.device}"

    def to_dict(self) -> dict:
        return asdict(self)


def cpu_has_amx(cpuinfo: str | None = None) -> tuple[bool | None, str]:
    """Whether the CPU has AMX for bf16, and how that was found.

    Reads the ``flags`` line of ``cpuinfo`` (default: /proc/cpuinfo) for ``amx_bf16``; without
    one, asks torch (``torch.cpu._is_amx_tile_supported``, where this torch has it). Returns
    (None, why) when neither tells.
    """
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            cpuinfo = ""
    for line in cpuinfo.splitlines():
        if line.lower().startswith("flags") and ":" in line:
            return "amx_bf16" in line.split(":", 1)[1].split(), "amx_bf16 in /proc/cpuinfo flags"
    probe = getattr(getattr(torch, "cpu", None), "_is_amx_tile_supported", None)
    if probe is not None:
        try:
            return bool(probe()), "torch.cpu._is_amx_tile_supported()"
        except Exception:  # noqa: BLE001 - a private probe; any failure means "unknown"
            pass
    return None, "no /proc/cpuinfo flags and no torch AMX probe"


def cpu_name() -> str:
    """The CPU's model name (for the record)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name") and ":" in line:
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def resolve_device(name: str) -> str:
    """"auto" -> "cuda" when torch sees a GPU, else "cpu"; "cuda" without a GPU raises."""
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} asked for, but torch sees no CUDA device "
                         f"(torch {torch.__version__}, built for CUDA: {torch.version.cuda})")
    if name not in ("cpu", "cuda") and not name.startswith("cuda:"):
        raise ValueError(f"device must be cpu, cuda, cuda:N or auto, got {name!r}")
    return name


def choose_precision(request: str, device: str, channels_last: bool = True,
                     amx: tuple[bool | None, str] | None = None,
                     cuda_bf16: bool | None = None) -> Precision:
    """The autocast dtype for ``request`` (auto | bf16 | fp16 | fp32) on ``device``.

    CPU, auto: bf16 where the CPU has AMX (``amx``, default :func:`cpu_has_amx`; bf16 autocast
    trained 1.6x faster than fp32 there), else fp32 (without AMX bf16 ran 1.7x slower than
    fp32 + channels_last: DESIGN.md). fp16 is refused on the CPU. CUDA, auto: bf16 where the
    GPU supports it (``cuda_bf16``, default ``torch.cuda.is_bf16_supported()``), else fp16
    (with a GradScaler).
    """
    if request not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {request!r}")
    kind = torch.device(device).type
    if kind == "cpu":
        if request == "fp16":
            raise ValueError("fp16 autocast is for CUDA devices; on the CPU use bf16 or fp32")
        has, how = amx if amx is not None else cpu_has_amx()
        cpu = f"CPU {cpu_name()!r}"
        if request == "auto":
            if has:
                return Precision(device, "bf16", channels_last,
                                 f"auto: the {cpu} has AMX ({how}); bf16 autocast trained "
                                 f"1.6x faster than fp32 on such a CPU")
            why = "has no AMX" if has is False else "may lack AMX (unknown)"
            return Precision(device, "fp32", channels_last,
                             f"auto: the {cpu} {why} ({how}); there bf16 autocast ran 1.7x "
                             f"slower than fp32 + channels_last")
        note = ""
        if request == "bf16" and has is False:
            note = "; this CPU has no AMX, where bf16 ran 1.7x slower than fp32"
        return Precision(device, request, channels_last,
                         f"asked for ({request}) on the {cpu}{note}")
    if kind != "cuda":
        raise ValueError(f"device type {kind!r} is not supported (cpu or cuda)")
    if cuda_bf16 is None:
        cuda_bf16 = bool(torch.cuda.is_bf16_supported())
    gpu = "the GPU"
    if torch.cuda.is_available():
        gpu = f"GPU {torch.cuda.get_device_name(torch.device(device))!r}"
    if request == "auto":
        if cuda_bf16:
            return Precision(device, "bf16", channels_last,
                             f"auto: {gpu} supports bf16 (no loss scaling needed)")
        return Precision(device, "fp16", channels_last,
                         f"auto: {gpu} has no bf16; fp16 autocast with a GradScaler")
    if request == "bf16" and not cuda_bf16:
        raise ValueError(f"{gpu} does not support bf16: use --precision fp16 or auto")
    return Precision(device, request, channels_last, f"asked for ({request}) on {gpu}"
                     + ("; fp16 with a GradScaler" if request == "fp16" else ""))


def _to_cpu(obj):
    """A copy of a (nested) state dict with every tensor on the CPU."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: _to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_to_cpu(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_to_cpu(v) for v in obj)
    return obj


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
def validate(model: UGVKPNet, ds: KeypointDataset, limit: int, precision: Precision | bool,
             channels_last: bool = True, batch: int = 4) -> dict[str, float]:
    """Whole-frame validation: loss (all pixels), corner errors of labelled visible corners.

    ``precision``: a :class:`Precision`, or a bool (bf16 autocast on the CPU, or fp32); the
    batches go to the model's device."""
    if not isinstance(precision, Precision):
        precision = Precision("cpu", "bf16" if precision else "fp32", channels_last, "")
    dev = next(model.parameters()).device
    model.eval()
    n = min(limit, len(ds))
    losses, hms, pafs, errs = [], [], [], []
    n_gt = n_hit = false_peaks = 0
    for start in range(0, n, batch):
        items = [ds.load(i) for i in range(start, min(start + batch, n))]
        x = torch.from_numpy(np.stack([it[0] for it in items])).to(dev)
        hm_t = torch.from_numpy(np.stack([it[1] for it in items])).to(dev)
        paf_t = torch.from_numpy(np.stack([it[2] for it in items])).to(dev)
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        with precision.context():
            outs = model(x)
        outs = [(h.float(), p.float()) for h, p in outs]
        loss, parts = kpnet_loss(outs, hm_t, paf_t, 1.0)
        losses.append(float(loss))
        hms.append(parts["hm"])
        pafs.append(parts["paf"])
        pred_hm = outs[-1][0].cpu().numpy()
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
        self.dist_env = DistEnv.from_env() if cfg.ddp else None
        if cfg.ddp and self.dist_env is None:
            raise ValueError("ddp needs the torchrun environment (RANK, WORLD_SIZE, LOCAL_RANK):"
                             " launch with torchrun --nproc_per_node N ...")
        device = resolve_device(cfg.device)
        if self.dist_env is not None and device == "cuda":
            device = f"cuda:{self.dist_env.local_rank}"
        if device.startswith("cuda:"):
            torch.cuda.set_device(torch.device(device))
        self.device = torch.device(device)
        self.prec = choose_precision(cfg.precision, device, cfg.channels_last)
        if self.dist_env is not None:
            init_process_group(self.dist_env, device)
        self.sync = Sync(self.dist_env, self.device)
        if cfg.batch % self.sync.world_size:
            raise ValueError(f"batch {cfg.batch} (the global batch) is not a multiple of the "
                             f"{self.sync.world_size} processes")
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.out = Path(cfg.out)
        if self.sync.is_main:
            self.out.mkdir(parents=True, exist_ok=True)
        if train_samples is None:
            files = cfg.data if isinstance(cfg.data, tuple) else (cfg.data,)
            train_samples = [s for f in files
                             for s in samples_from_coco(f, images_root=cfg.images)]
        if val_samples is None and cfg.val:
            files = cfg.val if isinstance(cfg.val, tuple) else (cfg.val,)
            val_samples = interleave([samples_from_coco(f, images_root=cfg.images)
                                      for f in files])
        self.train_ds = KeypointDataset(train_samples, cfg.augment_spec(True), cfg.target_spec(),
                                        cfg.seed)
        self.val_ds = KeypointDataset(val_samples, cfg.augment_spec(False), cfg.target_spec(),
                                      cfg.seed) if val_samples else None
        self.spec = cfg.spec()
        self.model = UGVKPNet(self.spec).to(self.device)
        if cfg.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        #: layers whose kernels compute wrongly in this precision here (kernels.py), routed
        #: through the contiguous format
        self.routed_convs = guard_convolutions(
            self.model, cfg.crop or cfg.input_hw, self.prec.dtype, cfg.channels_last,
            agree=lambda wrong: not self.sync.all_true(not wrong))
        self.net: torch.nn.Module = self.model
        if self.sync.active:
            from torch.nn.parallel import DistributedDataParallel

            ids = [self.device.index] if self.device.type == "cuda" else None
            self.net = DistributedDataParallel(self.model, device_ids=ids)
        self.scaler = torch.amp.GradScaler("cuda") if self.prec.grad_scaler else None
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
        self.skipped_steps = 0  # non-finite steps skipped by this process (see _guarded_update)
        self.skipped_in_a_row = 0
        self.epoch_loss: list[float] = []
        self.epoch_parts: list[tuple[float, float]] = []
        self.segments: list[dict] = []
        if resume and cfg.init:
            raise ValueError("give either resume (continue a run) or init (start from weights)")
        if resume:
            self._load(resume)
        elif cfg.init:
            self._init_weights(cfg.init)
        self.segments.append(self._segment(resume))
        if self.sync.is_main:
            log.info("precision: %s (%s)%s", self.prec.label(), self.prec.reason,
                     f"; {self.sync.world_size} processes (DDP, {self.sync.world_size} x batch "
                     f"{cfg.batch // self.sync.world_size})" if self.sync.active else "")

    def _segment(self, resume: str | None) -> dict:
        """The record of this start (or resume): where it began, on what, how it computes."""
        cfg = self.cfg
        files = cfg.data if isinstance(cfg.data, tuple) else (cfg.data,)
        name = cpu_name()
        if self.device.type == "cuda":
            name = torch.cuda.get_device_name(self.device)
        return {"from_epoch": self.epoch, "from_batch": self.next_batch, "from_step": self.step,
                "from_elapsed_min": round(self.elapsed / 60, 2),
                "precision": self.prec.autocast, "channels_last": self.prec.channels_last,
                "device": str(self.device), "device_name": name,
                "world_size": self.sync.world_size, "reason": self.prec.reason,
                "data": list(files), "val": _as_list(cfg.val), "time_limit_min": cfg.time_limit_min,
                "resumed_from": resume, "init": cfg.init,
                "routed_convolutions": [r.name for r in self.routed_convs],
                "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}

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
        """The checkpoint: CPU tensors only (it resumes on a CPU or a CUDA machine alike)."""
        return {"model": _to_cpu(self.model.state_dict()),
                "optimizer": _to_cpu(self.opt.state_dict()),
                "plateau": self.plateau.state_dict(), "spec": self.spec.to_dict(),
                "config": asdict(self.cfg), "target": asdict(self.cfg.target_spec()),
                "epoch": self.epoch, "next_batch": self.next_batch, "step": self.step,
                "elapsed_s": self.elapsed, "history": self.history, "best": self.best,
                "epoch_loss": self.epoch_loss, "epoch_parts": self.epoch_parts,
                "torch_rng": torch.get_rng_state(), "precision": self.prec.to_dict(),
                "segments": self.segments,
                "scaler": self.scaler.state_dict() if self.scaler is not None else None}

    def save(self, name: str = "last.pt") -> Path:
        """Write ``out/name`` atomically (rank 0 only; other ranks return the path)."""
        path = self.out / name
        if not self.sync.is_main:
            return path
        tmp = path.with_suffix(".tmp")
        torch.save(self._state(), tmp)
        tmp.replace(path)
        return path

    def _load(self, path: str) -> None:
        """Continue the run of checkpoint ``path`` (map_location="cpu": a checkpoint of a CUDA
        run resumes on the CPU, and a CPU one on CUDA, the tensors moving to this device)."""
        ck = torch.load(path, map_location="cpu", weights_only=False)
        if KPNetSpec.from_dict(ck["spec"]) != self.spec:
            raise ValueError(f"checkpoint {path} has another architecture than this config")
        old = ck.get("config", {})
        if old.get("optimizer", self.cfg.optimizer) != self.cfg.optimizer:
            raise ValueError(f"checkpoint {path} was trained with {old['optimizer']}, not "
                             f"{self.cfg.optimizer}: start a new run with init instead")
        if ck["next_batch"] and old.get("batch", self.cfg.batch) != self.cfg.batch:
            raise ValueError(f"checkpoint {path} stopped mid-epoch with batch {old['batch']}; "
                             f"resume with that batch, not {self.cfg.batch}")
        self.model.load_state_dict(ck["model"])
        self.opt.load_state_dict(ck["optimizer"])
        self.plateau.load_state_dict(ck["plateau"])
        if self.scaler is not None and ck.get("scaler"):
            self.scaler.load_state_dict(ck["scaler"])
        self.epoch, self.next_batch, self.step = ck["epoch"], ck["next_batch"], ck["step"]
        self.elapsed, self.history, self.best = ck["elapsed_s"], ck["history"], ck["best"]
        self.epoch_loss = list(ck.get("epoch_loss", []))
        self.epoch_parts = [tuple(p) for p in ck.get("epoch_parts", [])]
        self.segments = [dict(seg) for seg in ck.get("segments") or [_legacy_segment(ck)]]
        torch.set_rng_state(ck["torch_rng"])
        if not self.sync.is_main:
            return
        log.info("resumed %s at epoch %d batch %d (%.1f min trained)", path, self.epoch,
                 self.next_batch, self.elapsed / 60)
        new_fields = sorted(set(asdict(self.cfg)) - set(old) - set(MACHINE_FIELDS)
                            - set(RESUME_FIELDS))
        if new_fields:
            log.info("recipe fields the checkpoint's code did not have, as given: %s",
                     ", ".join(f"{k} {getattr(self.cfg, k)!r}" for k in new_fields))
        changed = recipe_changes(old, asdict(self.cfg))
        if changed:
            log.warning("resuming with a recipe other than the checkpoint's: %s (the CLI's "
                        "--resume and config_for_resume keep the checkpoint's unless given)",
                        ", ".join(f"{k} {a!r} -> {b!r}" for k, (a, b) in changed.items()))
        old_data = old.get("data")
        old_data = list(old_data) if isinstance(old_data, (list, tuple)) else [old_data]
        new_data = list(self.cfg.data) if isinstance(self.cfg.data, tuple) else [self.cfg.data]
        if old_data != new_data or _as_list(old.get("val")) != _as_list(self.cfg.val):
            log.info("resume reads other files: data %s (was %s), val %s (was %s)", new_data,
                     old_data, self.cfg.val, old.get("val"))
        if self.cfg.time_limit_min:
            left = self.cfg.time_limit_min - self.elapsed / 60
            log.info("time limit %.1f min for the whole run: %.1f min left",
                     self.cfg.time_limit_min, left)
            if left <= 0:
                log.warning("the time limit is already reached: give a larger time_limit_min "
                            "(--time-limit-min is the total, the %.1f trained minutes included)",
                            self.elapsed / 60)
        if self.epoch >= self.cfg.epochs:
            log.warning("the checkpoint is at epoch %d of epochs=%d: nothing to train (give more"
                        " --epochs)", self.epoch, self.cfg.epochs)

    def _init_weights(self, path: str) -> None:
        """Start from the model weights of checkpoint ``path`` (a fine-tune): the optimizer,
        the schedule, the epoch count and the log start afresh."""
        ck = torch.load(path, map_location="cpu", weights_only=False)
        if KPNetSpec.from_dict(ck["spec"]) != self.spec:
            raise ValueError(f"checkpoint {path} has another architecture than this config")
        state = ck["model"]
        if self.cfg.fresh_heads:
            state = {k: v for k, v in state.items()
                     if k.split(".", 1)[0] not in PREDICTION_MODULES}
            missing, unexpected = self.model.load_state_dict(state, strict=False)
            if unexpected or any(k.split(".", 1)[0] not in PREDICTION_MODULES for k in missing):
                raise ValueError(f"checkpoint {path}: backbone keys do not match this model")
        else:
            self.model.load_state_dict(state)
        if self.sync.is_main:
            log.info("initialised from the weights of %s (%.1f min trained there)%s", path,
                     ck.get("elapsed_s", 0.0) / 60,
                     ", its prediction stages re-initialised" if self.cfg.fresh_heads else "")

    def _write_log(self) -> None:
        with open(self.out / "log.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS, extrasaction="ignore")
            w.writeheader()
            for row in self.history:
                w.writerow(row)
        (self.out / "log.json").write_text(json.dumps(
            {"config": asdict(self.cfg), "spec": self.spec.to_dict(),
             "precision": self.prec.to_dict(), "segments": self.segments,
             "routed_convolutions": [r.to_dict() for r in self.routed_convs],
             "epochs": self.history}, indent=1))

    # ------------------------------------------------------------------ loop
    def run(self, progress: bool = True) -> dict:
        from tqdm import tqdm

        cfg = self.cfg
        sync = self.sync
        limit_s = cfg.time_limit_min * 60 if cfg.time_limit_min else math.inf
        t_start = time.monotonic() - self.elapsed
        stop = self.elapsed > limit_s
        cuda = self.device.type == "cuda"
        while self.epoch < cfg.epochs and not stop:
            self.train_ds.set_epoch(self.epoch)
            idx = self.epoch_indices(self.epoch)[self.next_batch * cfg.batch:
                                                 self.steps_per_epoch * cfg.batch]
            if sync.active:  # this rank's slice of every global batch
                idx = shard_steps(idx, cfg.batch, sync.rank, sync.world_size)
            loader = DataLoader(torch.utils.data.Subset(self.train_ds, idx.tolist()),
                                batch_size=cfg.batch // sync.world_size, shuffle=False,
                                num_workers=cfg.workers, drop_last=True, pin_memory=cuda)
            bg = background_fraction(self.epoch, cfg.bg_start, cfg.bg_step)
            gen = torch.Generator(device=self.device).manual_seed(
                cfg.seed * 1000003 + self.epoch * 7877 + self.next_batch + 7919 * sync.rank)
            bar = tqdm(loader, desc=f"epoch {self.epoch + 1}/{cfg.epochs}",
                       disable=not (progress and sync.is_main), initial=self.next_batch,
                       total=self.steps_per_epoch, dynamic_ncols=True)
            self.net.train()
            for x, hm_t, paf_t in bar:
                for g in self.opt.param_groups:
                    g["lr"] = self.lr_at(self.step)
                x = x.to(self.device, non_blocking=cuda)
                hm_t = hm_t.to(self.device, non_blocking=cuda)
                paf_t = paf_t.to(self.device, non_blocking=cuda)
                if cfg.channels_last:
                    x = x.contiguous(memory_format=torch.channels_last)
                buffers = [b.detach().clone() for b in self.model.buffers()]
                with self.prec.context():
                    outs = self.net(x)
                loss, parts = kpnet_loss(outs, hm_t, paf_t, bg, w_paf=cfg.w_paf, generator=gen)
                self.opt.zero_grad(set_to_none=True)
                taken = self._guarded_update(loss, buffers)
                self.step += 1
                self.next_batch += 1
                if not taken:
                    continue
                # losses averaged over the ranks; the clock is rank 0's (one schedule for all)
                l_all, hm_all, paf_all, self.elapsed = sync.step_stats(
                    float(loss.detach()), parts["hm"], parts["paf"], time.monotonic() - t_start)
                self.epoch_loss.append(l_all)
                self.epoch_parts.append((hm_all, paf_all))
                bar.set_postfix(loss=f"{l_all:.4f}", hm=f"{hm_all:.4f}", paf=f"{paf_all:.4f}")
                if self.elapsed > limit_s:
                    stop = True
                    break
            bar.close()
            if stop and self.next_batch < self.steps_per_epoch and sync.is_main:
                log.info("time limit reached in epoch %d at batch %d: closing the epoch early",
                         self.epoch + 1, self.next_batch)
            self._end_epoch(bg)
        self.elapsed = sync.broadcast_float(time.monotonic() - t_start)
        self.save()
        sync.barrier()
        return self.history[-1] if self.history else {}

    def _guarded_update(self, loss: torch.Tensor, buffers: list[torch.Tensor]) -> bool:
        """Backward and optimizer step unless the loss or the gradient norm is not finite.

        A skipped step leaves the weights as they were and restores the BatchNorm statistics
        that its forward pass changed (``buffers``, taken before it); all ranks decide alike.
        More than :data:`MAX_SKIPPED_IN_A_ROW` skips in a row stop the run. Returns whether
        the step was taken.
        """
        finite = self.sync.all_true(bool(torch.isfinite(loss.detach())))
        grad_norm = float("nan")
        if finite:
            if self.scaler is not None:  # fp16: scaled backward, unscale before clipping
                self.scaler.scale(loss).backward()
                self.scaler.unscale_(self.opt)
            else:
                loss.backward()
            grad_norm = float(torch.nn.utils.clip_grad_norm_(self.model.parameters(), 5.0))
            # DDP averaged the gradients: every rank sees the same norm
            finite = math.isfinite(grad_norm) or self.scaler is not None
        if finite:
            if self.scaler is not None:
                self.scaler.step(self.opt)  # skips the step itself on inf gradients
                self.scaler.update()
            else:
                self.opt.step()
            self.skipped_in_a_row = 0
            return True
        self.opt.zero_grad(set_to_none=True)
        with torch.no_grad():
            for b, saved in zip(self.model.buffers(), buffers, strict=True):
                b.copy_(saved)
        self.skipped_steps += 1
        self.skipped_in_a_row += 1
        if self.sync.is_main:
            log.warning("step %d skipped: loss %s, gradient norm %s (not finite; %d in a row, "
                        "%d this run)", self.step, f"{float(loss.detach()):.4g}",
                        f"{grad_norm:.4g}", self.skipped_in_a_row, self.skipped_steps)
        if self.skipped_in_a_row > MAX_SKIPPED_IN_A_ROW:
            raise FloatingPointError(
                f"{self.skipped_in_a_row} steps in a row with a non-finite loss or gradient "
                f"(last at step {self.step}): the run diverged; resume from the last checkpoint "
                f"with a lower --lr or --precision fp32")
        return False

    def _end_epoch(self, bg: float) -> None:
        sync = self.sync
        sync.sync_buffers(self.model)
        diverged = sync.max_divergence(self.model)
        if diverged != 0.0:
            raise RuntimeError(f"DDP ranks hold different weights after epoch {self.epoch + 1} "
                               f"(max difference {diverged:.3g})")
        row: dict = {"epoch": self.epoch + 1, "steps": self.step,
                     "samples_seen": self.step * self.cfg.batch,
                     "lr": self.opt.param_groups[0]["lr"], "bg_fraction": bg,
                     "train_loss": float(np.mean(self.epoch_loss)) if self.epoch_loss else None}
        key = row["train_loss"]  # the same on every rank (step_stats averages over the ranks)
        if self.val_ds is not None:  # rank 0 validates and tells the others its loss
            if sync.is_main:
                row.update(validate(self.model, self.val_ds, self.cfg.val_limit, self.prec,
                                    self.cfg.channels_last))
            key = sync.broadcast_float(row.get("val_loss"))
        if self.cfg.optimizer == "sgd" and key is not None:
            self.plateau.step(key)
        row["elapsed_min"] = round(self.elapsed / 60, 2)
        if self.epoch_parts:
            row["train_hm"] = float(np.mean([p[0] for p in self.epoch_parts]))
            row["train_paf"] = float(np.mean([p[1] for p in self.epoch_parts]))
        row.update(precision=self.prec.autocast, device=self.device.type,
                   world_size=sync.world_size, skipped_steps=self.skipped_steps)
        self.history.append(row)
        self.epoch += 1
        self.next_batch = 0
        self.epoch_loss = []
        self.epoch_parts = []
        if sync.is_main:
            self._write_log()
        self.save()
        if key is not None and key < self.best:
            self.best = key
            self.save("best.pt")
        if sync.is_main:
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


def _as_list(files: str | tuple[str, ...] | list[str] | None) -> list[str] | str | None:
    """A tuple or list of file names as a list (JSON-ready); a single name or None as is."""
    return list(files) if isinstance(files, (list, tuple)) else files


def interleave(groups: list[list]) -> list:
    """The items of several lists taken in turn (a0, b0, c0, a1, b1, ...; a list that runs out
    drops out), so that the first ``val_limit`` validation frames draw on every file."""
    out = []
    for i in range(max((len(g) for g in groups), default=0)):
        out.extend(g[i] for g in groups if i < len(g))
    return out


def _legacy_segment(ck: dict) -> dict:
    """The segment record of a checkpoint written before segments were kept (inferred)."""
    cfg = ck.get("config", {})
    data = cfg.get("data")
    return {"from_epoch": 0, "from_batch": 0, "from_step": 0, "from_elapsed_min": 0.0,
            "precision": "bf16" if cfg.get("bf16", True) else "fp32",
            "channels_last": cfg.get("channels_last", True), "device": "cpu",
            "device_name": None, "world_size": 1,
            "reason": "not recorded (a checkpoint of older code): inferred from its bf16 switch",
            "data": list(data) if isinstance(data, (list, tuple)) else [data],
            "val": cfg.get("val"), "time_limit_min": cfg.get("time_limit_min"),
            "resumed_from": None, "init": cfg.get("init"), "started_utc": None}


def checkpoint_precision(ck: dict) -> dict:
    """How a checkpoint's run computed: {"precision", "device", "world_size", "reason",
    "history": [{"from_epoch", "precision", "device", "world_size"}, ...]} (the last start or
    resume first; inferred from the bf16 switch for checkpoints of older code)."""
    segs = ck.get("segments") or [_legacy_segment(ck)]
    last = segs[-1]
    return {"precision": last["precision"], "device": last["device"],
            "world_size": last["world_size"], "reason": last["reason"],
            "history": [{k: seg.get(k) for k in ("from_epoch", "precision", "device",
                                                 "world_size")} for seg in segs]}


#: fields a resume is expected to change: the files, the budget, where it writes
RESUME_FIELDS = ("data", "val", "out", "epochs", "time_limit_min", "init", "fresh_heads",
                 "images")


def recipe_changes(old: dict, new: dict) -> dict[str, tuple]:
    """{field: (old, new)} of the recipe fields that differ between two configs (neither the
    machine's fields nor :data:`RESUME_FIELDS`; fields one of them lacks are skipped)."""
    skip = set(MACHINE_FIELDS) | set(RESUME_FIELDS)
    out = {}
    for k in sorted((set(old) & set(new)) - skip):
        a, b = old[k], new[k]
        if isinstance(a, list):
            a = tuple(a)
        if isinstance(b, list):
            b = tuple(b)
        if a != b:
            out[k] = (a, b)
    return out


def checkpoint_config(path: str | Path) -> dict:
    """The TrainConfig fields saved in checkpoint ``path`` (as a dict)."""
    ck = torch.load(str(path), map_location="cpu", weights_only=False)
    if "config" not in ck:
        raise ValueError(f"{path} is not a training checkpoint (no 'config')")
    return dict(ck["config"])


def config_for_resume(path: str | Path, given: TrainConfig,
                      replace: set[str] | frozenset[str] = frozenset()) -> TrainConfig:
    """The config that resumes checkpoint ``path``: the checkpoint's own, except

    - the fields named in ``replace`` (the options given on the command line: other --data,
      --val, --epochs, --time-limit-min, --lr, ...) and the :data:`MACHINE_FIELDS` (device,
      precision, threads, ...), which come from ``given``;
    - fields the checkpoint's code did not have, which come from ``given``;
    - ``out``: ``given.out`` when replaced, else the checkpoint's folder;
    - ``init`` and ``fresh_heads``: dropped (a resume continues the run; the run's init stays
      in its segments).
    """
    known = {f.name for f in fields(TrainConfig)}
    unknown = set(replace) - known
    if unknown:
        raise ValueError(f"not TrainConfig fields: {sorted(unknown)}")
    old = {k: v for k, v in checkpoint_config(path).items() if k in known}
    merged = asdict(given)
    for k, v in old.items():
        if k not in replace and k not in MACHINE_FIELDS:
            merged[k] = v
    if "out" not in replace:
        merged["out"] = str(Path(path).parent)
    merged["init"] = None
    merged["fresh_heads"] = False
    return TrainConfig(**merged)


#: fields a fine-tune (``init``) starts afresh, from the config given: the files, the budget,
#: the optimizer and its schedule, the seed. The rest of the recipe (architecture, input and
#: crop sizes, targets, background sampling, augmentation) is the checkpoint's unless replaced.
FRESH_FIELDS = RESUME_FIELDS + ("epoch_size", "batch", "optimizer", "lr", "weight_decay",
                                "momentum", "warmup_steps", "plateau_patience", "seed",
                                "val_limit", "schedule")
#: the architecture fields: the checkpoint's weights load only into the same network
ARCHITECTURE_FIELDS = ("model", "isb", "mc", "ra", "stages", "width")


def _architecture_of(spec: KPNetSpec) -> dict:
    """The TrainConfig architecture fields that build ``spec`` (for a checkpoint that has
    weights and a spec but no training config, such as one converted from ONNX): the width is
    the stem's ratio when that rebuilds every width, else the first factor on a 0.01 grid that
    does (widths are rounded to even counts, so a ratio of rounded widths may not)."""
    base = spec_for(spec.variant, isb=spec.isb, mc=spec.mc, ra=spec.ra, stages=spec.stages)
    ratio = spec.stem_c / base.stem_c
    width = next((f for f in (ratio, *np.arange(0.05, 8.0, 0.01).round(2).tolist())
                  if widen(base, f) == spec), ratio)
    return {"model": spec.variant, "isb": spec.isb, "mc": spec.mc, "ra": spec.ra,
            "stages": spec.stages, "width": width}


def _load_init_checkpoint(path: str | Path) -> tuple[dict, KPNetSpec]:
    """(checkpoint dict, its network's spec); FileNotFoundError for a missing file,
    ValueError for a file that is not a UGV-KPNet training or weights checkpoint."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"checkpoint {path} not found")
    try:
        ck = torch.load(str(path), map_location="cpu", weights_only=False)
    except Exception as exc:   # a pickle error, a zip error, a text file: not ours
        raise ValueError(f"{path} is not a PyTorch checkpoint ({type(exc).__name__}); an "
                         f"ONNX model becomes one with `python -m recovery.kpnet.from_onnx`"
                         ) from None
    if not isinstance(ck, dict) or "spec" not in ck or "model" not in ck:
        raise ValueError(f"{path} is not a UGV-KPNet checkpoint (no 'spec'/'model')")
    return ck, KPNetSpec.from_dict(ck["spec"])


#: fresh fields whose default a fine-tune's log names when it differs from the checkpoint's
#: (the files, the output folder and the seed are expected to differ)
_FRESH_BUDGET_FIELDS = tuple(k for k in FRESH_FIELDS
                             if k not in ("data", "val", "out", "init", "fresh_heads", "images",
                                          "seed"))


def _fresh_defaults_unlike(old: dict, new: dict, given: set[str]) -> dict[str, tuple]:
    """{field: (checkpoint's, default)} of the budget and schedule fields a fine-tune takes
    from the defaults because they were not given, where the checkpoint had another value
    (e.g. the epoch size or the time limit of a long run restarted from its weights)."""
    return {k: (old[k], new[k]) for k in _FRESH_BUDGET_FIELDS
            if k in old and k in new and k not in given and old[k] != new[k]}


def config_for_init(path: str | Path, given: TrainConfig,
                    replace: set[str] | frozenset[str] = frozenset()) -> TrainConfig:
    """The config of a fine-tune from checkpoint ``path``: the checkpoint's recipe (its
    architecture, input and crop sizes, targets, background sampling and augmentation; only
    the architecture when it has no training config), except

    - the :data:`FRESH_FIELDS` (files, budget, optimizer, schedule, seed) and the
      :data:`MACHINE_FIELDS`, which come from ``given``;
    - the fields named in ``replace`` (the options given on the command line), from
      ``given``; architecture fields given must build the checkpoint's network (ValueError
      naming those that do not: the weights would not load);
    - ``init``: ``path``.

    Logs the recipe fields that differ from the checkpoint's, and the budget and schedule
    fields not given whose defaults differ from the checkpoint's. ValueError for a file that is
    not a UGV-KPNet checkpoint; FileNotFoundError for a missing one.
    """
    known = {f.name for f in fields(TrainConfig)}
    unknown = set(replace) - known
    if unknown:
        raise ValueError(f"not TrainConfig fields: {sorted(unknown)}")
    ck, spec = _load_init_checkpoint(path)
    old = {k: v for k, v in dict(ck.get("config") or {}).items() if k in known}
    for k, v in _architecture_of(spec).items():   # a config's own values where it has them
        old.setdefault(k, v)
    merged = asdict(given)
    keep = set(FRESH_FIELDS) | set(MACHINE_FIELDS) | set(replace)
    for k, v in old.items():
        if k not in keep:
            merged[k] = v
    merged["init"] = str(path)
    cfg = TrainConfig(**merged)
    if cfg.spec() != spec:
        named = [k for k in ARCHITECTURE_FIELDS if k in replace and merged[k] != old[k]]
        given_txt = ", ".join(f"{k} = {merged[k]!r} (the checkpoint's: {old[k]!r})"
                              for k in named)
        raise ValueError(f"checkpoint {path} holds another network than "
                         f"{given_txt or 'its recorded architecture fields'} build: its weights "
                         f"cannot load" + ("; leave these options out (the checkpoint's are "
                                           "taken)" if named else ""))
    changed = {k: ab for k, ab in recipe_changes(old, asdict(cfg)).items()
               if k not in FRESH_FIELDS}
    defaulted = _fresh_defaults_unlike(old, asdict(cfg), set(replace))
    if defaulted:
        log.info("fine-tune from %s: the budget and schedule start afresh; not given, so "
                 "the defaults (the checkpoint's in brackets): %s", path,
                 ", ".join(f"{k} {b!r} ({a!r})" for k, (a, b) in defaulted.items()))
    if changed:
        log.info("fine-tune from %s with its recipe, changed by what was given: %s", path,
                 ", ".join(f"{k} {a!r} -> {b!r}" for k, (a, b) in changed.items()))
    else:
        log.info("fine-tune from %s with its recipe (architecture, sizes, targets, "
                 "augmentation)", path)
    return cfg
