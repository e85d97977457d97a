"""A step whose loss or gradient is not finite (a rare bf16 overflow) is skipped without
touching the weights or the BatchNorm statistics; a run that keeps producing them stops."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from recovery.kpnet import train as train_mod  # noqa: E402
from recovery.kpnet.train import MAX_SKIPPED_IN_A_ROW, TrainConfig, Trainer  # noqa: E402


def tiny(data, out, **kw) -> TrainConfig:
    base = dict(model="star", epochs=2, epoch_size=4, batch=2, crop=(64, 96), input_hw=(96, 160),
                val_limit=2, seed=1, warmup_steps=1, stages=1, threads=1, precision="fp32")
    base.update(kw)
    return TrainConfig(data=str(data), out=str(out), **base)


def _poison(monkeypatch, bad_calls: set[int], kind: str) -> None:
    """Make the loss of the calls in ``bad_calls`` non-finite (``kind`` "loss") or give it a
    NaN gradient with a finite value ("grad")."""
    real = train_mod.kpnet_loss
    calls = {"n": 0}

    def loss_fn(outs, *a, **k):
        loss, parts = real(outs, *a, **k)
        calls["n"] += 1
        if calls["n"] in bad_calls:
            if kind == "loss":
                loss = loss * float("nan")
            else:  # d sqrt(u)/du at u = 0 is inf, times 0: a NaN gradient, a finite value
                u = outs[-1][0].sum()
                loss = loss + 0.0 * torch.sqrt(u - u.detach())
        return loss, parts

    monkeypatch.setattr(train_mod, "kpnet_loss", loss_fn)


@pytest.mark.parametrize("kind", ["loss", "grad"])
def test_a_non_finite_step_is_skipped_and_the_run_goes_on(tiny_coco, tmp_path, monkeypatch,
                                                          kind):
    t = Trainer(tiny(tiny_coco, tmp_path / "run"))
    _poison(monkeypatch, {2}, kind)
    row = t.run(progress=False)
    assert row["skipped_steps"] == 1 and t.step == 4
    assert all(torch.isfinite(v).all() for v in t.model.state_dict().values()
               if v.is_floating_point())
    assert row["train_loss"] is not None and row["train_loss"] == row["train_loss"]


def test_a_skipped_step_keeps_weights_and_batchnorm_statistics(tiny_coco, tmp_path, monkeypatch):
    t = Trainer(tiny(tiny_coco, tmp_path / "run", epochs=1))  # 2 steps; the second is bad
    _poison(monkeypatch, {2}, "grad")
    before: list[dict] = []

    def snapshot(module, args):  # the state before each forward pass (validation's included)
        before.append({k: v.detach().clone() for k, v in t.model.state_dict().items()})

    t.model.register_forward_pre_hook(snapshot)
    t.run(progress=False)
    after = t.model.state_dict()
    changed = [k for k, v in before[1].items() if not torch.equal(v, after[k])]
    assert changed == [] and t.skipped_steps == 1
    assert any(not torch.equal(v, before[1][k]) for k, v in before[0].items())  # step 1 taken


def test_a_run_that_keeps_diverging_stops_with_advice(tiny_coco, tmp_path, monkeypatch):
    n = MAX_SKIPPED_IN_A_ROW + 1
    t = Trainer(tiny(tiny_coco, tmp_path / "run", epochs=n, epoch_size=2))
    _poison(monkeypatch, set(range(1, 100)), "loss")
    with pytest.raises(FloatingPointError, match="diverged.*lower --lr"):
        t.run(progress=False)
    assert t.skipped_steps == n
