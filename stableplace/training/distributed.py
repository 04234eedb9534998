"""Data-parallel training over several processes (``torchrun``), with torch DDP.

Each process (rank) holds a replica of the model; every step each rank computes the loss
of its share of the global batch, DistributedDataParallel averages the gradients, and all
replicas apply the same update. The global batch is the single-process batch, split by
:class:`torch.utils.data.DistributedSampler` (rank r takes samples r, r + W, …), so a run
on W processes sees the same samples per step as one process and its loss follows it
(batch-norm statistics are per rank, the one difference). Rank 0 alone writes files.

Backends: gloo on CPU, nccl on CUDA (one GPU per rank, ``cuda:LOCAL_RANK``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DistributedSampler

from stableplace.errors import StableplaceError


@dataclass(frozen=True)
class Distributed:
    rank: int
    world_size: int
    local_rank: int
    backend: str

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @classmethod
    def from_environment(cls, device: str) -> Distributed:
        """Join the process group torchrun set up (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``)."""
        missing = [k for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR")
                   if k not in os.environ]
        if missing:
            raise StableplaceError("--distributed runs under torchrun, e.g. `torchrun "
                                   "--nproc-per-node 2 -m stableplace train … --distributed`"
                                   f" (missing {', '.join(missing)})")
        backend = "nccl" if torch.device(device).type == "cuda" else "gloo"
        if not dist.is_initialized():
            dist.init_process_group(backend)
        return cls(dist.get_rank(), dist.get_world_size(), int(os.environ["LOCAL_RANK"]),
                   backend)

    def device(self, device: str) -> str:
        return f"cuda:{self.local_rank}" if torch.device(device).type == "cuda" else device

    def wrap(self, model: torch.nn.Module) -> torch.nn.Module:
        ids = [self.local_rank] if self.backend == "nccl" else None
        return ReplicatedModel(model, device_ids=ids)

    def shard(self, batch_size: int) -> list[int]:
        """Offsets within a global batch that this rank computes."""
        if batch_size % self.world_size:
            raise StableplaceError(f"--batch-size {batch_size} must be a multiple of the "
                                   f"{self.world_size} processes")
        sampler = DistributedSampler(range(batch_size), num_replicas=self.world_size,
                                     rank=self.rank, shuffle=False)
        return list(sampler)

    def mean(self, value: float) -> float:
        """The mean of a number over the ranks (for logging the global loss)."""
        tensor = torch.tensor([value], dtype=torch.float64)
        if self.backend == "nccl":
            tensor = tensor.cuda(self.local_rank)
        dist.all_reduce(tensor)
        return float(tensor.item()) / self.world_size

    def check_replicas(self, model: torch.nn.Module) -> None:
        """Raise unless every rank holds the same weights (sum and sum of squares)."""
        with torch.no_grad():
            flat = torch.cat([p.detach().double().flatten() for p in model.parameters()])
            mine = torch.stack([flat.sum(), flat.square().sum()])
        gathered = [torch.zeros_like(mine) for _ in range(self.world_size)]
        dist.all_gather(gathered, mine)
        if any(not torch.equal(other, gathered[0]) for other in gathered):
            raise StableplaceError("the model replicas diverged between processes")

    def barrier(self) -> None:
        dist.barrier()

    def close(self) -> None:
        if dist.is_initialized():
            dist.destroy_process_group()


class ReplicatedModel(DistributedDataParallel):
    """DDP that also answers the wrapped model's own methods (e.g. G's ``sample_noise``)."""

    def __getattr__(self, name):
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(self.module, name)
