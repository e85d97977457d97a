"""UGV-KPNet and UGV-KPNet* (PyTorch): multi-resolution shuffle backbone + refinement heads.

Layout (input N x 3 x H x W, RGB normalised as in the ONNX contract):

- input module: 3x3/2 conv (``stem_c`` channels) + 3x3/2 max-pool -> stride 4;
- 4 stages of multi-resolution subnetworks; the first unit of stage 1 is strided, so the top
  branch runs at stride 8 (45 x 80 for 360 x 640). Stage ``s`` has ``len(stage_widths[s])``
  branches, each half the resolution of the one above; a new branch is made by a strided conv
  from the lowest one (high -> low); at the end of each multi-branch stage the branches exchange
  information: high -> low by strided convs, low -> high by dense upsampling convolution (conv to
  d^2 * C channels, pixel shuffle). UGV-KPNet* has one branch (stride 8) in every stage.
- multi-level connection (``mc``): the top-branch output of every earlier stage, halved in width
  by a 1x1 conv, concatenated with the last stage's;
- prediction module: an initial stage and ``stages - 1`` refinement stages (lightweight
  OpenPose style), each with a heatmap branch (5 channels: k1..k4, background) and a PAF branch
  (8 channels), built of residual adapters (``ra``) or plain blocks. Every stage is supervised.

``forward`` returns the list of ``(heatmaps, pafs)`` of every prediction stage, last one last,
both at stride 8.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import torch
from torch import nn

from recovery.kpnet import NUM_HEATMAPS, NUM_PAFS
from recovery.kpnet.blocks import DUC, Downsample, PlainBlock, ResidualAdapter, ShuffleUnit, conv_bn

VARIANTS = ("full", "star")


@dataclass(frozen=True)
class KPNetSpec:
    """Architecture of one network; ``variant`` is "full" (UGV-KPNet) or "star" (UGV-KPNet*).

    stage_widths: per stage, the channel count of each branch (top = stride 8 first).
    units: shuffle units per stage for branch 0, 1, 2 ... (same for every stage).
    isb: improved shuffle block (no ReLU after the first 1x1); False = vanilla ShuffleNetV2.
    mc: multi-level connection. ra: residual adapters in the prediction branches.
    stages: prediction stages (1 initial + ``stages - 1`` refinement), each supervised.
    head_c: width of the prediction branches; head_blocks: blocks per branch in the initial stage;
    refine_c / refine_blocks: width and trunk depth of a refinement stage.
    """

    variant: str = "full"
    stem_c: int = 24
    stage_widths: tuple[tuple[int, ...], ...] = ((64,), (64, 128), (64, 192, 384),
                                                 (64, 192, 512))
    units: tuple[int, ...] = (4, 3, 2)
    isb: bool = True
    mc: bool = True
    ra: bool = True
    stages: int = 2
    head_c: int = 128
    head_blocks: int = 2
    refine_c: int = 128
    refine_blocks: int = 2

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.stages < 1:
            raise ValueError(f"stages must be >= 1, got {self.stages}")
        if not self.stage_widths:
            raise ValueError("stage_widths is empty")
        prev = 0
        for s, widths in enumerate(self.stage_widths):
            if not widths or len(widths) > len(self.units):
                raise ValueError(f"stage {s}: {len(widths)} branches but units for "
                                 f"{len(self.units)}")
            if len(widths) < prev or len(widths) > prev + 1:
                raise ValueError(f"stage {s}: branches must grow by at most one per stage")
            if any(w % 2 for w in widths):
                raise ValueError(f"stage {s}: branch widths must be even, got {widths}")
            prev = len(widths)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["stage_widths"] = [list(w) for w in self.stage_widths]
        d["units"] = list(self.units)
        return d

    @staticmethod
    def from_dict(d: dict) -> KPNetSpec:
        d = dict(d)
        d["stage_widths"] = tuple(tuple(int(c) for c in w) for w in d["stage_widths"])
        d["units"] = tuple(int(u) for u in d["units"])
        return KPNetSpec(**d)


#: UGV-KPNet (paper: 2.93 M parameters, 2.68 G(MAC) at 360 x 640).
FULL_SPEC = KPNetSpec()
#: UGV-KPNet* (paper: 0.33 M parameters, 1.25 G(MAC) at 360 x 640): one branch per stage.
STAR_SPEC = KPNetSpec(variant="star", stage_widths=((64,), (96,), (128,), (128,)),
                      units=(4,), head_c=96, head_blocks=1, refine_c=96, refine_blocks=1)


def spec_for(variant: str, **overrides) -> KPNetSpec:
    """The default spec of ``variant`` ("full" | "star") with field overrides (None ignored)."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    base = FULL_SPEC if variant == "full" else STAR_SPEC
    return replace(base, **{k: v for k, v in overrides.items() if v is not None})


def widen(spec: KPNetSpec, factor: float) -> KPNetSpec:
    """``spec`` with every channel width (stem, each branch of each stage, the prediction
    stages) multiplied by ``factor`` and rounded to an even count (at least 2); the depth, the
    branches and the outputs stay. ``factor`` 1 returns ``spec`` itself (the paper's widths)."""
    if not (factor > 0 and math.isfinite(factor)):
        raise ValueError(f"width factor must be a positive number, got {factor!r}")
    if factor == 1.0:
        return spec

    def even(c: int) -> int:
        return max(2, 2 * round(c * factor / 2))

    return replace(spec, stem_c=even(spec.stem_c), head_c=even(spec.head_c),
                   refine_c=even(spec.refine_c),
                   stage_widths=tuple(tuple(even(c) for c in w) for w in spec.stage_widths))


#: The prediction stages' modules (state-dict key prefixes): what ``train --fresh-heads``
#: re-initialises when a fine-tune changes the targets; the rest is the backbone.
PREDICTION_MODULES = ("initial", "reduce", "refine")


class _Stage(nn.Module):
    """One multi-resolution stage: entry (new branch), units per branch, exchange."""

    def __init__(self, in_widths: tuple[int, ...], widths: tuple[int, ...],
                 units: tuple[int, ...], isb: bool, first: bool, top_only: bool) -> None:
        super().__init__()
        self.n_in = len(in_widths)
        self.branches = nn.ModuleList()
        for i, w in enumerate(widths):
            if first:
                src_c, stride = in_widths[0], 2
            elif i < self.n_in:
                src_c, stride = in_widths[i], 1
            else:
                src_c, stride = w, 1
            layers = [ShuffleUnit(src_c, w, stride, isb)]
            layers += [ShuffleUnit(w, w, 1, isb) for _ in range(units[i] - 1)]
            self.branches.append(nn.Sequential(*layers))
        self.new_branch: nn.Module | None = None
        if not first and len(widths) > self.n_in:
            self.new_branch = Downsample(in_widths[-1], widths[-1], 1, relu_last=True)
        # exchange: out_j = ReLU(sum_i T_ij(x_i))
        self.n_out = 1 if top_only else len(widths)
        self.fuse = nn.ModuleList()
        for j in range(self.n_out if len(widths) > 1 else 0):
            row = nn.ModuleList()
            for i in range(len(widths)):
                if i == j:
                    row.append(nn.Identity())
                elif i < j:
                    row.append(Downsample(widths[i], widths[j], j - i))
                else:
                    row.append(DUC(widths[i], widths[j], 2 ** (i - j)))
            self.fuse.append(row)
        self.relu = nn.ReLU(inplace=False)

    def forward(self, xs: list[torch.Tensor]) -> list[torch.Tensor]:
        inputs = list(xs)
        if self.new_branch is not None:
            inputs.append(self.new_branch(xs[-1]))
        ys = [branch(x) for branch, x in zip(self.branches, inputs, strict=True)]
        if len(ys) == 1:
            return ys
        out = []
        for j, row in enumerate(self.fuse):
            acc = ys[j]
            for i, t in enumerate(row):
                if i == j:
                    continue
                acc = acc + (t(ys[i], ys[j]) if isinstance(t, DUC) else t(ys[i]))
            out.append(self.relu(acc))
        return out


class _Head(nn.Module):
    """One prediction stage: heatmap and PAF branches on ``in_c`` input channels."""

    def __init__(self, in_c: int, c: int, blocks: int, ra: bool, refine: bool) -> None:
        super().__init__()
        block = ResidualAdapter if ra else PlainBlock
        self.trunk = nn.Sequential(conv_bn(in_c, c, 1),
                                   *[block(c, c, 3, 2 if refine else 1) for _ in range(blocks)]) \
            if refine else nn.Identity()
        branch_in = c if refine else in_c
        self.hm = nn.Sequential(
            *([] if refine else [conv_bn(branch_in, c, 1)]),
            *([] if refine else [block(c, c, 3) for _ in range(blocks)]),
            conv_bn(c, c, 1), nn.Conv2d(c, NUM_HEATMAPS, 1))
        self.paf = nn.Sequential(
            *([] if refine else [conv_bn(branch_in, c, 1)]),
            *([] if refine else [block(c, c, 3) for _ in range(blocks)]),
            conv_bn(c, c, 1), nn.Conv2d(c, NUM_PAFS, 1))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        t = self.trunk(x)
        return self.hm(t), self.paf(t)


class UGVKPNet(nn.Module):
    """The network of ``spec``; ``forward(x)`` -> list of (heatmaps, pafs) per prediction stage."""

    def __init__(self, spec: KPNetSpec) -> None:
        super().__init__()
        self.spec = spec
        self.stem = nn.Sequential(conv_bn(3, spec.stem_c, 3, 2),
                                  nn.MaxPool2d(3, 2, 1))
        self.stages = nn.ModuleList()
        prev: tuple[int, ...] = (spec.stem_c,)
        n = len(spec.stage_widths)
        for s, widths in enumerate(spec.stage_widths):
            self.stages.append(_Stage(prev, widths, spec.units, spec.isb, first=s == 0,
                                      top_only=s == n - 1))
            prev = widths
        self.skips = nn.ModuleList()
        feat_c = spec.stage_widths[-1][0]
        if spec.mc:
            for widths in spec.stage_widths[:-1]:
                self.skips.append(conv_bn(widths[0], widths[0] // 2, 1))
                feat_c += widths[0] // 2
        self.feat_c = feat_c
        self.initial = _Head(feat_c, spec.head_c, spec.head_blocks, spec.ra, refine=False)
        self.reduce = conv_bn(feat_c, spec.refine_c, 1) if spec.stages > 1 else None
        self.refine = nn.ModuleList(
            _Head(spec.refine_c + NUM_HEATMAPS + NUM_PAFS, spec.refine_c, spec.refine_blocks,
                  spec.ra, refine=True) for _ in range(spec.stages - 1))

    def forward(self, x: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        xs = [self.stem(x)]
        tops = []
        for stage in self.stages:
            xs = stage(xs)
            tops.append(xs[0])
        feats = [tops[-1]] + [skip(t) for skip, t in zip(self.skips, tops[:-1], strict=False)]
        feat = torch.cat(feats, dim=1) if len(feats) > 1 else feats[0]
        outs = [self.initial(feat)]
        if self.reduce is not None:
            base = self.reduce(feat)
            for head in self.refine:
                hm, paf = outs[-1]
                outs.append(head(torch.cat((base, hm, paf), dim=1)))
        return outs


class ExportWrapper(nn.Module):
    """The last prediction stage only, as the ONNX contract asks: (heatmaps, pafs)."""

    def __init__(self, net: UGVKPNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net(image)[-1]


def build_model(variant: str = "full", **overrides) -> UGVKPNet:
    """UGV-KPNet (``"full"``) or UGV-KPNet* (``"star"``); overrides e.g. ``isb=False, stages=1``."""
    return UGVKPNet(spec_for(variant, **overrides))
