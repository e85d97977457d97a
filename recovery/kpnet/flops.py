"""Parameter and multiply-accumulate counts of a network at a given input size.

MACs count the multiply-accumulates of Conv2d and Linear layers (the usual "FLOPs" of papers
such as ShuffleNetV2 and of the UGV-KPNet paper, whose "GFLOPs" are multiply-adds: the authors'
released single-branch checkpoint has 326,861 parameters and about 1.19 G of them at 360 x 640,
against 1.25 in the paper's table). ``2 * macs`` is the count in floating-point operations.
BatchNorm, ReLU, pooling and pixel shuffle are not counted.
"""

from __future__ import annotations

import torch
from torch import nn


def count_params(model: nn.Module) -> int:
    """Number of trainable parameters (BatchNorm affine included, running stats excluded)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def count_macs(model: nn.Module, height: int = 360, width: int = 640) -> int:
    """Multiply-accumulates of one forward pass on a 1 x 3 x height x width input."""
    total = 0

    def conv_hook(m: nn.Conv2d, _inp, out) -> None:
        nonlocal total
        kh, kw = m.kernel_size
        total += out.numel() * (m.in_channels // m.groups) * kh * kw

    def linear_hook(m: nn.Linear, _inp, out) -> None:
        nonlocal total
        total += out.numel() * m.in_features

    handles = []
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            handles.append(m.register_forward_hook(conv_hook))
        elif isinstance(m, nn.Linear):
            handles.append(m.register_forward_hook(linear_hook))
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            model(torch.zeros(1, 3, height, width))
    finally:
        for h in handles:
            h.remove()
        model.train(was_training)
    return total
