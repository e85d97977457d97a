"""Forward shapes for every flag combination, parameter / MAC counts, the loss, one training
step."""

from __future__ import annotations

import itertools

import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from recovery.kpnet.flops import count_macs, count_params  # noqa: E402
from recovery.kpnet.loss import background_fraction, kpnet_loss, pixel_mask  # noqa: E402
from recovery.kpnet.model import STAR_SPEC, KPNetSpec, UGVKPNet, build_model, widen  # noqa: E402

torch.set_num_threads(1)  # small tensors: one thread is faster on a shared machine


@pytest.mark.parametrize("variant", ["full", "star"])
@pytest.mark.parametrize("isb,mc,ra", list(itertools.product([True, False], repeat=3)))
def test_forward_shapes_every_flag(variant, isb, mc, ra):
    net = build_model(variant, isb=isb, mc=mc, ra=ra, stages=2, head_c=32, refine_c=32,
                      head_blocks=1, refine_blocks=1).eval()
    with torch.no_grad():
        outs = net(torch.zeros(1, 3, 40, 72))  # odd number of cells at 1/8, 1/16 and 1/32
    assert len(outs) == 2
    for hm, paf in outs:
        assert hm.shape == (1, 5, 5, 9) and paf.shape == (1, 8, 5, 9)


@pytest.mark.parametrize("stages", [1, 3])
def test_stages(stages):
    net = build_model("star", stages=stages).eval()
    with torch.no_grad():
        outs = net(torch.zeros(2, 3, 64, 64))
    assert len(outs) == stages and outs[-1][0].shape == (2, 5, 8, 8)


def test_counts_within_20_percent_of_the_paper():
    full, star = build_model("full"), build_model("star")
    assert count_params(full) == pytest.approx(2.93e6, rel=0.2)
    assert count_macs(full, 360, 640) == pytest.approx(2.68e9, rel=0.2)
    assert count_params(star) == pytest.approx(0.33e6, rel=0.2)
    assert count_macs(star, 360, 640) == pytest.approx(1.25e9, rel=0.2)


def test_flags_change_the_network():
    base = count_params(build_model("full"))
    assert count_params(build_model("full", mc=False)) < base
    assert count_params(build_model("full", ra=False)) < base  # no adapters
    assert count_params(build_model("full", stages=1)) < base
    # the vanilla block differs only by a ReLU: same parameters, different function
    torch.manual_seed(0)
    a = build_model("star", isb=True).eval()
    torch.manual_seed(0)
    b = build_model("star", isb=False).eval()
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        assert not torch.allclose(a(x)[-1][0], b(x)[-1][0])


def test_spec_validation_and_round_trip():
    with pytest.raises(ValueError, match="variant"):
        KPNetSpec(variant="huge")
    with pytest.raises(ValueError, match="grow"):
        KPNetSpec(stage_widths=((64,), (64, 128, 256)))
    s = build_model("full").spec
    assert KPNetSpec.from_dict(s.to_dict()) == s


@pytest.mark.parametrize("variant", ["full", "star"])
def test_widen_scales_every_width_and_keeps_the_outputs(variant):
    base = build_model(variant).spec
    wide = widen(base, 1.5)
    assert wide.stem_c == 2 * round(base.stem_c * 0.75)
    assert wide.head_c == 2 * round(base.head_c * 0.75)
    assert all(c % 2 == 0 for w in wide.stage_widths for c in w)
    assert [len(w) for w in wide.stage_widths] == [len(w) for w in base.stage_widths]
    assert wide.units == base.units and wide.stages == base.stages
    assert widen(base, 1.0) is base
    small = replace_small(wide)
    with torch.no_grad():
        (hm, paf), = UGVKPNet(small).eval()(torch.zeros(1, 3, 40, 72))[-1:]
    assert hm.shape == (1, 5, 5, 9) and paf.shape == (1, 8, 5, 9)
    assert count_params(UGVKPNet(wide)) > 1.8 * count_params(UGVKPNet(base))


def replace_small(spec: KPNetSpec) -> KPNetSpec:
    """``spec`` with one prediction stage (a fast forward in the test)."""
    return KPNetSpec.from_dict({**spec.to_dict(), "stages": 1})


def test_widen_rejects_a_bad_factor():
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="width factor"):
            widen(STAR_SPEC, bad)
    assert widen(STAR_SPEC, 0.01).stage_widths == ((2,), (2,), (2,), (2,))


def test_loss_background_sampling():
    assert background_fraction(0) == pytest.approx(0.05)
    assert background_fraction(10) == pytest.approx(0.25)
    assert background_fraction(100) == 1.0
    hm_t = torch.zeros(1, 5, 10, 10)
    hm_t[:, 4] = 1
    hm_t[0, 0, 5, 5], hm_t[0, 4, 5, 5] = 1.0, 0.0
    paf_t = torch.zeros(1, 8, 10, 10)
    g = torch.Generator().manual_seed(0)
    m = pixel_mask(hm_t, paf_t, 0.0, g)
    assert m.sum() == 1 and m[0, 0, 5, 5] == 1
    assert pixel_mask(hm_t, paf_t, 1.0).sum() == 100
    # a prediction wrong only in the background costs nothing at fraction 0
    pred_hm = hm_t.clone()
    pred_hm[0, 0, 0, 0] = 1.0
    loss0, _ = kpnet_loss([(pred_hm, paf_t)], hm_t, paf_t, 0.0, generator=g)
    loss1, _ = kpnet_loss([(pred_hm, paf_t)], hm_t, paf_t, 1.0)
    assert float(loss0) == 0.0 and float(loss1) > 0
    # two stages: twice the loss
    loss2, _ = kpnet_loss([(pred_hm, paf_t)] * 2, hm_t, paf_t, 1.0)
    assert float(loss2) == pytest.approx(2 * float(loss1))


def test_one_training_step_lowers_the_loss():
    torch.manual_seed(0)
    net = build_model("star", head_c=16, refine_c=16, stages=2, head_blocks=1, refine_blocks=1,
                      stage_widths=((32,), (32,)), units=(2,))
    x = torch.randn(2, 3, 48, 64)
    hm_t = torch.zeros(2, 5, 6, 8)
    hm_t[:, 4] = 1
    hm_t[:, 0, 3, 4], hm_t[:, 4, 3, 4] = 1, 0
    paf_t = torch.zeros(2, 8, 6, 8)
    paf_t[:, 0, 3, 4:8] = 1
    opt = torch.optim.AdamW(net.parameters(), 1e-2)
    losses = []
    for _ in range(3):
        loss, _ = kpnet_loss(net(x), hm_t, paf_t, 1.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < losses[0]
