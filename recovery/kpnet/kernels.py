"""A numerical self-check of the convolution kernels a training run computes with (needs torch).

Some kernels of a torch build are wrong for some layer shapes on some CPUs, silently: torch
2.13's oneDNN path on a CPU with AMX returns a weight gradient 99 % off (or inf) for the refine
stage's depthwise 3 x 3 convolution with dilation 2 under bf16 autocast + channels_last, while
its output and its input gradient are right, and the same layer is right in fp32, or in bf16
with input and weight in the contiguous format (measured on every layer shape of the star and
full networks, session 10). Such a gradient trains that layer on noise, and where it overflows
the step is skipped as non-finite.

:func:`guard_convolutions` runs every distinct convolution of a model once, at the run's input
size, in the run's precision and memory format, against an fp32 contiguous reference; a layer
whose output or gradients differ routes its input and weight through the contiguous format
(checked again), and a layer still wrong stops the run with the fix (``--precision fp32``).
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass

import torch

log = logging.getLogger(__name__)

#: Relative error (Frobenius norm of the difference over the reference's) above which a
#: kernel counts as wrong. bf16 autocast gives about 0.004 on output and gradients of every
#: layer of the networks; the broken kernel gives 0.99.
MAX_RELATIVE_ERROR = 0.05


def _wrong(errors: tuple[float, ...]) -> bool:
    return not max(errors) <= MAX_RELATIVE_ERROR   # NaN counts as wrong


@dataclass(frozen=True)
class RoutedConv:
    """A convolution layer (named as in ``model.named_modules``) found wrong and routed
    through the contiguous format; relative errors of output, weight and input gradients
    against fp32 with a contiguous input, before and after."""

    name: str
    before: tuple[float, float, float]
    after: tuple[float, float, float]

    def to_dict(self) -> dict:
        return {"name": self.name, "before": list(self.before), "after": list(self.after)}


def _contiguous_strides(t: torch.Tensor) -> torch.Tensor:
    """``t`` with the contiguous format's strides. ``Tensor.contiguous`` keeps channels_last
    strides where they are also contiguous (a depthwise weight, C x 1 x k x k), and the kernel
    choice reads the strides."""
    return t.clone(memory_format=torch.contiguous_format)


def _contiguous_input(module: torch.nn.Module, args: tuple) -> tuple:
    return (_contiguous_strides(args[0]),) + tuple(args[1:])


def route_contiguous(conv: torch.nn.Conv2d) -> None:
    """Make ``conv`` compute in the contiguous format whatever its input's: its weight stored
    contiguous (the same Parameter, so optimizers and state dicts are unaffected) and its input
    made contiguous by a forward pre-hook. Its output is then contiguous too."""
    conv.weight.data = _contiguous_strides(conv.weight.data)
    conv.register_forward_pre_hook(_contiguous_input)


def _run(conv: torch.nn.Conv2d, x: torch.Tensor, autocast: torch.dtype | None,
         channels_last: bool) -> tuple[torch.Tensor, ...]:
    """Output, weight gradient and input gradient of ``conv`` (a copy: its weight's memory
    format and hooks as the model has them) on ``x`` (channels_last or contiguous), in fp32."""
    c = copy.deepcopy(conv)
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    x = x.detach().contiguous(memory_format=fmt).requires_grad_(True)
    with torch.autocast(x.device.type, dtype=autocast or torch.float32,
                        enabled=autocast is not None):
        y = c(x)
    (y.float() ** 2).mean().backward()
    return y.detach().float(), c.weight.grad.detach().float(), x.grad.detach().float()


def _relative_errors(got: tuple[torch.Tensor, ...], ref: tuple[torch.Tensor, ...]
                     ) -> tuple[float, float, float]:
    return tuple(float((g - r).norm() / r.norm().clamp_min(1e-30))
                 for g, r in zip(got, ref, strict=True))


def conv_input_shapes(model: torch.nn.Module, input_hw: tuple[int, int]
                      ) -> dict[str, tuple[int, ...]]:
    """Input shape of every Conv2d of ``model`` (by module name) for one image of
    ``input_hw`` (pixels, height x width), from one forward pass without gradients."""
    shapes: dict[str, tuple[int, ...]] = {}

    def remember(name):
        def hook(module, args):
            shapes.setdefault(name, tuple(args[0].shape))
        return hook

    handles = [m.register_forward_pre_hook(remember(n)) for n, m in model.named_modules()
               if isinstance(m, torch.nn.Conv2d)]
    was_training = model.training
    device = next(model.parameters()).device
    try:
        model.eval()
        with torch.no_grad():
            model(torch.zeros(1, 3, *input_hw, device=device))
    finally:
        for h in handles:
            h.remove()
        model.train(was_training)
    return shapes


def guard_convolutions(model: torch.nn.Module, input_hw: tuple[int, int],
                       autocast: torch.dtype | None, channels_last: bool,
                       batch: int = 2) -> list[RoutedConv]:
    """Check every distinct Conv2d of ``model`` (as the run has it: its weights' memory format)
    in this precision (``autocast``: None = fp32) with ``channels_last`` or contiguous inputs
    against fp32 with contiguous inputs, at the shapes an ``input_hw`` crop gives it;
    route the wrong ones through the contiguous format (:func:`route_contiguous`, every layer
    of that shape) and check them again. Returns the routed layers (empty when every kernel is
    right). Raises RuntimeError naming a layer still wrong."""
    shapes = conv_input_shapes(model, input_hw)
    device = next(model.parameters()).device
    groups: dict[tuple, list[tuple[str, torch.nn.Conv2d]]] = {}
    for name, m in model.named_modules():
        if isinstance(m, torch.nn.Conv2d) and name in shapes:
            key = (type(m), m.in_channels, m.out_channels, m.kernel_size, m.stride, m.padding,
                   m.dilation, m.groups, m.bias is not None, shapes[name][1:])
            groups.setdefault(key, []).append((name, m))
    generator = torch.Generator().manual_seed(0)
    routed: list[RoutedConv] = []
    for key, members in groups.items():
        name, conv = members[0]
        x = torch.randn(batch, *key[-1], generator=generator).to(device)
        reference = _run(conv, x, None, False)
        errors = _relative_errors(_run(conv, x, autocast, channels_last), reference)
        if not _wrong(errors):
            continue
        for _, member in members:
            route_contiguous(member)
        after = _relative_errors(_run(conv, x, autocast, channels_last), reference)
        if _wrong(after):
            raise RuntimeError(
                f"convolution {name} ({conv}) computes wrongly in this precision on this "
                f"machine even in the contiguous format (relative errors of output, weight "
                f"and input gradients {after}); train with --precision fp32")
        log.warning("convolution %s (%s, and %d more of its shape): wrong in %s%s here "
                    "(relative errors of output, weight and input gradients %s); it computes "
                    "in the contiguous format instead (then %s)", name, conv, len(members) - 1,
                    "fp32" if autocast is None
                    else f"{str(autocast).removeprefix('torch.')} autocast",
                    " + channels_last" if channels_last else "",
                    ", ".join(f"{e:.3g}" for e in errors), ", ".join(f"{e:.3g}" for e in after))
        routed.extend(RoutedConv(n, errors, after) for n, _ in members)
    return routed
