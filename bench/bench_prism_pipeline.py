"""Does the PRISM input pipeline keep up with the model, and how many loader processes does it take?

Writes a synthetic dataset (docs/dataset.md; images textured so that gzip leaves ~70 % of their
bytes, which costs at least as much to decode as rendered frames) to a temporary folder, then
measures, each `--repeats` times in alternating order:

- loader alone: the trainer's DataLoader (the `StepBatchSampler`, `batch_size=None`, prefetch 4)
  with N worker processes for each N of `--workers`, iterated without a model: the samples/s the
  data side delivers;
- model alone: `Trainer.fit` on the very same batches, read beforehand and handed over from memory;
- full step: `Trainer.fit` with batches read from the HDF5 shards by N loader processes
  (`--cache`: images served from `PrismDataset(cache_images=True)` instead).

The two `fit`s execute the identical training step (prepare, augment, forward, backward, Adam).
Samples/s leave out the first `--warmup` steps. A shared machine is noisy, so it reports the best
of the repeats of each (the least disturbed estimate), the ratio full step / model alone, and the
median of the paired ratios; target ≥ 0.9 on a 2-core CPU with 2 workers. `--feed R` (e.g. the
samples/s `bench/gpu_train_check.py` measured on a GPU) prints how many loader processes deliver
R, from the loader's samples/s per process. The figures go to `--json` (default:
bench_prism_pipeline.json next to this script).

    python bench/bench_prism_pipeline.py [--steps 30] [--image-size 150] [--workers 1 2]
        [--image-encoder wide] [--batch-size 256] [--feed 4000] [--cache]
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import tyro

from prism import PRISMConfig, PrismDataset, StepBatchSampler, Trainer
from prism.config import ImageEncoderName

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "prism"))
from prism_synthetic import write_shard  # the test-only writer, shared with the tests


@dataclass(frozen=True)
class Args:
    """Benchmark of the PRISM training input pipeline."""

    steps: int = 30
    """Training steps per run (and batches per loader-alone run)."""
    warmup: int = 6
    """Steps left out of the timing (worker start, first allocations)."""
    repeats: int = 8
    """Rounds of runs; the best and the medians are reported."""
    batch_size: int = 64
    """Samples per step (the paper preset trains with 256)."""
    image_size: int = 150
    """H = W of the images [px] (the paper's 150)."""
    workers: tuple[int, ...] = (2,)
    """Loader processes (DataLoader workers) of the loader-alone and full-step runs, one run each."""
    cache: bool = False
    """Full step from `PrismDataset(cache_images=True)` instead of reading images from disk."""
    shards: int = 2
    """HDF5 files."""
    episodes: int = 10
    """Episodes per shard."""
    episode_steps: int = 50
    """Steps per episode."""
    image_encoder: ImageEncoderName = "small"
    """`small` (the CPU's), `wide` (the paper preset's, for a GPU) or `keypoint`."""
    device: str = "auto"
    """Training device."""
    threads: int = 1
    """torch threads of every run: the trainer picks 1 on a 2-core CPU once a loader process runs
    beside it, and model alone on 2 threads would compare another thing (0: the trainer's pick
    per run)."""
    feed: float | None = None
    """A model's samples/s to feed (e.g. from bench/gpu_train_check.py): print the loader
    processes that deliver it."""
    json: Path | None = None
    """Where to write the figures (default: bench_prism_pipeline.json next to this script)."""


class Preloaded(PrismDataset):
    """The batches of a run's sampler, read once from the shards and served from memory."""

    def __init__(self, dataset: PrismDataset, sampler: StepBatchSampler) -> None:
        self.__dict__.update(dataset.__dict__)
        self._batches = {indices.tobytes(): dataset[indices] for indices in sampler}

    def __getitem__(self, index: int | np.ndarray) -> dict[str, np.ndarray]:  # type: ignore[override]
        return self._batches[np.asarray(index, dtype=np.int64).tobytes()]


def samples_per_s(run: Path, warmup: int, batch_size: int) -> float:
    """Training throughput of a run from its metrics.jsonl (log_every = 1), warm-up left out."""
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    timed = [r for r in records if r["step"] > warmup]
    elapsed = timed[-1]["time_s"] - records[warmup - 1]["time_s"]
    return len(timed) * batch_size / elapsed


def loader_samples_per_s(dataset: PrismDataset, args: Args, workers: int, seed: int) -> float:
    """Samples/s of the trainer's DataLoader alone (its settings in `Trainer.fit`), warm-up left
    out: what the data side delivers with `workers` processes when nothing else waits on it."""
    sampler = StepBatchSampler(len(dataset), args.batch_size, seed, 0, args.steps)
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=None,
        sampler=sampler,
        num_workers=workers,
        prefetch_factor=4 if workers else None,
    )
    t0 = 0.0
    torch.set_num_threads(args.threads or torch.get_num_threads())
    for step, _ in enumerate(loader, start=1):
        if step == args.warmup:
            t0 = time.perf_counter()
    return (args.steps - args.warmup) * args.batch_size / (time.perf_counter() - t0)


def _summary(values: list[float]) -> dict[str, float]:
    return {"best": round(max(values), 1), "median": round(statistics.median(values), 1)}


def main() -> None:
    args = tyro.cli(Args)
    if not 1 <= args.warmup < args.steps:
        raise SystemExit(f"--warmup {args.warmup} must be >= 1 and below --steps {args.steps}")
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="prism-bench-") as tmp:
        root = Path(tmp)
        data = root / "data"
        data.mkdir()
        for k in range(args.shards):
            write_shard(
                data / f"shard_{k:03d}.hdf5",
                num_episodes=args.episodes,
                steps=args.episode_steps,
                image_size=args.image_size,
                seed=k,
                first_episode_seed=k * args.episodes,
                noise=48,
            )
        dataset = PrismDataset(data, cache_images=args.cache)
        base = PRISMConfig(
            steps=args.steps,
            batch_size=args.batch_size,
            device=args.device,
            log_every=1,
            checkpoint_every=0,
            progress=False,
            num_threads=args.threads,
            model=dataclasses.replace(PRISMConfig().model, image_encoder=args.image_encoder),
        )
        sampler = StepBatchSampler(len(dataset), args.batch_size, base.seed, 0, args.steps)
        preloaded = Preloaded(dataset, sampler)
        runs: dict[str, tuple[str, PrismDataset, int]] = {"model_alone": ("fit", preloaded, 0)}
        for n in args.workers:
            runs[f"loader_alone_{n}"] = ("loader", dataset, n)
            runs[f"full_step_{n}"] = ("fit", dataset, n)
        figures: dict[str, list[float]] = {name: [] for name in runs}
        for repeat in range(args.repeats):
            for name in sorted(runs, reverse=bool(repeat % 2)):
                kind, source, workers = runs[name]
                if kind == "loader":
                    figures[name].append(loader_samples_per_s(source, args, workers, repeat))
                    continue
                cfg = dataclasses.replace(base, out=root / f"{name}_{repeat}", num_workers=workers)
                Trainer(cfg).fit(source)
                figures[name].append(samples_per_s(cfg.out, args.warmup, args.batch_size))
    model = max(figures["model_alone"])
    per_workers = {}
    for n in args.workers:
        full, loader = figures[f"full_step_{n}"], figures[f"loader_alone_{n}"]
        pairs = [f / m for f, m in zip(full, figures["model_alone"], strict=True)]
        per_process = max(loader) / max(n, 1)
        per_workers[str(n)] = {
            "loader_alone": _summary(loader),
            "full_step": _summary(full),
            "ratio": round(max(full) / model, 3),
            "ratio_median_of_pairs": round(statistics.median(pairs), 3),
            "loader_per_process": round(per_process, 1),
            "processes_to_feed": None if args.feed is None else math.ceil(args.feed / per_process),
        }
    result = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
        f"{args.threads or 'the trainer picks the'} threads",
        "device": str(Trainer(base).device),
        "load_before": round(load_before, 2),
        "load_after": round(os.getloadavg()[0], 2),
        "wall_s": round(time.perf_counter() - started, 1),
        "args": {k: str(v) for k, v in dataclasses.asdict(args).items()},
        "samples_per_s_model_alone": _summary(figures["model_alone"]),
        "workers": per_workers,
        "runs": {name: [round(v, 1) for v in values] for name, values in figures.items()},
    }
    _print_table(args, result)
    out = args.json or Path(__file__).with_suffix(".json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")


def _print_table(args: Args, result: dict) -> None:
    print(
        f"{args.image_size}² images, encoder {args.image_encoder}, batch {args.batch_size}, "
        f"device {result['device']}, {result['machine']}; load {result['load_before']} → "
        f"{result['load_after']}; best / median of {args.repeats}"
    )
    model = result["samples_per_s_model_alone"]
    print(f"  {'samples/s':<32} {'best':>8} {'median':>8}")
    print(f"  {'model alone':<32} {model['best']:>8} {model['median']:>8}")
    for n, row in result["workers"].items():
        for key, label in (("loader_alone", "loader alone"), ("full_step", "full step")):
            name = f"{label}, {n} loader process{'es' if n != '1' else ''}"
            print(f"  {name:<32} {row[key]['best']:>8} {row[key]['median']:>8}")
        print(
            f"  {n} processes: full step / model alone {row['ratio']} (median of pairs "
            f"{row['ratio_median_of_pairs']}); {row['loader_per_process']} samples/s per "
            "loader process"
            + (
                ""
                if row["processes_to_feed"] is None
                else f"; {row['processes_to_feed']} processes feed {args.feed:g} samples/s"
            )
        )


if __name__ == "__main__":
    main()
