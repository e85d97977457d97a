"""Multi-process training (DistributedDataParallel) for :mod:`recovery.kpnet.train`.

Launch with torchrun, which sets RANK, WORLD_SIZE and LOCAL_RANK (and MASTER_ADDR/PORT)::

    torchrun --nproc_per_node 2 -m recovery.kpnet.train_ddp --data ... --out ...
    torchrun --nproc_per_node 2 -m recovery train --ddp --data ... --out ...

The backend is NCCL on CUDA and gloo on the CPU. ``--batch`` stays the *global* batch: each of
the ``W`` processes takes ``batch / W`` samples of every global batch (:func:`shard_steps`), so
an epoch sees exactly the samples of the single-process run, in the same steps, with the same
learning-rate schedule (gradients are averaged over the processes). BatchNorm statistics are
per process (``batch / W`` samples); the running statistics are broadcast from rank 0 at every
forward (DDP) and at the end of every epoch (:meth:`Sync.sync_buffers`), so all ranks hold the
same weights, which :meth:`Sync.max_divergence` checks at the end of every epoch. Only rank 0
validates, writes checkpoints and logs; the wall-clock time that drives ``--schedule time`` and
``--time-limit-min`` is rank 0's, agreed every step.

Everything here is a no-op in a single process (``Sync(None, device)``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch

log = logging.getLogger(__name__)

ENV_VARS = ("RANK", "WORLD_SIZE", "LOCAL_RANK")


@dataclass(frozen=True)
class DistEnv:
    """This process's place in a torchrun job."""

    rank: int
    world_size: int
    local_rank: int

    @staticmethod
    def from_env(environ: Mapping[str, str] | None = None) -> DistEnv | None:
        """The torchrun variables, or None when none is set (a single process).

        Raises ValueError when only some are set or they are inconsistent."""
        env = os.environ if environ is None else environ
        present = [k for k in ENV_VARS if k in env]
        if not present:
            return None
        if len(present) != len(ENV_VARS):
            missing = sorted(set(ENV_VARS) - set(present))
            raise ValueError(f"torchrun environment incomplete: {', '.join(missing)} not set")
        try:
            rank, world, local = (int(env[k]) for k in ENV_VARS)
        except ValueError as exc:
            raise ValueError(f"torchrun variables must be integers: {exc}") from exc
        if world < 1 or not 0 <= rank < world or local < 0:
            raise ValueError(f"inconsistent torchrun variables RANK={rank} WORLD_SIZE={world} "
                             f"LOCAL_RANK={local}")
        return DistEnv(rank, world, local)


def backend_for(device: str) -> str:
    """NCCL for CUDA devices, gloo for the CPU."""
    return "nccl" if str(device).startswith("cuda") else "gloo"


def init_process_group(env: DistEnv, device: str) -> str:
    """Join the torchrun job (MASTER_ADDR/PORT from the environment); returns the backend."""
    import torch.distributed as dist

    backend = backend_for(device)
    if not dist.is_available():
        raise RuntimeError("this torch build has no torch.distributed")
    if not dist.is_initialized():
        dist.init_process_group(backend=backend, rank=env.rank, world_size=env.world_size)
    elif dist.get_world_size() != env.world_size:
        raise RuntimeError(f"a process group of {dist.get_world_size()} processes exists, "
                           f"torchrun says {env.world_size}")
    return backend


def shutdown() -> None:
    """Leave the process group, if one is joined."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def shard_steps(indices: np.ndarray, batch: int, rank: int, world_size: int) -> np.ndarray:
    """Rank ``rank``'s samples of a run of global batches (DistributedSampler's role).

    ``indices`` holds consecutive global batches of ``batch`` samples (a trailing partial batch
    is dropped, as the single-process loader's ``drop_last`` does); the rank takes the
    ``rank``-th of the ``world_size`` equal slices of every batch, so the ranks' shares of step
    ``s`` together are exactly the single-process run's step ``s``.
    """
    if batch % world_size:
        raise ValueError(f"batch {batch} is not a multiple of the {world_size} processes")
    if not 0 <= rank < world_size:
        raise ValueError(f"rank {rank} outside 0..{world_size - 1}")
    idx = np.asarray(indices)
    n = len(idx) // batch * batch
    per = batch // world_size
    return idx[:n].reshape(-1, world_size, per)[:, rank].reshape(-1)


class Sync:
    """The few collectives the trainer needs; every one is a no-op in a single process."""

    def __init__(self, env: DistEnv | None, device: str | torch.device) -> None:
        self.env = env
        self.device = torch.device(device)
        self.rank = env.rank if env else 0
        self.world_size = env.world_size if env else 1
        self.is_main = self.rank == 0

    @property
    def active(self) -> bool:
        return self.world_size > 1

    def step_stats(self, loss: float, hm: float, paf: float, elapsed: float
                   ) -> tuple[float, float, float, float]:
        """The losses averaged over the ranks and rank 0's elapsed seconds (one all-reduce)."""
        if not self.active:
            return loss, hm, paf, elapsed
        import torch.distributed as dist

        t = torch.tensor([loss, hm, paf, elapsed if self.is_main else 0.0],
                         dtype=torch.float64, device=self.device)
        dist.all_reduce(t)
        w = self.world_size
        return float(t[0]) / w, float(t[1]) / w, float(t[2]) / w, float(t[3])

    def all_true(self, flag: bool) -> bool:
        """Whether ``flag`` holds on every rank (one all-reduce)."""
        if not self.active:
            return flag
        import torch.distributed as dist

        t = torch.tensor([1.0 if flag else 0.0], dtype=torch.float64, device=self.device)
        dist.all_reduce(t, op=dist.ReduceOp.MIN)
        return bool(t[0] > 0.5)

    def broadcast_float(self, value: float | None) -> float | None:
        """Rank 0's value (None travels as NaN)."""
        if not self.active:
            return value
        import torch.distributed as dist

        t = torch.tensor([np.nan if value is None else value], dtype=torch.float64,
                         device=self.device)
        dist.broadcast(t, 0)
        v = float(t[0])
        return None if np.isnan(v) else v

    def sync_buffers(self, model: torch.nn.Module) -> None:
        """Rank 0's buffers (BatchNorm running statistics) everywhere."""
        if not self.active:
            return
        import torch.distributed as dist

        for b in model.buffers():
            dist.broadcast(b.data, 0)

    def max_divergence(self, model: torch.nn.Module) -> float:
        """max over elements of (max over ranks - min over ranks) of parameters and float
        buffers: 0.0 when every rank holds the same weights."""
        if not self.active:
            return 0.0
        import torch.distributed as dist

        tensors = [p.detach() for p in model.parameters()]
        tensors += [b for b in model.buffers() if b.is_floating_point()]
        flat = torch.cat([t.reshape(-1).double() for t in tensors])
        hi, lo = flat.clone(), flat.clone()
        dist.all_reduce(hi, op=dist.ReduceOp.MAX)
        dist.all_reduce(lo, op=dist.ReduceOp.MIN)
        return float((hi - lo).max()) if flat.numel() else 0.0

    def barrier(self) -> None:
        if self.active:
            import torch.distributed as dist

            dist.barrier()
