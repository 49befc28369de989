"""Training on several processes: `torchrun --nproc_per_node N` (and `--nnodes`), or a process group
someone else opened (Ray Train's `TorchTrainer`, which `train_with_ray` starts).

Every rank runs the same `Trainer` on the same config. They draw the same global batch of each step
from the one `StepBatchSampler` and rank r keeps a contiguous share of it (`Distributed.share`), so
batches, resume and results do not depend on the number of processes. The gradients are averaged
by hand after `backward()` (`Distributed.average_gradients`), weighted by each rank's share of the
batch, which makes them the gradient of the single-process loss: every loss term is a mean over
the samples of the batch. DistributedDataParallel is not used: its hooks see only `forward()`,
while the trainer calls `encode_*` and the head directly (the ranks then drift apart without an
error), and the frozen teacher of `two-stage` would need `find_unused_parameters`.

The price of the by-hand average: the all-reduce starts after the whole backward pass, where
DDP overlaps it with the backward of later layers (on GPUs that can matter; not measured here).

With one process (no `WORLD_SIZE`, or 1) nothing here communicates or changes a number, so a
single-process run stays bit-identical to one before this module existed.
"""

from __future__ import annotations

import atexit
import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.distributed as dist

from prism.augment import augment_images
from prism.config import AugmentConfig, PRISMConfig
from prism.errors import ConfigError, PrismError

if TYPE_CHECKING:
    from prism.trainer import EvalFn


def _env_int(env: Mapping[str, str], name: str, default: int) -> int:
    raw = env.get(name)
    if raw is None or raw == "":
        return default
    try:
        return int(raw)
    except ValueError:
        raise ConfigError(f"environment variable {name}={raw!r} is not an integer") from None


@dataclass(frozen=True)
class Distributed:
    """Where this process stands among the processes of one run.

    Attributes:
        rank: 0 … world_size − 1; rank 0 alone logs, evaluates and writes the run folder.
        world_size: processes in the run (1 = a plain single-process run).
        local_rank: index among the processes of this machine (picks the GPU).
        local_world_size: processes on this machine (they share its cores).
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    local_world_size: int = 1

    @classmethod
    def from_environment(cls, env: Mapping[str, str] | None = None) -> Distributed:
        """The placement torchrun (or Ray Train) exports: RANK, WORLD_SIZE, LOCAL_RANK and
        LOCAL_WORLD_SIZE; an open default process group's rank and size win over the variables.

        Raises:
            ConfigError: a variable is not an integer, or the numbers contradict each other.
        """
        env = os.environ if env is None else env
        world = _env_int(env, "WORLD_SIZE", 1)
        rank = _env_int(env, "RANK", 0)
        if dist.is_available() and dist.is_initialized():
            world, rank = dist.get_world_size(), dist.get_rank()
        local_rank = _env_int(env, "LOCAL_RANK", rank if world > 1 else 0)
        # without LOCAL_WORLD_SIZE assume every process is on this machine: fewer threads each
        local_world = _env_int(env, "LOCAL_WORLD_SIZE", world)
        if world < 1 or not 0 <= rank < world or not 0 <= local_rank < local_world <= world:
            raise ConfigError(
                f"inconsistent process placement: RANK={rank}, WORLD_SIZE={world}, "
                f"LOCAL_RANK={local_rank}, LOCAL_WORLD_SIZE={local_world}"
            )
        return cls(rank, world, local_rank, local_world)

    @property
    def enabled(self) -> bool:
        """More than one process."""
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the process that logs, evaluates and writes files."""
        return self.rank == 0

    def device_name(self, name: str) -> str:
        """The device of this rank for `PRISMConfig.device`: `auto` and `cuda` become
        `cuda:LOCAL_RANK` when CUDA is present, or the current CUDA device where a process group
        is open already (Ray Train sets each worker's GPU before it opens the group, and its GPU
        need not be LOCAL_RANK); one process keeps `name` as it is.

        Raises:
            ConfigError: a fixed `cuda:N` (every rank would share one GPU), or fewer GPUs than
                processes on this machine.
        """
        if not self.enabled:
            return name
        if name.startswith("cuda:"):
            raise ConfigError(
                f"device={name!r} with {self.world_size} processes: each rank takes its own GPU "
                "(cuda:LOCAL_RANK); pass 'cuda' or 'auto'"
            )
        if name in ("auto", "cuda") and torch.cuda.is_available():
            if dist.is_initialized():  # a later fit of torchrun's processes too: set_device's GPU
                return f"cuda:{torch.cuda.current_device()}"
            if self.local_rank >= torch.cuda.device_count():
                raise ConfigError(
                    f"LOCAL_RANK={self.local_rank} but this machine has "
                    f"{torch.cuda.device_count()} GPU(s); start one process per GPU"
                )
            return f"cuda:{self.local_rank}"
        return "cpu" if name == "auto" else name

    def open_group(self, device: torch.device) -> None:
        """Open the default process group (nccl on CUDA, gloo otherwise) unless one is open.

        It stays open for the next `fit` of this process and is closed at exit: closing it and
        opening another at once hung (two fits in a row, the ranks leaving the first at different
        times), likely because the new group reads the rank addresses the old one left in
        torchrun's store under the same keys.
        """
        if not self.enabled or dist.is_initialized():
            return
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group(
            "nccl" if device.type == "cuda" else "gloo",
            rank=self.rank,
            world_size=self.world_size,
            device_id=device if device.type == "cuda" else None,
        )
        atexit.register(_close_group)

    def share(self, batch_size: int) -> slice:
        """This rank's rows of a step's batch: contiguous, the first `batch_size % world_size`
        ranks one row more (as `np.array_split`).

        Raises:
            ConfigError: fewer samples than processes (a rank would have an empty batch).
        """
        if batch_size < self.world_size:
            raise ConfigError(
                f"batch_size={batch_size} is smaller than the {self.world_size} processes "
                "(WORLD_SIZE): each process needs at least one sample of a step's batch"
            )
        size, extra = divmod(batch_size, self.world_size)
        start = self.rank * size + min(self.rank, extra)
        return slice(start, start + size + (self.rank < extra))

    def weight(self, batch_size: int) -> float:
        """This rank's share of the batch, b_r / B: the loss of the batch is Σ_r b_r/B · loss_r."""
        rows = self.share(batch_size)
        return (rows.stop - rows.start) / batch_size

    def augment(
        self,
        images: torch.Tensor,
        cfg: AugmentConfig,
        generator: torch.Generator,
        batch_size: int,
    ) -> torch.Tensor:
        """`augment_images` of this rank's rows as one process augments them within the batch.

        The generator draws per image, in calls over the whole batch, so a rank draws the masks of
        all `batch_size` images (into a blank batch holding its rows) and keeps its own: sample i
        is augmented as with one process, at the cost of B·3·H·W floats of scratch per step.
        """
        if not self.enabled or (cfg.prob == 0.0 and cfg.shift == 0):
            return augment_images(images, cfg, generator)
        rows = self.share(batch_size)
        full = images.new_zeros((batch_size, *images.shape[1:]))
        if images.dim() == 4 and images.is_contiguous(memory_format=torch.channels_last):
            full = full.contiguous(memory_format=torch.channels_last)  # the convs see one layout
        full[rows] = images
        return augment_images(full, cfg, generator)[rows]

    def average_gradients(self, parameters: Iterable[torch.Tensor], batch_size: int) -> None:
        """grad ← Σ_r b_r/B · grad_r on every rank, in one all-reduce over a flat buffer.

        Parameters without a gradient (frozen, or unused by the stage) are skipped; every rank
        runs the same stage, so they are the same on every rank and Adam skips them as with one
        process. The summed buffer is the same bits on every rank, so the ranks never drift.
        """
        if not self.enabled:
            return
        grads = [p.grad for p in parameters if p.grad is not None]
        if not grads:
            return
        flat = torch.cat([g.reshape(-1) for g in grads]).mul_(self.weight(batch_size))
        dist.all_reduce(flat)
        offset = 0
        for g in grads:
            g.copy_(flat[offset : offset + g.numel()].view_as(g))
            offset += g.numel()

    def sum_values(self, values: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The sums over the ranks of scalar `values` (the same keys on every rank)."""
        if not self.enabled or not values:
            return dict(values)
        keys = sorted(values)
        stacked = torch.stack([values[k].float() for k in keys])
        dist.all_reduce(stacked)
        return dict(zip(keys, stacked.unbind(), strict=True))

    @torch.no_grad()
    def broadcast_parameters(self, module: torch.nn.Module) -> None:
        """Copy rank 0's weights and buffers to every rank (they start equal by seed already; this
        also covers initialisations that are not deterministic, e.g. on a GPU)."""
        if not self.enabled:
            return
        for tensor in [*module.parameters(), *module.buffers()]:
            dist.broadcast(tensor.data, src=0)

    def barrier(self) -> None:
        """Wait for every rank (e.g. until rank 0 has written the checkpoint others may read)."""
        if self.enabled:
            dist.barrier()


def _close_group() -> None:
    if dist.is_initialized():
        dist.destroy_process_group()


class RankBatches(torch.utils.data.Sampler[np.ndarray]):
    """This rank's rows of each batch of a batch sampler: the DataLoader of a rank then reads only
    the images of its own share.

    Args:
        batches: the sampler of the global batches (a `StepBatchSampler`).
        rows: this rank's `Distributed.share`.
    """

    def __init__(self, batches: torch.utils.data.Sampler[np.ndarray], rows: slice) -> None:
        self.batches, self.rows = batches, rows

    def __len__(self) -> int:
        return len(self.batches)  # type: ignore[arg-type]

    def __iter__(self) -> Iterator[np.ndarray]:
        for batch in self.batches:
            yield batch[self.rows]


def train_with_ray(
    cfg: PRISMConfig,
    data: str | Path,
    num_workers: int,
    use_gpu: bool = False,
    eval_fn: EvalFn | None = None,
    eval_every: int = 0,
    storage_path: str | Path | None = None,
) -> Path:
    """`Trainer(cfg).fit(data, eval_fn, eval_every)` on `num_workers` Ray Train workers.

    Ray Train's `TorchTrainer` starts the workers (on the cluster of `RAY_ADDRESS`, or a local Ray
    it starts) and opens their process group (gloo, or nccl with `use_gpu`); each worker then runs
    the trainer as a rank of `torchrun` would, so the weights are those of a torchrun run with as
    many processes. Rank 0 writes `cfg.out`; Ray Train keeps only its own records (no checkpoints)
    under `storage_path`.

    Args:
        cfg: the run's config; `out` and `init` are made absolute here, because Ray starts each
            worker in a folder of its own.
        data: the dataset folder; every worker reads it (on a cluster: a shared file system, as
            for `cfg.out`).
        num_workers: training processes, each with 1 CPU (`use_gpu`: 1 GPU).
        use_gpu: one GPU per worker.
        eval_fn: as for `Trainer.fit`; rank 0 calls it, so it is pickled to that worker.
        eval_every: as for `Trainer.fit`.
        storage_path: Ray Train's `RunConfig.storage_path` (None: Ray's default, ~/ray_results);
            on a cluster a folder every node sees.

    Returns:
        `cfg.out` made absolute: the run folder (`prism.load_policy` reads it).

    Raises:
        ImportError: Ray Train is missing (the `ray` extra: `pip install 'morphgym[ray]'`).
        ConfigError: `num_workers` < 1.
        PrismError: the error of the lowest rank that failed with one (a bad config, dataset or
            run folder), as `Trainer.fit` raises it.
        ray.train.TrainingFailedError: the workers failed otherwise.
    """
    try:
        from ray.train import RunConfig, ScalingConfig
        from ray.train.torch import TorchTrainer
    except ImportError as err:
        raise ImportError(
            f"train_with_ray needs Ray Train ({err}); install it with: pip install 'morphgym[ray]'"
        ) from err
    if num_workers < 1:
        raise ConfigError(f"num_workers={num_workers} must be >= 1")
    cfg = replace(
        cfg,
        out=cfg.out.absolute(),
        init=None if cfg.init is None else cfg.init.absolute(),
    )
    trainer = TorchTrainer(
        _fit_on_worker,
        train_loop_config={
            "cfg": cfg,
            "data": Path(data).absolute(),
            "eval_fn": eval_fn,
            "eval_every": eval_every,
        },
        scaling_config=ScalingConfig(num_workers=num_workers, use_gpu=use_gpu),
        run_config=RunConfig(
            name=cfg.out.name,
            storage_path=None if storage_path is None else str(Path(storage_path).absolute()),
        ),
    )
    try:
        trainer.fit()
    except Exception as err:  # Ray Train's WorkerGroupError holds each failed rank's exception
        failures = sorted(getattr(err, "worker_failures", {}).items())
        ours = [e for _, e in failures if isinstance(e, PrismError)]
        if ours:
            raise ours[0] from err
        raise
    return cfg.out


def _fit_on_worker(config: dict[str, Any]) -> None:
    """One Ray Train worker: the trainer, in the process group Ray Train opened."""
    from prism.trainer import Trainer  # prism.trainer imports this module

    Trainer(config["cfg"]).fit(config["data"], config["eval_fn"], config["eval_every"])
