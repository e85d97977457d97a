"""The kernel self-check: a convolution computing wrongly in the run's precision and memory
format is found and routed through the contiguous format; the training step's gradients then
match fp32's for every layer of the shipped architectures, on whatever machine runs this."""

from __future__ import annotations

import copy
import json
import logging

import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from recovery.kpnet.kernels import MAX_RELATIVE_ERROR, guard_convolutions  # noqa: E402
from recovery.kpnet.train import TrainConfig, Trainer  # noqa: E402

CL = torch.channels_last


class WrongInChannelsLast(torch.nn.Conv2d):
    """A convolution whose kernel is wrong (output doubled) for a channels_last input, as a
    broken kernel of some torch build would be."""

    def forward(self, x):
        y = super().forward(x)
        channels_last = x.is_contiguous(memory_format=CL) and not x.is_contiguous()
        return 2 * y if channels_last else y


class WrongInBF16(torch.nn.Conv2d):
    """Wrong (output doubled) under bf16 autocast, whatever the memory format."""

    def forward(self, x):
        y = super().forward(x)
        return 2 * y if torch.is_autocast_enabled("cpu") else y


def _net(conv_cls):
    return torch.nn.Sequential(torch.nn.Conv2d(3, 8, 3, padding=1), torch.nn.ReLU(),
                               conv_cls(8, 8, 3, padding=2, dilation=2, groups=8, bias=False),
                               conv_cls(8, 8, 3, padding=2, dilation=2, groups=8, bias=False))


def test_a_wrong_kernel_is_routed_through_the_contiguous_format(caplog):
    net = _net(WrongInChannelsLast)
    x = torch.randn(2, 3, 16, 24)
    reference = net(x)
    net = net.to(memory_format=CL)
    with caplog.at_level(logging.WARNING, logger="recovery.kpnet.kernels"):
        routed = guard_convolutions(net, (16, 24), None, channels_last=True)
    assert [r.name for r in routed] == ["2", "3"]          # both layers of the wrong shape
    assert all(r.before[0] > 0.5 and max(r.after) < MAX_RELATIVE_ERROR for r in routed)
    assert "computes in the contiguous format" in caplog.text and "2 (" in caplog.text
    assert net[2].weight.stride() == (9, 9, 3, 1)           # true contiguous strides
    y = net(x.contiguous(memory_format=CL))
    assert torch.allclose(y, reference, atol=1e-5)
    assert guard_convolutions(net, (16, 24), None, channels_last=True) == []


def test_right_kernels_are_left_alone_and_a_layer_wrong_everywhere_stops_the_run():
    net = _net(torch.nn.Conv2d).to(memory_format=CL)
    assert guard_convolutions(net, (16, 24), None, channels_last=True) == []
    assert net[2].weight.is_contiguous(memory_format=CL) and not net[2]._forward_pre_hooks
    with pytest.raises(RuntimeError, match=r"convolution 2 .*--precision fp32"):
        guard_convolutions(_net(WrongInBF16).to(memory_format=CL), (16, 24), torch.bfloat16,
                           channels_last=True)


@pytest.mark.parametrize("variant", ["star", "full"])
def test_the_trainers_bf16_channels_last_layers_compute_as_fp32(tmp_path, tiny_coco, variant):
    """Every convolution of the trainer's model, alone at its training shape, in bf16 autocast
    + channels_last: output and gradients within a few per cent of fp32 contiguous; the dilated
    depthwise refine layer's weight gradient among them (torch 2.13 on an AMX CPU: 99 % off
    before the self-check routed it). The routed layers are kept in the run's log."""
    cfg = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "run"), model=variant, epochs=1,
                      threads=1, precision="bf16", channels_last=True, val_limit=0)
    trainer = Trainer(cfg)
    assert guard_convolutions(trainer.model, cfg.crop, torch.bfloat16, True) == []
    conv = trainer.model.refine[0].trunk[1].spatial
    assert conv.dilation == (2, 2) and conv.groups == conv.in_channels
    torch.manual_seed(0)
    x = torch.randn(4, conv.in_channels, cfg.crop[0] // 8, cfg.crop[1] // 8)
    grads = []
    for dtype, fmt in ((torch.bfloat16, CL), (None, torch.contiguous_format)):
        layer = copy.deepcopy(conv) if dtype else torch.nn.Conv2d(
            conv.in_channels, conv.out_channels, 3, padding=2, dilation=2,
            groups=conv.groups, bias=False)
        if dtype is None:
            layer.weight.data.copy_(conv.weight.data)
        xi = x.contiguous(memory_format=fmt)
        with torch.autocast("cpu", dtype=dtype or torch.float32, enabled=dtype is not None):
            y = layer(xi)
        (y.float() ** 2).mean().backward()
        grads.append(layer.weight.grad)
    assert float((grads[0] - grads[1]).norm() / grads[1].norm()) < MAX_RELATIVE_ERROR
    trainer.run(progress=False)
    logged = json.loads((tmp_path / "run" / "log.json").read_text())["routed_convolutions"]
    assert [r["name"] for r in logged] == [r.name for r in trainer.routed_convs]
