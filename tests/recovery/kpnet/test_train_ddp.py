"""DistributedDataParallel training: the per-step split of the samples, and two gloo processes on
the CPU under torchrun (the same weights on both ranks, rank 0 alone writes, its checkpoint
resumes in a single process)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")
dist = pytest.importorskip("torch.distributed")

from recovery.kpnet.distributed import DistEnv, Sync, backend_for, shard_steps  # noqa: E402
from recovery.kpnet.train import TrainConfig, Trainer, config_for_resume  # noqa: E402
from recovery.kpnet.train_ddp import cli_args  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
needs_gloo = pytest.mark.skipif(not (dist.is_available() and dist.is_gloo_available()),
                                reason="torch.distributed with gloo is not available")


def test_shards_of_each_step_make_up_the_single_process_step():
    idx = np.random.default_rng(0).permutation(50)
    batch, world = 8, 2
    shards = [shard_steps(idx, batch, r, world) for r in range(world)]
    assert all(len(s) == 48 // world for s in shards)  # the partial last batch is dropped
    for step in range(6):
        per = batch // world
        joined = np.concatenate([s[step * per:(step + 1) * per] for s in shards])
        assert np.array_equal(joined, idx[step * batch:(step + 1) * batch])
    assert np.array_equal(shard_steps(idx, 8, 0, 1), idx[:48])
    with pytest.raises(ValueError, match="multiple"):
        shard_steps(idx, 6, 0, 4)


def test_epoch_sample_set_matches_the_single_process_run(tiny_coco, tmp_path):
    cfg = TrainConfig(data=str(tiny_coco), out=str(tmp_path), model="star", stages=1,
                      epoch_size=5, batch=2, threads=1)
    t = Trainer(cfg)
    for epoch in range(3):
        idx = t.epoch_indices(epoch)[:t.steps_per_epoch * cfg.batch]
        both = np.sort(np.concatenate([shard_steps(idx, cfg.batch, r, 2) for r in range(2)]))
        assert np.array_equal(both, np.sort(idx))


def test_torchrun_environment_and_backend():
    assert DistEnv.from_env({}) is None
    env = DistEnv.from_env({"RANK": "1", "WORLD_SIZE": "2", "LOCAL_RANK": "1"})
    assert env == DistEnv(1, 2, 1)
    with pytest.raises(ValueError, match="LOCAL_RANK"):
        DistEnv.from_env({"RANK": "0", "WORLD_SIZE": "2"})
    with pytest.raises(ValueError, match="inconsistent"):
        DistEnv.from_env({"RANK": "2", "WORLD_SIZE": "2", "LOCAL_RANK": "0"})
    assert backend_for("cuda:0") == "nccl" and backend_for("cpu") == "gloo"
    s = Sync(None, "cpu")  # a single process: every collective is the identity
    assert (s.rank, s.world_size, s.is_main, s.active) == (0, 1, True, False)
    assert s.step_stats(1.0, 2.0, 3.0, 4.0) == (1.0, 2.0, 3.0, 4.0)
    assert s.broadcast_float(None) is None and s.max_divergence(torch.nn.Linear(2, 2)) == 0.0


def test_ddp_needs_torchrun(tiny_coco, tmp_path, monkeypatch):
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(k, raising=False)
    with pytest.raises(ValueError, match="torchrun"):
        Trainer(TrainConfig(data=str(tiny_coco), out=str(tmp_path), model="star", ddp=True))
    from recovery.cli import main

    assert main(["train", "--ddp", "--data", str(tiny_coco), "--out", str(tmp_path)]) == 2
    monkeypatch.setenv("WORLD_SIZE", "2")
    assert main(["train", "--data", str(tiny_coco), "--out", str(tmp_path)]) == 2
    assert cli_args(["--data", "a", "-v", "--log-level", "debug"], "1") == [
        "-v", "--log-level", "debug", "train", "--data", "a", "--ddp"]
    assert cli_args(["--data", "a"], "1") == ["--quiet", "train", "--data", "a", "--ddp"]
    assert cli_args(["--ddp"], "0") == ["train", "--ddp"]


_SCRIPT = """
import sys, torch
from recovery.kpnet.train import TrainConfig, Trainer
data, out = sys.argv[1], sys.argv[2]
cfg = TrainConfig(data=data, val=data, out=out, model="star", stages=1, epochs=2, epoch_size=4,
                  batch=2, crop=(64, 96), input_hw=(96, 160), val_limit=2, seed=1,
                  warmup_steps=1, threads=1, ddp=True, schedule="time", time_limit_min=30.0,
                  optimizer=sys.argv[3])
t = Trainer(cfg)
t.run(progress=False)
torch.save({k: v.detach().clone() for k, v in t.model.state_dict().items()},
           f"{out}_rank{t.sync.rank}.pt")
torch.distributed.destroy_process_group()
"""


def _torchrun(args, tmp_path, timeout=240):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(k, None)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone",
           "--nproc_per_node", "2", *args]
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


@needs_gloo
def test_two_gloo_processes_train_the_same_weights(tiny_coco, tmp_path):
    script = tmp_path / "ddp_run.py"
    script.write_text(textwrap.dedent(_SCRIPT))
    out = tmp_path / "run"
    # the time schedule: the learning rate follows the clock, so only one clock keeps them equal
    _torchrun([str(script), str(tiny_coco), str(out), "adamw"], tmp_path)
    w0 = torch.load(f"{out}_rank0.pt", weights_only=True)
    w1 = torch.load(f"{out}_rank1.pt", weights_only=True)
    assert w0.keys() == w1.keys()
    for k in w0:  # bit for bit: one gradient, one learning rate (rank 0's clock), one BN
        assert torch.equal(w0[k], w1[k]), k
    ck = torch.load(out / "last.pt", map_location="cpu", weights_only=False)
    for k in w0:
        assert torch.equal(w0[k], ck["model"][k]), k
    assert ck["epoch"] == 2 and ck["step"] == 4  # the single-process run's steps
    assert ck["segments"][-1]["world_size"] == 2
    assert sorted(p.name for p in out.iterdir()) == ["best.pt", "last.pt", "log.csv", "log.json"]


@needs_gloo
def test_ddp_cli_run_resumes_in_one_process(tiny_coco, tmp_path):
    out = tmp_path / "run"
    r = _torchrun(["-m", "recovery.kpnet.train_ddp", "--data", str(tiny_coco), "--val",
                   str(tiny_coco), "--out", str(out), "--model", "star", "--stages", "1",
                   "--epochs", "1", "--epoch-size", "4", "--batch", "2", "--crop", "64x96",
                   "--input", "96x160", "--val-limit", "2", "--threads", "1",
                   "--no-progress"], tmp_path)
    assert r.stdout.count('"world_size": 2') == 1  # rank 0 alone prints the last row
    log = json.loads((out / "log.json").read_text())
    assert log["epochs"][-1]["world_size"] == 2 and log["segments"][0]["world_size"] == 2
    # rank 0's checkpoint continues here, in one process
    given = TrainConfig(data=str(tiny_coco), out=str(out), threads=1)
    cfg = config_for_resume(out / "last.pt", given, {"data"})
    cfg.epochs = 2
    t = Trainer(cfg, resume=str(out / "last.pt"))
    assert (t.epoch, t.step, t.sync.world_size) == (1, 2, 1)
    t.run(progress=False)
    assert [s["world_size"] for s in t.segments] == [2, 1] and t.step == 4
