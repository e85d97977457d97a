"""A fine-tune (``init``) starts from the checkpoint's weights *and* its recipe: architecture,
sizes, targets and augmentation come from the checkpoint unless given; the optimizer, schedule,
budget and seed start afresh (recovery.kpnet.train.config_for_init, ``train --init``)."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from recovery.kpnet.model import UGVKPNet, spec_for, widen  # noqa: E402
from recovery.kpnet.train import TrainConfig, Trainer, config_for_init  # noqa: E402

#: a recipe unlike TrainConfig's defaults in every field a fine-tune keeps
RECIPE = dict(model="star", stages=1, width=1.5, crop=(64, 96), input_hw=(96, 160),
              target_kind="gaussian", sigma=3.0, paf_width=4.0, bg_start=1.0, bg_step=0.0,
              plate_mix=0.1, photometric="basic", squash=0.2, shrink=0.3, enlarge=0.4)


@pytest.fixture(scope="module")
def trained(tiny_coco, tmp_path_factory):
    """A checkpoint of one tiny epoch with :data:`RECIPE`, lr 1e-3 and seed 1."""
    out = tmp_path_factory.mktemp("run")
    Trainer(TrainConfig(data=str(tiny_coco), out=str(out), epochs=1, epoch_size=4, batch=2,
                        lr=1e-3, seed=1, warmup_steps=1, val_limit=0, threads=1,
                        **RECIPE)).run(progress=False)
    return out / "last.pt"


def test_the_checkpoints_recipe_and_the_given_schedule(tiny_coco, tmp_path, trained, caplog):
    given = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "ft"), epochs=2, lr=2e-4,
                        seed=9)
    with caplog.at_level("INFO", logger="recovery.kpnet.train"):
        cfg = config_for_init(trained, given, {"data", "out", "epochs", "lr", "seed"})
    for k, v in RECIPE.items():
        assert getattr(cfg, k) == v, k
    assert (cfg.lr, cfg.epochs, cfg.seed, cfg.init) == (2e-4, 2, 9, str(trained))
    assert cfg.warmup_steps == given.warmup_steps and cfg.val_limit == given.val_limit
    assert "with its recipe" in caplog.text
    t = Trainer(cfg)   # the weights load into the network the recipe builds
    for name, value in t.model.state_dict().items():
        ref = torch.load(trained, map_location="cpu", weights_only=False)["model"][name]
        assert torch.equal(value, ref), name
    assert t.epoch == 0 and t.step == 0 and not t.history


def test_a_recipe_field_given_replaces_the_checkpoints_and_is_logged(tiny_coco, tmp_path,
                                                                     trained, caplog):
    given = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "ft"), crop=(48, 80))
    with caplog.at_level("INFO", logger="recovery.kpnet.train"):
        cfg = config_for_init(trained, given, {"data", "out", "crop"})
    assert cfg.crop == (48, 80) and cfg.target_kind == "gaussian"
    assert "crop (64, 96) -> (48, 80)" in caplog.text


def test_another_architecture_given_is_refused_by_name(tiny_coco, tmp_path, trained):
    given = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "ft"), model="star", width=1.0)
    with pytest.raises(ValueError, match=r"width = 1.0 \(the checkpoint's: 1.5\) build: its "
                                         r"weights cannot load; leave these options out"):
        config_for_init(trained, given, {"data", "out", "model", "width"})
    same = config_for_init(trained, given, {"data", "out", "model"})   # width not given
    assert same.width == 1.5


def test_a_checkpoint_without_a_config_gives_its_architecture(tiny_coco, tmp_path):
    """Weights and a spec only (converted from ONNX, or made by hand): the architecture comes
    from the spec, the rest from the config given."""
    model = UGVKPNet(widen(spec_for("star", stages=1), 1.5))
    path = tmp_path / "bare.pt"
    torch.save({"model": model.state_dict(), "spec": model.spec.to_dict()}, path)
    given = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "ft"), crop=(64, 96),
                        input_hw=(96, 160))
    cfg = config_for_init(path, given, {"data", "out"})
    assert (cfg.model, cfg.stages, cfg.width) == ("star", 1, 1.5)
    assert cfg.spec() == model.spec
    assert cfg.crop == (64, 96)   # nothing to take from the checkpoint: as given


def test_not_a_checkpoint_or_missing(tiny_coco, tmp_path):
    given = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "ft"))
    bad = tmp_path / "bad.pt"
    torch.save({"weights": 1}, bad)
    with pytest.raises(ValueError, match="not a UGV-KPNet checkpoint"):
        config_for_init(bad, given)
    with pytest.raises(FileNotFoundError, match="not found"):
        config_for_init(tmp_path / "nothing.pt", given)
    with pytest.raises(ValueError, match="not TrainConfig fields"):
        config_for_init(bad, given, {"no_such_field"})


def test_cli_init_takes_the_recipe_and_names_bad_files(tiny_coco, tmp_path, trained, capsys):
    from recovery.cli import main

    out = tmp_path / "ft"
    # no --model / --width / --stages / --crop / --input / --target: the checkpoint's
    assert main(["train", "--init", str(trained), "--data", str(tiny_coco), "--out", str(out),
                 "--epochs", "1", "--epoch-size", "4", "--batch", "2", "--val-limit", "0",
                 "--lr", "1e-4", "--threads", "1", "--precision", "fp32",
                 "--no-progress"]) == 0
    c = torch.load(out / "last.pt", map_location="cpu", weights_only=False)["config"]
    for k, v in RECIPE.items():
        assert c[k] == v, k
    assert (c["lr"], c["init"]) == (1e-4, str(trained))
    capsys.readouterr()
    assert main(["train", "--init", str(tmp_path / "none.pt"), "--data", str(tiny_coco),
                 "--out", str(tmp_path / "x")]) == 2
    assert "none.pt not found" in capsys.readouterr().err
    assert main(["train", "--init", str(trained), "--data", str(tiny_coco), "--out",
                 str(tmp_path / "y"), "--width", "2"]) == 2
    assert "width = 2.0 (the checkpoint's: 1.5) build" in capsys.readouterr().err


def test_the_shipped_checkpoints_start_a_fine_tune(tiny_coco, tmp_path):
    """star-dr's config says stages None (the default, 2): --stages 2 builds the same network;
    the wide one trained on a time schedule: a fine-tune gets the schedule it is given."""
    from pathlib import Path

    ckpts = Path(__file__).resolve().parents[3] / "recovery" / "data" / "checkpoints"
    given = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "ft"), stages=2, epochs=3)
    cfg = config_for_init(ckpts / "ugv_kpnet_star_dr.pt", given, {"data", "out", "stages"})
    assert (cfg.model, cfg.stages, cfg.crop) == ("star", 2, (192, 320))
    wide = config_for_init(ckpts / "ugv_kpnet_star_dr_wide.pt", given, {"data", "out"})
    assert (wide.width, wide.schedule, wide.time_limit_min, wide.epochs) == (1.5, "steps",
                                                                             None, 3)


def test_a_width_whose_ratio_does_not_rebuild_the_network_is_found(tiny_coco, tmp_path):
    """x 1.3 rounds the stem to 32 channels (ratio 1.33, which rounds other widths otherwise):
    a checkpoint without a config still gives a width that builds its network."""
    model = UGVKPNet(widen(spec_for("star", stages=1), 1.3))
    path = tmp_path / "w13.pt"
    torch.save({"model": model.state_dict(), "spec": model.spec.to_dict()}, path)
    given = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "ft"))
    assert config_for_init(path, given, {"data", "out"}).spec() == model.spec


def test_a_file_that_is_not_a_pytorch_checkpoint_is_named(tiny_coco, tmp_path):
    text = tmp_path / "model.onnx"
    text.write_text("not a checkpoint")
    given = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "ft"))
    with pytest.raises(ValueError, match="is not a PyTorch checkpoint.*from_onnx"):
        config_for_init(text, given)


def test_budget_defaults_unlike_the_checkpoints_are_named(tiny_coco, tmp_path, trained, caplog):
    """A restart from a long run's weights that leaves out --epoch-size / --val-limit gets
    the defaults; the log says so, with the checkpoint's values beside them."""
    given = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "ft"), epochs=3)
    with caplog.at_level("INFO", logger="recovery.kpnet.train"):
        config_for_init(trained, given, {"data", "out", "epochs"})
    line = next(r.message for r in caplog.records if "start afresh" in r.message)
    assert "epoch_size None (4)" in line and "val_limit 100 (0)" in line
    assert "batch 16 (2)" in line and "lr None (0.001)" in line
    assert "epochs" not in line and "seed" not in line   # given / expected to differ
    caplog.clear()
    same = TrainConfig(data=str(tiny_coco), out=str(tmp_path / "ft2"), epochs=1, epoch_size=4,
                       batch=2, lr=1e-3, warmup_steps=1, val_limit=0)
    with caplog.at_level("INFO", logger="recovery.kpnet.train"):
        config_for_init(trained, same, {"data", "out", "epochs", "epoch_size", "batch", "lr",
                                        "warmup_steps", "val_limit"})
    assert "start afresh" not in caplog.text
