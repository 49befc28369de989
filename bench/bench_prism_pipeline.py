"""Does the PRISM input pipeline keep up with the model?

Writes a synthetic dataset (docs/dataset.md; images textured so that gzip leaves ~70 % of their
bytes, which costs at least as much to decode as rendered frames) to a temporary folder, then
trains the same steps twice with `Trainer.fit`:

- full step: batches read from the HDF5 shards by a DataLoader with `--workers` processes
  (`--cache`: images served from `PrismDataset(cache_images=True)` instead);
- model alone: the very same batches, read beforehand and handed over from memory.

Both runs execute the identical training step (prepare, augment, forward, backward, Adam). The
pair is repeated `--repeats` times, alternating which goes first. Samples/s leave out the first
`--warmup` steps. A shared machine is noisy, so it reports the best of the repeats of each (the
least disturbed estimate) and their ratio, and the median of the paired ratios; target ≥ 0.9 on a
2-core CPU with 2 workers. The figures go to `--json` (default: bench_prism_pipeline.json next to
this script).

    python bench/bench_prism_pipeline.py [--steps 30] [--image-size 150] [--workers 2] [--cache]
"""

from __future__ import annotations

import dataclasses
import json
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
    """Training steps per run."""
    warmup: int = 6
    """Steps left out of the timing (worker start, first allocations)."""
    repeats: int = 8
    """Pairs of runs; the medians are reported."""
    batch_size: int = 64
    """Samples per step."""
    image_size: int = 150
    """H = W of the images [px]."""
    workers: int = 2
    """DataLoader workers of the full step."""
    cache: bool = False
    """Full step from `PrismDataset(cache_images=True)` instead of reading images from disk."""
    shards: int = 2
    """HDF5 files."""
    episodes: int = 10
    """Episodes per shard."""
    episode_steps: int = 50
    """Steps per episode."""
    image_encoder: ImageEncoderName = "small"
    """`small` or `wide`."""
    device: str = "auto"
    """Training device."""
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


def main() -> None:
    args = tyro.cli(Args)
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
            model=dataclasses.replace(PRISMConfig().model, image_encoder=args.image_encoder),
        )
        sampler = StepBatchSampler(len(dataset), args.batch_size, base.seed, 0, args.steps)
        preloaded = Preloaded(dataset, sampler)
        runs: dict[str, tuple[PrismDataset, int]] = {
            "model_alone": (preloaded, 0),
            "full_step": (dataset, args.workers),
        }
        figures: dict[str, list[float]] = {name: [] for name in runs}
        for repeat in range(args.repeats):
            for name in sorted(runs, reverse=bool(repeat % 2)):
                source, workers = runs[name]
                cfg = dataclasses.replace(base, out=root / f"{name}_{repeat}", num_workers=workers)
                Trainer(cfg).fit(source)
                figures[name].append(samples_per_s(cfg.out, args.warmup, args.batch_size))
    ratios = [f / m for f, m in zip(figures["full_step"], figures["model_alone"], strict=True)]
    result = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads",
        "device": str(Trainer(base).device),
        "args": {k: str(v) for k, v in dataclasses.asdict(args).items()},
        "samples_per_s_model_alone": round(max(figures["model_alone"]), 1),
        "samples_per_s_full_step": round(max(figures["full_step"]), 1),
        "ratio": round(max(figures["full_step"]) / max(figures["model_alone"]), 3),
        "ratio_median_of_pairs": round(statistics.median(ratios), 3),
        "runs": {name: [round(v, 1) for v in values] for name, values in figures.items()},
    }
    print(json.dumps(result, indent=1))
    out = args.json or Path(__file__).with_suffix(".json")
    out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
