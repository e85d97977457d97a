"""Building blocks of UGV-KPNet (PyTorch).

All tensors are NCHW feature maps. Channel counts are per block arguments; spatial sizes are
whatever the input has (the network is fully convolutional).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


def conv_bn(in_c: int, out_c: int, k: int = 1, stride: int = 1, groups: int = 1,
            relu: bool = True, dilation: int = 1) -> nn.Sequential:
    """Conv (no bias) + BatchNorm (+ ReLU), 'same' padding for odd ``k``."""
    pad = dilation * (k - 1) // 2
    layers: list[nn.Module] = [
        nn.Conv2d(in_c, out_c, k, stride, pad, dilation=dilation, groups=groups, bias=False),
        nn.BatchNorm2d(out_c)]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def channel_shuffle(x: torch.Tensor, groups: int = 2) -> torch.Tensor:
    """ShuffleNet channel shuffle of an NCHW tensor."""
    n, c, h, w = x.shape
    return x.view(n, groups, c // groups, h, w).transpose(1, 2).reshape(n, c, h, w)


class ShuffleUnit(nn.Module):
    """ShuffleNetV2 unit; ``isb=True`` is the paper's improved shuffle block.

    The improved block drops the ReLU after the first 1x1 conv of the main branch. With
    ``stride == 1`` and ``in_c == out_c`` the input is split in two halves (identity + main
    branch); otherwise (down-sampling or a width change) both halves are computed from the whole
    input (depth-wise conv + 1x1 on the short branch).
    """

    def __init__(self, in_c: int, out_c: int, stride: int = 1, isb: bool = True) -> None:
        super().__init__()
        if out_c % 2:
            raise ValueError(f"ShuffleUnit out_c must be even, got {out_c}")
        if stride not in (1, 2):
            raise ValueError(f"ShuffleUnit stride must be 1 or 2, got {stride}")
        self.split = stride == 1 and in_c == out_c
        half = out_c // 2
        main_in = half if self.split else in_c
        self.main = nn.Sequential(
            conv_bn(main_in, half, 1, relu=not isb),
            conv_bn(half, half, 3, stride, groups=half, relu=False),
            conv_bn(half, half, 1))
        self.short: nn.Module | None = None
        if not self.split:
            self.short = nn.Sequential(
                conv_bn(in_c, in_c, 3, stride, groups=in_c, relu=False),
                conv_bn(in_c, half, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.split:
            a, b = x.chunk(2, dim=1)
            out = torch.cat((a, self.main(b)), dim=1)
        else:
            assert self.short is not None
            out = torch.cat((self.short(x), self.main(x)), dim=1)
        return channel_shuffle(out, 2)


class Downsample(nn.Module):
    """High -> low resolution: ``steps`` strided (x2) depth-wise separable convs."""

    def __init__(self, in_c: int, out_c: int, steps: int, relu_last: bool = False) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = in_c
        for s in range(steps):
            last = s == steps - 1
            nxt = out_c if last else c
            layers += [conv_bn(c, c, 3, 2, groups=c, relu=False),
                       conv_bn(c, nxt, 1, relu=relu_last or not last)]
            c = nxt
        self.body = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


class DUC(nn.Module):
    """Dense upsampling convolution: 1x1 conv to ``d*d*out_c`` channels, BN, pixel shuffle by d.

    ``forward(x, size)`` crops the result to ``size`` = (H, W) of the target branch (odd sizes:
    a stride-2 conv rounds up, so the upsampled map can be one row or column too large).
    """

    def __init__(self, in_c: int, out_c: int, factor: int) -> None:
        super().__init__()
        self.conv = conv_bn(in_c, out_c * factor * factor, 1, relu=False)
        self.shuffle = nn.PixelShuffle(factor)

    def forward(self, x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
        y = self.shuffle(self.conv(x))
        return y[:, :, : ref.shape[2], : ref.shape[3]]


class ResidualAdapter(nn.Module):
    """Prediction-branch block: bottleneck residual block with a parallel 1x1 adapter.

    ``y = ReLU(x + F(x))`` with
    ``F = 1x1 (BN, ReLU) -> [dw kxk + 1x1 adapter] (BN, ReLU) -> 1x1 (BN)``;
    the adapter ``W_a`` runs beside the depth-wise k x k conv on the bottleneck features.
    """

    def __init__(self, c: int, mid: int | None = None, k: int = 3, dilation: int = 1) -> None:
        super().__init__()
        mid = mid or c
        self.reduce = conv_bn(c, mid, 1)
        pad = dilation * (k - 1) // 2
        self.spatial = nn.Conv2d(mid, mid, k, 1, pad, dilation=dilation, groups=mid, bias=False)
        self.adapter = nn.Conv2d(mid, mid, 1, bias=False)
        self.bn = nn.BatchNorm2d(mid)
        self.expand = conv_bn(mid, c, 1, relu=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.reduce(x)
        h = F.relu(self.bn(self.spatial(h) + self.adapter(h)), inplace=True)
        return F.relu(x + self.expand(h), inplace=True)


class PlainBlock(nn.Module):
    """Ablation ``ra=False``: the same layers without the adapter and without the residual."""

    def __init__(self, c: int, mid: int | None = None, k: int = 3, dilation: int = 1) -> None:
        super().__init__()
        mid = mid or c
        self.body = nn.Sequential(
            conv_bn(c, mid, 1), conv_bn(mid, mid, k, groups=mid, dilation=dilation),
            conv_bn(mid, c, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)
