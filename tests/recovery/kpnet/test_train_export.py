"""Dataset samples from a COCO file, a tiny resumable training run (its export: test_export.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from recovery.kpnet.augment import AugmentSpec, apply_affine  # noqa: E402
from recovery.kpnet.dataset import KeypointDataset, samples_from_coco  # noqa: E402
from recovery.kpnet.targets import TargetSpec  # noqa: E402
from recovery.kpnet.train import TrainConfig, Trainer, decode_peaks, interleave  # noqa: E402


def test_dataset_crop_keeps_corners_on_their_targets(tiny_coco):
    samples = samples_from_coco(tiny_coco)
    assert len(samples) == 6 and samples[0].heat[0].all()
    ds = KeypointDataset(samples, AugmentSpec(crop=(160, 256)), TargetSpec(), seed=3)
    for i in range(3):
        x, hm, paf, info = ds.load(i)
        assert x.shape == (3, 160, 256) and hm.shape == (5, 20, 32) and paf.shape == (8, 20, 32)
        pts = apply_affine(info["affine"], samples[i].corners[0])
        for c in range(4):
            x_, y_ = pts[c]
            if 0 <= x_ < 256 and 0 <= y_ < 160:  # the target's maximum is at the corner
                iy, ix = np.unravel_index(np.argmax(hm[c]), hm[c].shape)
                assert abs((ix + 0.5) * 8 - 0.5 - x_) <= 8 and abs((iy + 0.5) * 8 - 0.5 - y_) <= 8
    # deterministic per (seed, epoch, index); another epoch gives another crop
    a = ds.load(1)[0]
    assert np.array_equal(a, ds.load(1)[0])
    ds.set_epoch(1)
    assert not np.array_equal(a, ds.load(1)[0])


def test_whole_frame_validation_input_is_the_letterbox(tiny_coco):
    samples = samples_from_coco(tiny_coco)
    ds = KeypointDataset(samples, AugmentSpec(crop=None, enabled=False), TargetSpec())
    x, hm, _, info = ds.load(0)
    assert x.shape == (3, 360, 640)
    np.testing.assert_allclose(info["affine"], [[1, 0, 0], [0, 1, 0]], atol=1e-9)
    peaks = decode_peaks(hm, floor=0.0)  # decoding the target itself: corners within 1 px
    err = np.hypot(*(peaks[:, :2] - samples[0].corners[0]).T)
    assert np.all(err < 1.0)


def test_interleave_takes_the_lists_in_turn():
    assert interleave([[1, 2, 3], ["a"], [10, 20]]) == [1, "a", 10, 2, 20, 3]
    assert interleave([]) == [] and interleave([[], [5]]) == [5]


def test_several_validation_files_are_interleaved(tiny_coco, tmp_path):
    """--val A B: the validation set holds both files' frames in turn (so the first val_limit
    frames draw on each); the checkpoint records both and a resume reads them again."""
    doc = json.loads(tiny_coco.read_text())
    doc["images"] = doc["images"][:2]
    keep = {im["id"] for im in doc["images"]}
    doc["annotations"] = [a for a in doc["annotations"] if a["image_id"] in keep]
    for im in doc["images"]:
        im["file_name"] = str((tiny_coco.parent / im["file_name"]).resolve())
    two = tmp_path / "two.json"
    two.write_text(json.dumps(doc))
    cfg = TrainConfig(data=str(tiny_coco), val=[str(tiny_coco), str(two)],
                      out=str(tmp_path / "run"), model="star", epochs=1, epoch_size=2, batch=2,
                      crop=(64, 96), input_hw=(96, 160), val_limit=4, seed=1, warmup_steps=1,
                      stages=1, threads=1)
    assert cfg.val == (str(tiny_coco), str(two))
    assert TrainConfig(data=str(tiny_coco), val=[str(two)], out="x").val == str(two)
    t = Trainer(cfg)
    a, b = samples_from_coco(tiny_coco), samples_from_coco(two)
    assert [s.path for s in t.val_ds.samples] == [s.path for s in interleave([a, b])]
    assert len(t.val_ds.samples) == 8
    t.run(progress=False)
    ck = torch.load(str(tmp_path / "run" / "last.pt"), map_location="cpu", weights_only=False)
    assert tuple(ck["config"]["val"]) == cfg.val
    assert ck["segments"][-1]["val"] == [str(tiny_coco), str(two)]


def test_a_wider_network_trains_and_its_checkpoint_keeps_the_width(tiny_coco, tmp_path, capsys):
    """--width 1.5: every channel width x 1.5 (more parameters, the same outputs); the
    checkpoint's spec says so, a resume at another width is refused, a bad width is a clear
    error of the CLI."""
    base = dict(data=str(tiny_coco), model="star", epochs=1, epoch_size=2, batch=2,
                crop=(64, 96), input_hw=(96, 160), val_limit=2, seed=1, warmup_steps=1,
                stages=1, threads=1)
    cfg = TrainConfig(out=str(tmp_path / "wide"), width=1.5, **base)
    assert cfg.spec().stage_widths == ((96,), (144,), (192,), (192,))
    Trainer(cfg).run(progress=False)
    ck = torch.load(str(tmp_path / "wide" / "last.pt"), map_location="cpu", weights_only=False)
    assert ck["spec"]["stage_widths"] == [[96], [144], [192], [192]]
    assert ck["config"]["width"] == 1.5
    narrow = TrainConfig(out=str(tmp_path / "wide"), **base)
    with pytest.raises(ValueError, match="another architecture"):
        Trainer(narrow, resume=str(tmp_path / "wide" / "last.pt"))
    with pytest.raises(ValueError, match="width factor must be a positive number"):
        TrainConfig(out=str(tmp_path / "bad"), width=0.0, **base)
    from recovery.cli import main
    assert main(["train", "--data", str(tiny_coco), "--out", str(tmp_path / "bad"),
                 "--width", "-1"]) == 2
    assert "width factor must be a positive number" in capsys.readouterr().err


def test_an_out_that_is_a_file_is_a_clear_error(tiny_coco, tmp_path, capsys):
    from recovery.cli import main
    (tmp_path / "a_file").write_text("")
    assert main(["train", "--data", str(tiny_coco), "--out", str(tmp_path / "a_file")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_tiny_training_run_resumes(tiny_coco, tmp_path):
    cfg = TrainConfig(data=str(tiny_coco), val=str(tiny_coco), out=str(tmp_path / "run"),
                      model="star", epochs=2, epoch_size=4, batch=2, crop=(64, 96),
                      input_hw=(96, 160), val_limit=2, seed=1, warmup_steps=1, stages=1,
                      threads=1)
    t = Trainer(cfg)
    t.cfg.epochs = 1
    t.run(progress=False)
    assert (tmp_path / "run" / "last.pt").exists() and len(t.history) == 1
    cfg2 = TrainConfig(**{**cfg.__dict__, "epochs": 2})
    t2 = Trainer(cfg2, resume=str(tmp_path / "run" / "last.pt"))
    assert t2.epoch == 1 and t2.step == 2
    t2.run(progress=False)
    log = json.loads((tmp_path / "run" / "log.json").read_text())
    assert [r["epoch"] for r in log["epochs"]] == [1, 2]
    assert (tmp_path / "run" / "log.csv").read_text().count("\n") == 3
    assert np.isfinite(log["epochs"][-1]["val_loss"])


def test_init_starts_a_fresh_run_from_the_weights(tiny_coco, tmp_path):
    base = dict(val=None, model="star", epoch_size=4, batch=2, crop=(64, 96),
                input_hw=(96, 160), seed=1, warmup_steps=1, stages=1, threads=1)
    t = Trainer(TrainConfig(data=str(tiny_coco), out=str(tmp_path / "a"), epochs=1, **base))
    t.run(progress=False)
    ck = str(tmp_path / "a" / "last.pt")
    # two files concatenated; weights from the first run, optimizer and schedule afresh
    cfg = TrainConfig(data=[str(tiny_coco), str(tiny_coco)], out=str(tmp_path / "b"), epochs=1,
                      init=ck, **base)
    t2 = Trainer(cfg)
    assert len(t2.train_ds) == 2 * len(t.train_ds)
    assert t2.epoch == 0 and t2.step == 0 and t2.elapsed == 0.0 and not t2.history
    for name, value in t.model.state_dict().items():
        assert torch.equal(value, t2.model.state_dict()[name]), name
    with pytest.raises(ValueError, match="either resume"):
        Trainer(cfg, resume=ck)
    with pytest.raises(ValueError, match="another architecture"):
        Trainer(TrainConfig(**{**cfg.__dict__, "stages": 2, "out": str(tmp_path / "c")}))


def test_fresh_heads_keep_the_backbone_and_renew_the_prediction_stages(tiny_coco, tmp_path):
    """init + fresh_heads: every backbone tensor is the checkpoint's, the prediction stages'
    weights are new (another target kind trains from the same features)."""
    from recovery.kpnet.model import PREDICTION_MODULES

    base = dict(val=None, model="star", epoch_size=4, batch=2, crop=(64, 96),
                input_hw=(96, 160), seed=1, warmup_steps=1, stages=2, threads=1)
    t = Trainer(TrainConfig(data=str(tiny_coco), out=str(tmp_path / "a"), epochs=1, **base))
    t.run(progress=False)
    ck = str(tmp_path / "a" / "last.pt")
    t2 = Trainer(TrainConfig(data=str(tiny_coco), out=str(tmp_path / "b"), epochs=1, init=ck,
                             fresh_heads=True, target_kind="gaussian", **{**base, "seed": 2}))
    old, new = t.model.state_dict(), t2.model.state_dict()
    heads = [k for k in new if k.split(".", 1)[0] in PREDICTION_MODULES]
    assert heads and len(heads) < len(new)
    for name, value in new.items():
        if name in heads:
            continue
        assert torch.equal(value, old[name]), name
    assert not all(torch.equal(new[k], old[k]) for k in heads
                   if new[k].is_floating_point() and new[k].numel() > 1)
    t2.run(progress=False)
    with pytest.raises(ValueError, match="fresh_heads needs init"):
        TrainConfig(data=str(tiny_coco), out=str(tmp_path / "c"), fresh_heads=True)


def test_training_is_deterministic_for_a_seed(tiny_coco, tmp_path):
    def run(folder):
        cfg = TrainConfig(data=str(tiny_coco), out=str(tmp_path / folder), model="star",
                          epochs=1, epoch_size=4, batch=2, crop=(64, 96), seed=5,
                          warmup_steps=1, stages=1, bf16=False, threads=1)
        t = Trainer(cfg)
        t.run(progress=False)
        return t.history[-1]["train_loss"]
    assert run("a") == pytest.approx(run("b"), rel=1e-6)


def test_plate_mixing_puts_another_frames_plate_on_the_quad_front_on_front(tiny_coco):
    """Each tiny frame marks its k1 corner red; a mixed frame shows the donor's red k1 mark at
    its own k1 corner (the donor's front on the front), and nothing changes outside the quad."""
    import cv2

    samples = samples_from_coco(tiny_coco)
    assert all(v.all() for v in samples[0].visible)
    ds = KeypointDataset(samples, AugmentSpec(crop=(160, 256), plate_mix=1.0), TargetSpec())
    img = cv2.imread(str(samples[0].path))
    out = ds.mix_plate(img, samples[0], np.random.default_rng(4))
    np.testing.assert_array_equal(out, ds.mix_plate(img, samples[0], np.random.default_rng(4)))
    q = samples[0].corners[0]
    inside = np.zeros(img.shape[:2], np.uint8)
    cv2.fillPoly(inside, [np.round(q).astype(np.int32)], 1)
    near = cv2.dilate(inside, np.ones((5, 5), np.uint8)) > 0
    assert np.array_equal(out[~near], img[~near])
    assert not np.array_equal(out[inside > 0], img[inside > 0])
    red = (out[..., 2] > 200) & (out[..., 1] < 60) & (inside > 0)
    ys, xs = np.nonzero(red)
    d = np.hypot(xs[:, None] - q[:, 0], ys[:, None] - q[:, 1])   # (red pixels, 4 corners)
    assert (d[:, 0] < 9).sum() >= 5 and (d[:, 1:] < 9).sum() == 0


def test_plate_mixing_leaves_a_frame_without_a_fully_visible_ugv_alone(tiny_coco):
    import dataclasses

    import cv2

    samples = samples_from_coco(tiny_coco)
    hidden = dataclasses.replace(samples[0], visible=(np.array([True, True, False, True]),))
    ds = KeypointDataset([hidden] + samples[1:], AugmentSpec(plate_mix=1.0), TargetSpec())
    img = cv2.imread(str(hidden.path))
    assert ds.mix_plate(img, hidden, np.random.default_rng(0)) is img
    with pytest.raises(ValueError, match="plate_mix"):
        AugmentSpec(plate_mix=1.5)
    with pytest.raises(ValueError, match="plate_mix"):
        TrainConfig(data=str(tiny_coco), out="x", plate_mix=-0.1)
