"""Precision chosen by the CPU / GPU, the device switch, CPU-tensor checkpoints, and the resume
contract (a checkpoint resumes with other data files and a new time limit, keeping the run)."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from recovery.kpnet import train as train_mod  # noqa: E402
from recovery.kpnet.train import (  # noqa: E402
    TrainConfig,
    Trainer,
    checkpoint_precision,
    choose_precision,
    config_for_resume,
    cpu_has_amx,
    resolve_device,
)

FLAGS_AMX = "processor\t: 0\nflags\t\t: fpu sse2 avx512f avx512_bf16 amx_bf16 amx_tile amx_int8\n"
FLAGS_NO_AMX = "processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f avx512bw avx512_vnni\n"


def tiny(data, out, **kw) -> TrainConfig:
    base = dict(model="star", epochs=1, epoch_size=4, batch=2, crop=(64, 96), input_hw=(96, 160),
                val_limit=2, seed=1, warmup_steps=1, stages=1, threads=1)
    base.update(kw)
    return TrainConfig(data=str(data), out=str(out), **base)


# ---------------------------------------------------------------- precision and device
def test_amx_is_read_from_the_cpu_flags():
    assert cpu_has_amx(FLAGS_AMX) == (True, "amx_bf16 in /proc/cpuinfo flags")
    assert cpu_has_amx(FLAGS_NO_AMX)[0] is False
    has, how = cpu_has_amx()  # this machine: whatever it is, it says how it knows
    assert has in (True, False, None) and how


def test_auto_precision_on_the_cpu_follows_amx():
    p = choose_precision("auto", "cpu", amx=(True, "test"))
    assert (p.autocast, p.channels_last, p.grad_scaler) == ("bf16", True, False)
    assert "AMX" in p.reason and "faster" in p.reason
    p = choose_precision("auto", "cpu", amx=(False, "test"))
    assert p.autocast == "fp32" and "no AMX" in p.reason and "slower" in p.reason
    assert choose_precision("auto", "cpu", amx=(None, "test")).autocast == "fp32"
    p = choose_precision("bf16", "cpu", channels_last=False, amx=(False, "test"))
    assert p.autocast == "bf16" and not p.channels_last and "no AMX" in p.reason
    assert choose_precision("fp32", "cpu", amx=(True, "test")).autocast == "fp32"
    assert p.label() == "bf16 autocast on cpu"
    with pytest.raises(ValueError, match="fp16"):
        choose_precision("fp16", "cpu", amx=(True, "test"))
    with pytest.raises(ValueError, match="precision"):
        choose_precision("int8", "cpu")


def test_auto_precision_on_cuda_is_bf16_where_supported_else_fp16_with_a_scaler():
    p = choose_precision("auto", "cuda", cuda_bf16=True)
    assert p.autocast == "bf16" and not p.grad_scaler
    p = choose_precision("auto", "cuda", cuda_bf16=False)
    assert p.autocast == "fp16" and p.grad_scaler and "GradScaler" in p.reason
    assert choose_precision("fp16", "cuda:1", cuda_bf16=True).grad_scaler
    with pytest.raises(ValueError, match="bf16"):
        choose_precision("bf16", "cuda", cuda_bf16=False)


def test_device_auto_is_cuda_only_when_available(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == "cpu" and resolve_device("cpu") == "cpu"
    with pytest.raises(ValueError, match="no CUDA"):
        resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == "cuda" and resolve_device("cuda:1") == "cuda:1"
    with pytest.raises(ValueError, match="device"):
        resolve_device("tpu")


def test_config_precision_switches(tmp_path):
    assert tiny("d.json", tmp_path, bf16=False).precision == "fp32"  # --no-bf16
    assert tiny("d.json", tmp_path).precision == "auto"
    with pytest.raises(ValueError, match="contradicts"):
        tiny("d.json", tmp_path, bf16=False, precision="bf16")
    with pytest.raises(ValueError, match="precision"):
        tiny("d.json", tmp_path, precision="half")
    with pytest.raises(ValueError, match="device"):
        tiny("d.json", tmp_path, device="gpu")


def test_precision_is_recorded_in_checkpoint_log_and_onnx(tiny_coco, tmp_path):
    pytest.importorskip("onnx")
    from recovery.kpnet.export import export_checkpoint

    t = Trainer(tiny(tiny_coco, tmp_path / "run", precision="fp32", device="cpu"))
    assert t.prec.autocast == "fp32" and t.device.type == "cpu"
    t.run(progress=False)
    ck = torch.load(tmp_path / "run" / "last.pt", map_location="cpu", weights_only=False)
    assert ck["precision"]["autocast"] == "fp32" and ck["precision"]["reason"]
    assert [s["precision"] for s in ck["segments"]] == ["fp32"]
    assert ck["segments"][0]["world_size"] == 1 and ck["segments"][0]["device"] == "cpu"
    assert ck["history"][-1]["precision"] == "fp32"
    log = json.loads((tmp_path / "run" / "log.json").read_text())
    assert log["precision"]["autocast"] == "fp32" and len(log["segments"]) == 1
    assert "precision" in (tmp_path / "run" / "log.csv").read_text().splitlines()[0]
    out = tmp_path / "m.onnx"
    export_checkpoint(tmp_path / "run" / "last.pt", out)
    meta = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"]
                                ).get_modelmeta().custom_metadata_map
    tc = json.loads(meta["train_config"])
    assert tc["precision"] == "fp32" and tc["device"] == "cpu" and tc["world_size"] == 1
    assert tc["precision_history"] == [{"from_epoch": 0, "precision": "fp32", "device": "cpu",
                                        "world_size": 1}]


def test_checkpoints_hold_cpu_tensors_and_load_with_map_location(tiny_coco, tmp_path,
                                                                 monkeypatch):
    t = Trainer(tiny(tiny_coco, tmp_path / "run", bf16=False))
    t.run(progress=False)
    state = t._state()

    def tensors(obj):
        if isinstance(obj, torch.Tensor):
            yield obj
        elif isinstance(obj, dict):
            for v in obj.values():
                yield from tensors(v)
        elif isinstance(obj, (list, tuple)):
            for v in obj:
                yield from tensors(v)

    found = list(tensors(state["model"])) + list(tensors(state["optimizer"]))
    assert found and all(x.device.type == "cpu" for x in found)
    seen = []
    real_load = torch.load

    def spy(*a, **kw):
        seen.append(kw.get("map_location"))
        return real_load(*a, **kw)

    monkeypatch.setattr(train_mod.torch, "load", spy)
    cfg2 = TrainConfig(**{**t.cfg.__dict__, "epochs": 2})
    Trainer(cfg2, resume=str(tmp_path / "run" / "last.pt"))
    assert seen == ["cpu"]  # a checkpoint of a CUDA run lands on the CPU first


# ---------------------------------------------------------------- the resume contract
def _second_set(tmp_path):
    from tests.recovery.kpnet.conftest import write_tiny_coco

    return write_tiny_coco(tmp_path / "coco2", n=5, seed=7)


def test_resume_with_new_data_val_and_time_limit_keeps_the_run(tiny_coco, tmp_path):
    run = tmp_path / "run"
    cfg = tiny(tiny_coco, run, val=str(tiny_coco), epochs=3, lr=1.5e-3, schedule="time",
               time_limit_min=30.0, bf16=False)
    t = Trainer(cfg)
    t.cfg.epochs = 1
    t.run(progress=False)
    ck_path = run / "last.pt"
    ck = torch.load(ck_path, map_location="cpu", weights_only=False)
    other = _second_set(tmp_path)
    # what `ugv-recovery train --resume last.pt --data other --val other --time-limit-min 45`
    # builds: the checkpoint's recipe with those three replaced
    given = TrainConfig(data=str(other), val=str(other), out="ignored", time_limit_min=45.0,
                        bf16=False)
    cfg2 = config_for_resume(ck_path, given, {"data", "val", "time_limit_min"})
    assert cfg2.data == str(other) and cfg2.val == str(other) and cfg2.time_limit_min == 45.0
    assert (cfg2.model, cfg2.stages, cfg2.lr, cfg2.schedule) == ("star", 1, 1.5e-3, "time")
    assert cfg2.epochs == 1 and cfg2.out == str(run) and cfg2.init is None
    cfg2.epochs = 2
    t2 = Trainer(cfg2, resume=str(ck_path))
    assert len(t2.train_ds) == 5 and len(t2.val_ds) == 5
    assert (t2.epoch, t2.step, t2.elapsed) == (1, 2, ck["elapsed_s"])
    for name, value in ck["model"].items():
        assert torch.equal(value, t2.model.state_dict()[name]), name
    s_old, s_new = ck["optimizer"]["state"], t2.opt.state_dict()["state"]
    assert s_old.keys() == s_new.keys() and s_old
    for k in s_old:
        assert torch.equal(s_old[k]["exp_avg"], s_new[k]["exp_avg"])
    assert t2.lr_at(t2.step) == pytest.approx(  # the time schedule now runs over 45 minutes
        1.5e-3 * (0.01 + 0.99 * 0.5 * (1 + np.cos(np.pi * ck["elapsed_s"] / (45 * 60)))))
    t2.run(progress=False)
    log = json.loads((run / "log.json").read_text())
    assert [r["epoch"] for r in log["epochs"]] == [1, 2] and log["epochs"][1]["steps"] == 4
    assert log["epochs"][1]["elapsed_min"] >= log["epochs"][0]["elapsed_min"]
    segs = log["segments"]
    assert [s["from_epoch"] for s in segs] == [0, 1]
    assert segs[1]["data"] == [str(other)] and segs[1]["time_limit_min"] == 45.0
    assert segs[1]["resumed_from"] == str(ck_path)
    with pytest.raises(ValueError, match="optimizer|sgd"):
        Trainer(TrainConfig(**{**cfg2.__dict__, "optimizer": "sgd"}), resume=str(ck_path))


def test_resume_with_another_recipe_warns(tiny_coco, tmp_path, caplog):
    """Trainer(cfg, resume=...) takes cfg as given: a recipe other than the checkpoint's (a
    config built from defaults, say) is named in a warning."""
    t = Trainer(tiny(tiny_coco, tmp_path / "run", lr=1.5e-3, bg_start=1.0, bg_step=0.0))
    t.run(progress=False)
    fresh = tiny(tiny_coco, tmp_path / "run", epochs=2)  # defaults: lr None, bg 0.05 + 0.02
    with caplog.at_level("WARNING", logger="recovery.kpnet.train"):
        Trainer(fresh, resume=str(tmp_path / "run" / "last.pt"))
    msg = " ".join(r.getMessage() for r in caplog.records if r.levelname == "WARNING")
    assert "lr 0.0015 -> None" in msg and "bg_start 1.0 -> 0.05" in msg and "epochs" not in msg
    caplog.clear()
    kept = config_for_resume(tmp_path / "run" / "last.pt", fresh, {"epochs"})
    with caplog.at_level("WARNING", logger="recovery.kpnet.train"):
        Trainer(kept, resume=str(tmp_path / "run" / "last.pt"))
    assert not [r for r in caplog.records if r.levelname == "WARNING"]


def test_a_recipe_field_newer_than_the_checkpoint_is_logged(tiny_coco, tmp_path, caplog):
    """A checkpoint written before the photometric option existed resumes with the given mode,
    and the log says so (it changes what the network sees)."""
    t = Trainer(tiny(tiny_coco, tmp_path / "run"))
    t.run(progress=False)
    ck = torch.load(tmp_path / "run" / "last.pt", map_location="cpu", weights_only=False)
    del ck["config"]["photometric"]
    torch.save(ck, tmp_path / "run" / "last.pt")
    with caplog.at_level("INFO", logger="recovery.kpnet.train"):
        Trainer(tiny(tiny_coco, tmp_path / "run", epochs=2), resume=str(tmp_path / "run" /
                                                                        "last.pt"))
    assert "did not have, as given: photometric 'camera'" in caplog.text


def test_a_checkpoint_of_the_previous_code_still_resumes(tiny_coco, tmp_path):
    """The background runs' checkpoints have no precision, segments, scaler, nor the config
    fields added since (images, precision, device, ddp): they resume, inferred as bf16."""
    t = Trainer(tiny(tiny_coco, tmp_path / "run"))
    t.run(progress=False)
    ck = torch.load(tmp_path / "run" / "last.pt", map_location="cpu", weights_only=False)
    for k in ("precision", "segments", "scaler"):
        del ck[k]
    for k in ("images", "precision", "device", "ddp"):
        del ck["config"][k]
    ck["config"]["init"] = "runs/init/star_shipped.pt"  # the background run started from one
    old = tmp_path / "old" / "last.pt"
    old.parent.mkdir()
    torch.save(ck, old)
    assert checkpoint_precision(ck)["precision"] == "bf16"  # the old default
    given = TrainConfig(data=str(tiny_coco), out="x", bf16=False)
    cfg = config_for_resume(old, given, {"data"})
    assert cfg.out == str(old.parent) and cfg.init is None and cfg.precision == "fp32"
    cfg.epochs = 2
    t2 = Trainer(cfg, resume=str(old))
    assert t2.epoch == 1 and [s["precision"] for s in t2.segments] == ["bf16", "fp32"]
    assert t2.segments[0]["init"] == "runs/init/star_shipped.pt"
    t2.run(progress=False)
    assert len(t2.history) == 2


def test_cli_resume_keeps_the_recipe_and_takes_the_options_given(tiny_coco, tmp_path):
    from recovery.cli import main

    run = tmp_path / "run"
    common = ["--model", "star", "--stages", "1", "--epoch-size", "4", "--batch", "2",
              "--crop", "64x96", "--input", "96x160", "--val-limit", "2", "--threads", "1",
              "--no-progress", "--lr", "1e-3", "--precision", "fp32"]
    assert main(["train", "--data", str(tiny_coco), "--out", str(run), "--epochs", "1",
                 *common]) == 0
    other = _second_set(tmp_path)
    # no --model/--stages/--lr/--out: the checkpoint's; --data, --epochs, the limit and a new
    # augmentation (--enlarge): given
    assert main(["train", "--resume", str(run / "last.pt"), "--data", str(other),
                 "--epochs", "2", "--time-limit-min", "60", "--threads", "1",
                 "--enlarge", "0.3", "--no-progress"]) == 0
    ck = torch.load(run / "last.pt", map_location="cpu", weights_only=False)
    assert ck["epoch"] == 2 and ck["step"] == 4
    c = ck["config"]
    assert (c["model"], c["stages"], c["lr"], c["crop"]) == ("star", 1, 1e-3, (64, 96))
    assert c["data"] == (str(other),) and c["time_limit_min"] == 60.0
    assert (c["enlarge"], c["shrink"]) == (0.3, 0.0)
    assert [s["data"] for s in ck["segments"]] == [[str(tiny_coco)], [str(other)]]
    assert main(["train", "--out", str(run)]) == 2  # --data is needed without --resume
    assert main(["train", "--resume", str(run / "last.pt"), "--init", str(run / "last.pt")]) == 2


def test_cli_bad_recipe_value_is_a_clear_error(tiny_coco, tmp_path, capsys):
    from recovery.cli import main

    assert main(["train", "--data", str(tiny_coco), "--out", str(tmp_path / "r"),
                 "--plate-mix", "1.5"]) == 2
    assert "plate_mix must be in [0, 1], got 1.5" in capsys.readouterr().err
    assert main(["train", "--data", str(tiny_coco), "--out", str(tmp_path / "r"),
                 "--hue-spin", "-0.2"]) == 2
    assert "hue_spin must be in [0, 1], got -0.2" in capsys.readouterr().err
    assert main(["train", "--data", str(tiny_coco), "--out", str(tmp_path / "r"),
                 "--enlarge", "2"]) == 2
    assert "enlarge_prob must be in [0, 1], got 2.0" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
