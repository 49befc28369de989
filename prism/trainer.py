"""The PRISM trainer: one run of a regime on a dataset, logged, checkpointed and resumable.

A run reads top to bottom in `Trainer.fit`: statistics (computed, or restored with the checkpoint),
model and Adam, the step-indexed sampler, then the loop: prepare the batch → augment the images →
encode → losses of the regime → step → log / evaluate / checkpoint. Under `torchrun` each process
trains on its share of every batch and rank 0 alone writes (`prism.distributed`).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from tqdm import tqdm

from prism.checkpoint import CHECKPOINT_NAME, Checkpoint, load_checkpoint, save_checkpoint
from prism.config import PRISMConfig
from prism.data import PrismDataset, StepBatchSampler, hold_frames, with_target_rotation
from prism.distributed import Distributed, RankBatches
from prism.errors import ConfigError, DatasetError
from prism.losses import align_loss, alignment_distance, bc_loss
from prism.model import MagicModel, build_model
from prism.policy import Policy

EvalFn = Callable[[Policy, int], Mapping[str, float]]
"""`eval_fn(policy, step) -> metrics`: called every `eval_every` steps; the metrics are logged."""

Stage = Literal["prism", "teacher", "student", "onboard-bc", "privileged-bc"]

RESUME_OVERRIDES = (
    "out",
    "steps",
    "device",
    "amp",
    "num_workers",
    "num_threads",
    "log_every",
    "checkpoint_every",
    "snapshot_every",
    "resume",
    "progress",
)
"""Config fields a resumed run may change; every other field must match the saved run."""


def snapshot_folder(run: str | Path, step: int) -> Path:
    """Where a run with `PRISMConfig.snapshot_every` keeps its copy of step `step`."""
    return Path(run) / "snapshots" / f"step-{step:06d}"


def snapshots(run: str | Path) -> list[Path]:
    """The snapshot folders of `run` (policies `load_policy` reads), oldest step first."""
    kept = (p.parent for p in (Path(run) / "snapshots").glob(f"step-*/{CHECKPOINT_NAME}"))
    return sorted(kept, key=lambda folder: int(folder.name.removeprefix("step-")))


def averaged_copy(model: MagicModel) -> MagicModel:
    """A copy of `model` that holds the moving average of its weights (never trained itself)."""
    average = copy.deepcopy(model)
    average.requires_grad_(False)
    average.eval()
    return average


def learning_rate(cfg: PRISMConfig, step: int) -> float:
    """Adam's rate at `step` (1-based) of a run of `cfg.steps`: `cfg.lr`, or under the cosine
    schedule lr · (1 + cos(π (step − 1) / steps)) / 2, from `lr` at the first step towards 0."""
    if cfg.lr_schedule == "constant":
        return cfg.lr
    return cfg.lr * 0.5 * (1.0 + math.cos(math.pi * (step - 1) / cfg.steps))


def ema_decay(decay: float, step: int) -> float:
    """The average's decay at `step` (1-based): `decay`, but at most (1 + step) / (10 + step), so
    that the first steps are not averaged with the random initial weights for long."""
    return min(decay, (1.0 + step) / (10.0 + step))


@torch.no_grad()
def update_average(average: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """average ← decay · average + (1 − decay) · model, per weight; buffers are copied."""
    for mine, theirs in zip(average.parameters(), model.parameters(), strict=True):
        mine.lerp_(theirs.detach(), 1.0 - decay)
    for buffer, source in zip(average.buffers(), model.buffers(), strict=True):
        buffer.copy_(source)


def resolve_device(name: str) -> torch.device:
    """`auto` → CUDA when present, else CPU; other names are checked against this machine."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r} but CUDA is not available here; use 'cpu' or 'auto'")
    if name == "mps" and not torch.backends.mps.is_available():
        raise ConfigError("device='mps' but MPS is not available here; use 'cpu' or 'auto'")
    return torch.device(name)


def resumed_config(saved: PRISMConfig, given: PRISMConfig) -> PRISMConfig:
    """The config of a resumed run: `given`, which may differ from `saved` in `RESUME_OVERRIDES`.

    Raises:
        ConfigError: another field differs (naming both values).
    """
    differ = {}
    for f in dataclasses.fields(PRISMConfig):
        old, new = getattr(saved, f.name), getattr(given, f.name)
        if f.name in RESUME_OVERRIDES or old == new:
            continue
        if f.name == "teacher_steps" and new == 0:  # 0 = "as resolved when the run started"
            continue
        differ[f.name] = (old, new)
    if differ:
        listed = ", ".join(f"{k}: saved {a!r}, given {b!r}" for k, (a, b) in differ.items())
        raise ConfigError(
            f"cannot resume {str(given.out)!r}: the config differs from the saved run ({listed}); "
            f"a resumed run may change only {list(RESUME_OVERRIDES)}"
        )
    return dataclasses.replace(given, teacher_steps=saved.teacher_steps)


def step_seed(seed: int, step: int) -> int:
    """Seed of the augmentation of one step, so that a resumed run draws the same masks."""
    return (seed * 1_000_003 + step) % (2**63)


class MetricsLog:
    """`metrics.jsonl`: one JSON object a line, each with its `step`.

    Args:
        path: the file.
        keep_until: keep the existing records up to this step (those of a resumed run's past);
            0 starts an empty file.
    """

    def __init__(self, path: Path, keep_until: int) -> None:
        self.path = path
        kept = []
        if keep_until and path.exists():
            for line in path.read_text().splitlines():
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:  # a line cut short by a kill
                    continue
                if record.get("step", 0) <= keep_until:
                    kept.append(line + "\n")
        path.write_text("".join(kept))

    def write(self, record: Mapping[str, Any]) -> None:
        """Append one record."""
        with self.path.open("a") as f:
            f.write(json.dumps(record) + "\n")


def default_threads(num_workers: int, processes: int = 1) -> int:
    """torch threads that leave a core to each DataLoader worker (at least 1), of this process's
    share of the cores when `processes` training processes run on this machine (torchrun).

    Two workers and torch's default of one thread per core oversubscribe a 2-core CPU: the OpenMP
    threads then wait on each other. With one busy process beside the run, 2 threads trained at
    250–265 samples/s and 1 thread at 1320–1680; on the idle machine both ran at 1718
    (docs/performance.md, "Training threads").
    """
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, (cores or 1) // max(1, processes) - num_workers)


class Trainer:
    """Trains a MAGIC policy with PRISM, or with one of the baseline regimes (see `PRISMConfig`).

    Example:
        >>> policy = Trainer(PRISMConfig(out=Path("runs/pick"), steps=500)).fit("data/pick")
    """

    def __init__(self, cfg: PRISMConfig) -> None:
        if not isinstance(cfg, PRISMConfig):
            raise ConfigError(f"Trainer needs a PRISMConfig, got {type(cfg).__name__}")
        self.cfg = cfg
        self.dist = Distributed.from_environment()
        self.device = resolve_device(self.dist.device_name(cfg.device))

    def stage(self, step: int) -> Stage:
        """What step `step` (1-based) trains."""
        cfg = self.cfg
        if cfg.regime == "two-stage":
            return "teacher" if step <= cfg.stage_one_steps else "student"
        return cfg.regime

    def fit(
        self,
        dataset: PrismDataset | str | Path,
        eval_fn: EvalFn | None = None,
        eval_every: int = 0,
    ) -> Policy:
        """Train (or continue the run in `cfg.out` with `cfg.resume`) and return the policy.

        Args:
            dataset: a `PrismDataset`, or a dataset folder to open as one.
            eval_fn: optional `eval_fn(policy, step) -> dict of metrics`, logged to metrics.jsonl
                as `eval/<name>` (the rollout evaluator lives in `optimize`).
            eval_every: steps between two evaluations (0 = never).

        Raises:
            ConfigError: `cfg.out` holds a run and `cfg.resume` is false, or the config differs from
                the run being resumed.
            DatasetError: the dataset does not fit the regime or the resumed statistics.
            CheckpointError: the checkpoint to resume is truncated or foreign.

        Under `torchrun` (WORLD_SIZE > 1) every rank calls `fit` with the same arguments; rank 0
        alone writes the run folder and calls `eval_fn`, and every rank returns the same policy.
        """
        if eval_every < 0:
            raise ConfigError(f"eval_every={eval_every} must be >= 0")
        self.dist.open_group(self.device)
        main = self.dist.is_main  # rank 0 writes; the others only read
        if not isinstance(dataset, PrismDataset):
            dataset = PrismDataset(dataset, load_images=self.cfg.uses_onboard)
        # samples carry the next actions of their episode (gathered per batch) for a chunked head
        dataset = dataset.with_action_chunk(self.cfg.model.action_chunk)
        processes = self.dist.local_world_size
        torch.set_num_threads(
            self.cfg.num_threads or default_threads(self.cfg.num_workers, processes)
        )
        out = self.cfg.out
        if main:
            out.mkdir(parents=True, exist_ok=True)
        resumed: Checkpoint | None = None
        if (out / CHECKPOINT_NAME).exists():
            if not self.cfg.resume:
                raise ConfigError(
                    f"{str(out)!r} already holds a run ({CHECKPOINT_NAME}); pass resume=True "
                    "(--resume) to continue it, or choose another out"
                )
            resumed = load_checkpoint(out / CHECKPOINT_NAME, map_location=self.device)
            self.cfg = resumed_config(resumed.config, self.cfg)
        if self.cfg.regime == "two-stage" and self.cfg.teacher_steps == 0:
            self.cfg = dataclasses.replace(self.cfg, teacher_steps=self.cfg.stage_one_steps)
        cfg = self.cfg
        initial = None
        if cfg.init is not None and resumed is None:
            init = cfg.init / CHECKPOINT_NAME if cfg.init.is_dir() else cfg.init
            initial = load_checkpoint(init, map_location=self.device)
            if initial.config.model != cfg.model:
                raise ConfigError(
                    f"init {str(cfg.init)!r} has model {initial.config.model}; this run asks for "
                    f"{cfg.model}"
                )
        source = resumed or initial
        stats = source.stats if source else dataset.statistics()
        if cfg.uses_onboard and not dataset.load_images:
            raise DatasetError(f"regime {cfg.regime!r} trains on images; the dataset skips them")
        if cfg.uses_onboard and dataset.image_size != stats.image_size:
            raise DatasetError(
                f"the dataset's images are {dataset.image_size} px; the run was trained on "
                f"{stats.image_size} px"
            )
        rows = self.dist.share(cfg.batch_size)  # checked before anything is written
        if main:
            (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1))
            stats.save(out / "stats.json")

        torch.manual_seed(cfg.seed)
        model = build_model(cfg.model, stats, self.device)
        optimizer = (
            torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
            if cfg.weight_decay
            else torch.optim.Adam(model.parameters(), lr=cfg.lr)
        )
        start = 0
        if initial:
            # a policy of an averaged run acts with its average: fine-tune from what acted
            model.load_state_dict(initial.ema if initial.ema is not None else initial.model)
        if resumed:
            model.load_state_dict(resumed.model)
            optimizer.load_state_dict(resumed.optimizer)
            start = resumed.step
        self.dist.broadcast_parameters(model)
        ema = averaged_copy(model) if cfg.ema_decay else None
        if ema is not None and resumed is not None and resumed.ema is not None:
            ema.load_state_dict(resumed.ema)
        policy = Policy(ema if ema is not None else model, cfg, start)
        log = MetricsLog(out / "metrics.jsonl", keep_until=start) if main else None
        sampler: torch.utils.data.Sampler[np.ndarray] = StepBatchSampler(
            len(dataset),
            cfg.batch_size,
            cfg.seed,
            start,
            cfg.steps,
            weights=None
            if cfg.hold_weight == 1.0
            else np.where(hold_frames(dataset.lowdim["action"]), cfg.hold_weight, 1.0),
        )
        if self.dist.enabled:  # every rank draws the global batch and keeps its own rows
            sampler = RankBatches(sampler, rows)
        share = self.dist.weight(cfg.batch_size)  # 1.0 with one process
        loader = torch.utils.data.DataLoader(
            dataset,
            batch_size=None,
            sampler=sampler,
            num_workers=cfg.num_workers,
            pin_memory=self.device.type == "cuda",
            prefetch_factor=4 if cfg.num_workers else None,
        )
        generator = torch.Generator(device=self.device)
        sums: dict[str, torch.Tensor] = {}
        window_start, window_steps, started = time.perf_counter(), 0, time.perf_counter()
        if cfg.progress and main:
            where = f", {self.dist.world_size} processes" if self.dist.enabled else ""
            print(
                f"prism: regime {cfg.regime}, {len(dataset)} samples in {dataset.num_episodes} "
                f"episodes, {sum(p.numel() for p in model.parameters()):,} parameters, "
                f"device {self.device}{where}, run folder {out}",
                file=sys.stderr,
            )
        bar = tqdm(total=cfg.steps, initial=start, disable=not (cfg.progress and main), unit="step")
        model.train()
        for step, batch in enumerate(loader, start=start + 1):
            stage = self.stage(step)
            generator.manual_seed(step_seed(cfg.seed, step))
            terms = self._losses(model, batch, stage, generator)
            loss = self._total(terms, stage)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.dist.average_gradients(model.parameters(), cfg.batch_size)
            for group in optimizer.param_groups:
                group["lr"] = learning_rate(cfg, step)
            optimizer.step()
            if ema is not None:
                update_average(ema, model, ema_decay(cfg.ema_decay, step))

            for key, value in {"loss": loss, **terms}.items():
                # this rank's share of the batch's mean (× 1.0, exact, with one process)
                sums[key] = sums.get(key, 0.0) + value.detach().float() * share
            window_steps += 1
            bar.update(1)
            if step % cfg.log_every == 0 or step == cfg.steps:
                sums = self.dist.sum_values(sums)  # the batch's means, as with one process
                now = time.perf_counter()
                record: dict[str, Any] = {"step": step, "stage": stage}
                record.update({k: v.item() / window_steps for k, v in sums.items()})
                record["samples_per_s"] = window_steps * cfg.batch_size / (now - window_start)
                record["time_s"] = now - started
                if log is not None:
                    log.write(record)
                bar.set_postfix(loss=f"{record['loss']:.4f}", sps=f"{record['samples_per_s']:.0f}")
                sums, window_start, window_steps = {}, now, 0
            if log is not None and eval_fn is not None and eval_every and step % eval_every == 0:
                policy.step = step
                log.write({"step": step, **self._evaluate(eval_fn, policy, step)})
            # a kept copy at each snapshot step, then the run's checkpoint: a run killed between
            # the two resumes from before the step and writes the copy again
            paths = []
            if main and cfg.snapshot_every and step % cfg.snapshot_every == 0:
                paths.append(snapshot_folder(out, step) / CHECKPOINT_NAME)
                paths[-1].parent.mkdir(parents=True, exist_ok=True)
            if main and (
                (cfg.checkpoint_every and step % cfg.checkpoint_every == 0) or step == cfg.steps
            ):
                paths.append(out / CHECKPOINT_NAME)
            for path in paths:
                save_checkpoint(
                    path,
                    Checkpoint(
                        step,
                        cfg,
                        stats,
                        model.state_dict(),
                        optimizer.state_dict(),
                        None if ema is None else ema.state_dict(),
                    ),
                )
        bar.close()
        self.dist.barrier()  # no rank returns before rank 0's last checkpoint is on disk
        model.eval()
        policy.step = max(start, cfg.steps)
        return policy

    def _losses(
        self,
        model: MagicModel,
        batch: Mapping[str, torch.Tensor],
        stage: Stage,
        generator: torch.Generator,
    ) -> dict[str, torch.Tensor]:
        """The loss terms of one batch for `stage` (each a scalar), plus the alignment distance."""
        cfg = self.cfg
        onboard = stage in ("prism", "student", "onboard-bc")
        privileged = stage in ("prism", "teacher", "student", "privileged-bc")
        frozen = stage == "student"  # the teacher (P, M, π) is fixed; only R learns
        for module in (model.privileged_encoder, model.morph_encoder, model.head):
            module.requires_grad_(not frozen)
        use_amp = cfg.amp and self.device.type == "cuda"
        chunked = model.cfg.action_chunk > 1  # the samples hold k labels; the head predicts k
        if chunked and "action_chunk" not in batch:
            raise DatasetError(
                f"model.action_chunk={model.cfg.action_chunk} needs batches with action_chunk "
                f"labels: PrismDataset(..., action_chunk={model.cfg.action_chunk})"
            )
        if cfg.rotation_action == "target":
            batch = with_target_rotation(dict(batch))
        inputs = model.prepare(batch)
        if onboard:
            # with several processes: this rank's rows, drawn as within the whole batch
            inputs["image"] = self.dist.augment(
                inputs["image"], cfg.augment, generator, cfg.batch_size
            )
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=use_amp):
            with torch.set_grad_enabled(not frozen):
                z_m = model.encode_morph(inputs)
                z_p = model.encode_privileged(inputs) if privileged else None
            z_r = model.encode_onboard(inputs) if onboard else None
            head = model.policy_chunk if chunked else model.policy
            pred_r = head(z_r, z_m) if z_r is not None else None
            pred_p = head(z_p, z_m) if z_p is not None and not frozen else None
        target = inputs["action_chunk"] if chunked else inputs["action"]  # (B, k, 8) or (B, 8)
        mask = inputs["action_chunk_mask"] if chunked else None
        terms: dict[str, torch.Tensor] = {}
        if pred_r is not None:
            terms["bc_onboard"] = bc_loss(pred_r.float(), target, cfg.weight_rotation, mask)
        if z_r is not None and model.state_head is not None:
            state = model.predict_state(z_r.float(), z_m.float())
            terms["state"] = (state - model.state_target(inputs)).square().mean()
        if pred_p is not None:
            terms["bc_privileged"] = bc_loss(pred_p.float(), target, cfg.weight_rotation, mask)
        if z_r is not None and z_p is not None:
            z_r, z_p = z_r.float(), z_p.float()
            stop = "privileged" if frozen else cfg.stop_gradient
            terms["align"] = align_loss(
                z_r, z_p, cfg.align_loss, stop, cfg.huber_delta, cfg.align_reduction
            )
            with torch.no_grad():
                terms["align_distance"] = alignment_distance(z_r, z_p)
        return terms

    def _total(self, terms: Mapping[str, torch.Tensor], stage: Stage) -> torch.Tensor:
        """The weighted loss of the stage: `onboard-bc` takes BC(π_R) as it is (plus the state head's
        term when configured), `privileged-bc` and `teacher` take BC(π_P) as it is."""
        cfg = self.cfg
        if stage in ("privileged-bc", "teacher"):
            return terms["bc_privileged"]
        weights = {
            "bc_onboard": 1.0 if stage == "onboard-bc" else cfg.weight_bc_onboard,
            "align": cfg.weight_align,
            "bc_privileged": cfg.weight_bc_privileged,
            "state": cfg.weight_state,
        }
        return torch.stack([weights[k] * terms[k] for k in weights if k in terms]).sum()

    def _evaluate(self, eval_fn: EvalFn, policy: Policy, step: int) -> dict[str, float]:
        policy.model.eval()
        try:
            metrics = eval_fn(policy, step)
        finally:
            policy.model.train()
        if not isinstance(metrics, Mapping):
            raise ConfigError(
                f"eval_fn must return a dict of metrics, got {type(metrics).__name__}"
            )
        return {f"eval/{k}": float(v) for k, v in metrics.items()}
