"""A numerical self-check of the convolution kernels a training run computes with (needs torch).

Some kernels of a torch build are wrong for some layer shapes on some CPUs, silently: torch
2.13's oneDNN path on a CPU with AMX returns a weight gradient 98-99 % off (or inf) for a
depthwise 3 x 3 convolution with dilation 2 or 3 (the refine stage's) under bf16 autocast when
its input or weight is channels_last, while its output and its input gradient are right; the
same layer is right in fp32, or in bf16 with input and weight in the contiguous format
(measured on every layer shape of the star and full networks, session 10). Such a gradient
trains that layer on noise, and where it overflows the step is skipped as non-finite.

:func:`guard_convolutions` runs every distinct convolution of a model once, as the run has it
(its weights' memory format) at the training input's shapes, in the run's precision and input
memory format, against an fp64 reference on contiguous tensors (a separate code path: oneDNN
does not compute fp64); a layer whose output or gradients differ routes its input and weight
through the contiguous format (checked again), and a layer still wrong stops the run with the
fix (``--precision fp32``).
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Callable
from dataclasses import dataclass

import torch

log = logging.getLogger(__name__)

#: Relative error (Frobenius norm of the difference over the reference's) above which a
#: kernel counts as wrong. bf16 autocast gives 0.002-0.004 on output and gradients of every
#: layer of the networks (fp16 about 0.0005); the broken kernel gives 0.98-0.99.
MAX_RELATIVE_ERROR = 0.05

Errors = tuple[float, float, float]   # relative errors of output, weight grad, input grad


def is_wrong(errors: Errors) -> bool:
    """Whether any of ``errors`` exceeds :data:`MAX_RELATIVE_ERROR` or is not a number."""
    return not all(e <= MAX_RELATIVE_ERROR for e in errors)


@dataclass(frozen=True)
class RoutedConv:
    """A convolution layer (named as in ``model.named_modules``) found wrong and routed
    through the contiguous format; its relative errors before and after."""

    name: str
    before: Errors
    after: Errors

    def to_dict(self) -> dict:
        return {"name": self.name, "before": list(self.before), "after": list(self.after)}


def _has_contiguous_strides(t: torch.Tensor) -> bool:
    """Whether ``t`` has exactly the contiguous format's strides. (``Tensor.is_contiguous`` is
    also true of channels_last strides where a dimension has size 1, as a depthwise weight's,
    C x 1 x k x k, and the kernel choice reads the strides.)"""
    return t.stride() == torch.empty(t.shape, device="meta").stride()


def _contiguous_strides(t: torch.Tensor) -> torch.Tensor:
    """``t`` with the contiguous format's strides (itself where it has them)."""
    if _has_contiguous_strides(t):
        return t
    return t.clone(memory_format=torch.contiguous_format)


def _contiguous_input(module: torch.nn.Module, args: tuple) -> tuple:
    """Forward pre-hook of a routed layer: its input in the contiguous format."""
    return (_contiguous_strides(args[0]),) + tuple(args[1:])


def route_contiguous(conv: torch.nn.Conv2d) -> None:
    """Make ``conv`` compute in the contiguous format whatever its input's: its weight stored
    with contiguous strides (the same Parameter, so optimizers and state dicts are unaffected;
    ``load_state_dict`` copies into it and keeps them) and its input made contiguous by a
    forward pre-hook. Its output is then contiguous too. A second call changes nothing."""
    conv.weight.data = _contiguous_strides(conv.weight.data)
    if _contiguous_input not in conv._forward_pre_hooks.values():
        conv.register_forward_pre_hook(_contiguous_input)


def _grads_of(layer: torch.nn.Conv2d, x: torch.Tensor, autocast: torch.dtype | None,
              seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Output, weight gradient and input gradient (fp64) of ``layer`` on ``x`` for a random
    output gradient drawn from ``seed`` (unit scale: no gradient near fp16's subnormals, and
    none that vanishes for a layer whose output is zero)."""
    x = x.detach().requires_grad_(True)
    layer.weight.requires_grad_(True)
    with torch.autocast(x.device.type, dtype=autocast or torch.float32,
                        enabled=autocast is not None):
        y = layer(x)
    upstream = torch.randn(y.shape, generator=torch.Generator().manual_seed(seed),
                           dtype=torch.float64).to(y.device)
    (y.double() * upstream).sum().backward()
    return y.detach().double(), layer.weight.grad.detach().double(), x.grad.detach().double()


def conv_errors(conv: torch.nn.Conv2d, x: torch.Tensor, autocast: torch.dtype | None,
                channels_last: bool, seed: int = 0) -> Errors:
    """Relative errors of ``conv`` (a copy: its weight's memory format and hooks as the model
    has them) on ``x`` (made channels_last or contiguous), in ``autocast`` (None: fp32),
    against a fp64 copy on contiguous tensors without hooks."""
    reference = copy.deepcopy(conv).double()
    reference._forward_pre_hooks.clear()
    reference.weight.data = _contiguous_strides(reference.weight.data)
    want = _grads_of(reference, _contiguous_strides(x).double(), None, seed)
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    got = _grads_of(copy.deepcopy(conv), x.contiguous(memory_format=fmt), autocast, seed)
    return tuple(float((g - w).norm() / w.norm().clamp_min(1e-30))
                 for g, w in zip(got, want, strict=True))


def conv_input_shapes(model: torch.nn.Module, input_hw: tuple[int, int], in_channels: int = 3
                      ) -> dict[str, tuple[int, ...]]:
    """Input shapes of every Conv2d of ``model`` (by module name; each call of a layer used
    more than once) for one image of ``input_hw`` (pixels, height x width, ``in_channels``
    channels), from one forward pass in eval mode without gradients."""
    shapes: dict[str, set[tuple[int, ...]]] = {}

    def remember(name: str) -> Callable[[torch.nn.Module, tuple], None]:
        def hook(module: torch.nn.Module, args: tuple) -> None:
            shapes.setdefault(name, set()).add(tuple(args[0].shape))
        return hook

    handles = [m.register_forward_pre_hook(remember(n)) for n, m in model.named_modules()
               if isinstance(m, torch.nn.Conv2d)]
    was_training = model.training
    device = next(model.parameters()).device
    try:
        model.eval()
        with torch.no_grad():
            model(torch.zeros(1, in_channels, *input_hw, device=device))
    finally:
        for h in handles:
            h.remove()
        model.train(was_training)
    return {name: sorted(found) for name, found in shapes.items()}


def guard_convolutions(model: torch.nn.Module, input_hw: tuple[int, int],
                       autocast: torch.dtype | None, channels_last: bool, batch: int = 2,
                       agree: Callable[[bool], bool] = lambda wrong: wrong
                       ) -> list[RoutedConv]:
    """Check every distinct Conv2d of ``model`` (as the run has it: its weights' memory
    format) in this precision (``autocast``: None = fp32) with ``channels_last`` or
    contiguous inputs, at the shapes an ``input_hw`` image (pixels) gives it with ``batch``
    random images, against fp64 (:func:`conv_errors`); route the wrong ones through the
    contiguous format (:func:`route_contiguous`, every layer of that shape) and check them
    again. ``agree``: turns this process's "wrong" into the decision of all (under DDP: wrong
    on any rank, so that every rank routes the same layers and their strides match).

    Returns the routed layers (empty when every kernel is right, and at once for fp32 with
    contiguous inputs and weights: nothing to check against itself). Raises RuntimeError
    naming a layer still wrong (on every rank alike).
    """
    if autocast is None and not channels_last and all(
            _has_contiguous_strides(p) for p in model.parameters()):
        return []
    shapes = conv_input_shapes(model, input_hw)
    device = next(model.parameters()).device
    groups: dict[tuple, list[tuple[str, torch.nn.Conv2d]]] = {}
    for name, m in model.named_modules():
        if isinstance(m, torch.nn.Conv2d):
            for shape in shapes.get(name, ()):
                key = (type(m), m.in_channels, m.out_channels, m.kernel_size, m.stride,
                       m.padding, m.dilation, m.groups, m.bias is not None, m.padding_mode,
                       shape[1:])
                groups.setdefault(key, []).append((name, m))
    generator = torch.Generator().manual_seed(0)
    label = ("fp32" if autocast is None
             else f"{str(autocast).removeprefix('torch.')} autocast") + (
        " + channels_last" if channels_last else "")
    routed: list[RoutedConv] = []
    for key, members in groups.items():
        name, conv = members[0]
        x = torch.randn(batch, *key[-1], generator=generator).to(device)
        before = conv_errors(conv, x, autocast, channels_last)
        if not agree(is_wrong(before)):
            continue
        for _, member in members:
            route_contiguous(member)
        after = conv_errors(conv, x, autocast, channels_last)
        if agree(is_wrong(after)):
            raise RuntimeError(
                f"convolution {name} ({conv}) computes wrongly in {label} on this machine "
                f"even in the contiguous format (relative errors of output, weight and input "
                f"gradients {after} here); train with --precision fp32")
        log.warning("convolution %s (%s, and %d more of its shape): wrong in %s here "
                    "(relative errors of output, weight and input gradients %s); it computes "
                    "in the contiguous format instead (then %s)", name, conv, len(members) - 1,
                    label, ", ".join(f"{e:.3g}" for e in before),
                    ", ".join(f"{e:.3g}" for e in after))
        routed.extend(RoutedConv(n, before, after) for n, _ in members)
    return routed
