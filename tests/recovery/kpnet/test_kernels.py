"""The kernel self-check: a convolution computing wrongly in the run's precision and memory
format is found and routed through the contiguous format, by the trainer too, and kept so
through a resume; on whatever machine runs this, the trainer's bf16 + channels_last layers
then compute as fp64 does."""

from __future__ import annotations

import copy
import json
import logging
import math

import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from recovery.kpnet.kernels import (  # noqa: E402
    MAX_RELATIVE_ERROR,
    conv_errors,
    guard_convolutions,
    is_wrong,
    route_contiguous,
)
from recovery.kpnet.train import TrainConfig, Trainer  # noqa: E402

CL = torch.channels_last


def _channels_last_strides(t: torch.Tensor) -> bool:
    return t.dim() == 4 and t.stride(1) == 1 and t.shape[1] > 1


def _spoil_weight_gradient(weight: torch.Tensor, factor: float) -> torch.Tensor:
    """``weight`` whose gradient comes back times ``factor`` (NaN: a NaN gradient): the real
    bug's symptom, output and input gradient untouched."""
    if not (weight.requires_grad and torch.is_grad_enabled()):
        return weight
    weight = weight * 1.0
    weight.register_hook(lambda g: g * factor)
    return weight


class WrongWeightGradInChannelsLast(torch.nn.Conv2d):
    """A convolution whose weight gradient is wrong (``factor``) for a channels_last input,
    as the broken kernel's is."""

    factor = 2.0

    def forward(self, x):
        if _channels_last_strides(x):
            return self._conv_forward(x, _spoil_weight_gradient(self.weight, self.factor),
                                      self.bias)
        return super().forward(x)


class NaNWeightGradInChannelsLast(WrongWeightGradInChannelsLast):
    factor = math.nan


class WrongInBF16(torch.nn.Conv2d):
    """Wrong (output doubled) under bf16 autocast, whatever the memory format."""

    def forward(self, x):
        y = super().forward(x)
        return 2 * y if torch.is_autocast_enabled("cpu") else y


def _net(conv_cls):
    return torch.nn.Sequential(torch.nn.Conv2d(3, 8, 3, padding=1), torch.nn.ReLU(),
                               conv_cls(8, 8, 3, padding=2, dilation=2, groups=8, bias=False),
                               conv_cls(8, 8, 3, padding=2, dilation=2, groups=8, bias=False))


def test_a_nan_anywhere_counts_as_wrong():
    assert not is_wrong((0.01, 0.01, 0.01))
    for errors in ((math.nan, 0.0, 0.0), (0.0, math.nan, 0.0), (0.0, 0.0, math.nan),
                   (0.0, 0.0, 0.5)):
        assert is_wrong(errors), errors


@pytest.mark.parametrize("conv_cls", [WrongWeightGradInChannelsLast,
                                      NaNWeightGradInChannelsLast])
def test_a_wrong_weight_gradient_is_routed_through_the_contiguous_format(caplog, conv_cls):
    net = _net(conv_cls).to(memory_format=CL)
    assert net[2].weight.stride() == (9, 1, 3, 1)             # channels_last, as trained
    with caplog.at_level(logging.WARNING, logger="recovery.kpnet.kernels"):
        routed = guard_convolutions(net, (16, 24), None, channels_last=True)
    assert [r.name for r in routed] == ["2", "3"]              # both layers of that shape
    assert all(is_wrong(r.before) and not is_wrong(r.after) for r in routed)
    assert routed[0].before[0] < MAX_RELATIVE_ERROR            # the output was right
    assert "computes in the contiguous format" in caplog.text and "and 1 more" in caplog.text
    assert net[2].weight.stride() == (9, 9, 3, 1) and net[0].weight.stride() != (27, 9, 3, 1)
    x = torch.randn(2, 3, 16, 24).contiguous(memory_format=CL).requires_grad_(True)
    net(x).square().sum().backward()
    reference = _net(torch.nn.Conv2d)
    reference.load_state_dict(net.state_dict())
    x2 = x.detach().clone().requires_grad_(True)
    reference(x2).square().sum().backward()
    assert torch.allclose(net[2].weight.grad, reference[2].weight.grad, rtol=1e-4, atol=1e-6)
    assert guard_convolutions(net, (16, 24), None, channels_last=True) == []
    route_contiguous(net[2])                                   # a second call adds no hook
    assert len(net[2]._forward_pre_hooks) == 1


def test_right_kernels_are_left_alone_and_a_layer_wrong_everywhere_stops_the_run():
    net = _net(torch.nn.Conv2d).to(memory_format=CL)
    assert guard_convolutions(net, (16, 24), torch.bfloat16, channels_last=True) == []
    assert net[2].weight.stride() == (9, 1, 3, 1) and not net[2]._forward_pre_hooks
    with pytest.raises(RuntimeError, match=r"convolution 2 .*bfloat16 autocast.*--precision fp32"):
        guard_convolutions(_net(WrongInBF16).to(memory_format=CL), (16, 24), torch.bfloat16,
                           channels_last=True)


def test_under_ddp_a_layer_wrong_on_any_rank_is_routed_on_every_rank():
    """``agree`` is the ranks' vote: here another rank found the (right here) layers wrong."""
    net = _net(torch.nn.Conv2d).to(memory_format=CL)
    votes = []

    def another_rank_says_wrong(wrong: bool) -> bool:
        votes.append(wrong)
        return len(votes) == 2 or wrong      # the second group's first check: wrong there

    routed = guard_convolutions(net, (16, 24), None, channels_last=True,
                                agree=another_rank_says_wrong)
    assert [r.name for r in routed] == ["2", "3"] and not is_wrong(routed[0].before)
    assert net[2].weight.stride() == (9, 9, 3, 1)


def _dilated_depthwise_wrong_in_channels_last(monkeypatch):
    """Every dilated depthwise Conv2d gets a NaN weight gradient from a channels_last input,
    whatever this machine's kernels do (what torch 2.13 does on an AMX CPU in bf16)."""
    real = torch.nn.Conv2d._conv_forward

    def spoiled(self, x, weight, bias):
        if (self.groups == self.in_channels > 1 and max(self.dilation) > 1
                and _channels_last_strides(x)):
            weight = _spoil_weight_gradient(weight, math.nan)
        return real(self, x, weight, bias)

    monkeypatch.setattr(torch.nn.Conv2d, "_conv_forward", spoiled)


def test_the_trainer_routes_a_wrong_layer_records_it_and_keeps_it_through_a_resume(
        tmp_path, tiny_coco, monkeypatch):
    _dilated_depthwise_wrong_in_channels_last(monkeypatch)
    cfg = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "run"), model="star", epochs=1,
                      epoch_size=8, batch=4, threads=1, precision="fp32", channels_last=True,
                      val_limit=0)
    trainer = Trainer(cfg)
    assert [r.name for r in trainer.routed_convs] == ["refine.0.trunk.1.spatial"]
    trainer.run(progress=False)
    assert trainer.skipped_steps == 0                     # no NaN gradient reached a step
    log = json.loads((tmp_path / "run" / "log.json").read_text())
    assert [r["name"] for r in log["routed_convolutions"]] == ["refine.0.trunk.1.spatial"]
    assert log["segments"][-1]["routed_convolutions"] == ["refine.0.trunk.1.spatial"]
    resumed = Trainer(cfg, resume=str(tmp_path / "run" / "last.pt"))
    conv = resumed.model.refine[0].trunk[1].spatial
    assert conv.weight.stride() == (9, 9, 3, 1)
    assert len(conv._forward_pre_hooks) == 1
    assert [s["routed_convolutions"] for s in resumed.segments] == [
        ["refine.0.trunk.1.spatial"]] * 2


@pytest.mark.parametrize("variant", ["star", "full"])
def test_the_trainers_bf16_channels_last_layers_compute_as_fp64(tmp_path, tiny_coco, variant):
    """On this machine's real kernels: every convolution of the trainer's model, alone at its
    training shape, in bf16 autocast + channels_last, within a few per cent of fp64 (torch 2.13
    on an AMX CPU: the dilated depthwise refine layers' weight gradients were 98 % off before
    the check routed them)."""
    cfg = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "run"), model=variant, epochs=1,
                      threads=1, precision="bf16", channels_last=True, val_limit=0)
    trainer = Trainer(cfg)
    assert guard_convolutions(trainer.model, cfg.crop, torch.bfloat16, True) == []
    conv = trainer.model.refine[0].trunk[1].spatial
    assert conv.dilation == (2, 2) and conv.groups == conv.in_channels
    x = torch.randn(4, conv.in_channels, cfg.crop[0] // 8, cfg.crop[1] // 8,
                    generator=torch.Generator().manual_seed(0))
    assert not is_wrong(conv_errors(copy.deepcopy(conv), x, torch.bfloat16, True))
