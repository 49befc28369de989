"""LeRobot's feature statistics (``meta/stats.json``, the ``stats/…`` columns of the episodes), as
``lerobot.datasets.compute_stats`` computes them, in numpy alone.

lerobot computes them per episode (``compute_episode_stats``) and aggregates the episodes
(``aggregate_stats``): min, max, mean, std, count and the quantiles q01, q10, q50, q90, q99 of each
entry of a feature. Within an episode the quantiles come from a histogram of 5000 bins spanning the
episode's range (``RunningQuantileStats``, fed the episode as one batch); an image feature's
statistics are per channel over a sample of the episode's frames (``sample_indices``), scaled to
[0, 1], of shape (3, 1, 1), with ``count`` the number of frames sampled. Across episodes the mean
and std are pooled exactly, weighted by count; quantiles cannot be pooled, so the aggregate keeps
the envelope: the smallest episode value of q01, q10, q50 and the largest of q90, q99 (lerobot's
main branch since its PR #3804; 0.6.1 and older averaged them weighted by count). Inputs are
promoted to at least float32 before squaring, as lerobot 0.6.1 does (0.4.4 and 0.5.0 squared uint8
images in uint8, which wraps around).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: The quantiles and their keys (``q{percent:02d}``), lerobot's DEFAULT_QUANTILES.
QUANTILES: dict[str, float] = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
BINS = 5000  # histogram bins per entry (RunningQuantileStats' num_quantile_bins)
Stats = dict[str, np.ndarray]


def _quantile(hist: np.ndarray, edges: np.ndarray, target: float) -> float:
    """The value below which ``target`` counts of the histogram lie, linear within a bin."""
    cumsum = np.cumsum(hist)
    idx = int(np.searchsorted(cumsum, target))
    if idx == 0:
        return float(edges[0])
    if idx >= len(cumsum):
        return float(edges[-1])
    before = cumsum[idx - 1]
    inside = cumsum[idx] - before
    if inside == 0:
        return float(edges[idx])
    return float(edges[idx] + (target - before) / inside * (edges[idx + 1] - edges[idx]))


def column_stats(x: np.ndarray, count: int | None = None) -> Stats:
    """Statistics of each column of ``x`` (N, D): each (D,), ``count`` (1,) = ``count`` or N.

    Fewer than two rows give lerobot's fallback: numpy's std and every quantile the mean.
    """
    x = x.astype(np.result_type(x.dtype, np.float32), copy=False)
    n = len(x)
    out: Stats = {"min": np.min(x, axis=0), "max": np.max(x, axis=0), "mean": np.mean(x, axis=0)}
    if n < 2:
        out["std"] = np.std(x, axis=0)
        out |= {key: out["mean"].copy() for key in QUANTILES}
    else:
        out["std"] = np.sqrt(np.maximum(0, np.mean(x**2, axis=0) - out["mean"] ** 2))
        edges = [
            np.linspace(lo - 1e-10, hi + 1e-10, BINS + 1) for lo, hi in zip(out["min"], out["max"])
        ]
        hists = [np.histogram(x[:, i], bins=edges[i])[0] for i in range(x.shape[1])]
        for key, q in QUANTILES.items():
            out[key] = np.array([_quantile(h, e, q * n) for h, e in zip(hists, edges)])
    out["count"] = np.array([n if count is None else count])
    return out


def vector_stats(values: np.ndarray) -> Stats:
    """An episode's statistics of a feature of shape (1,) given as (T,), or of shape (D,) given as
    (T, D): each statistic (1,) or (D,)."""
    return column_stats(values.reshape(len(values), -1))


def sample_indices(length: int) -> np.ndarray:
    """The frames of an episode of ``length`` whose images lerobot's statistics read: all up to
    100, then about length^0.75 evenly spaced (at most 10 000)."""
    wanted = max(min(length, 100), min(int(length**0.75), 10_000))
    return np.round(np.linspace(0, length - 1, wanted)).astype(int)


def image_stats(frames: np.ndarray) -> Stats:
    """An episode's statistics of an image feature from its frames (T, H, W, 3) uint8: per channel
    in [0, 1], each (3, 1, 1), over the sampled frames (downsampled from 300 px up, as lerobot's
    ``auto_downsample_height_width``)."""
    sampled = frames[sample_indices(len(frames))]
    height, width = sampled.shape[1:3]
    if max(height, width) >= 300:
        step = int(width / 150) if width > height else int(height / 150)
        sampled = sampled[:, ::step, ::step]
    stats = column_stats(sampled.reshape(-1, sampled.shape[-1]), count=len(sampled))
    return {k: v if k == "count" else (v / 255.0).reshape(-1, 1, 1) for k, v in stats.items()}


def aggregate(episodes: Sequence[Stats]) -> Stats:
    """One feature's statistics over episodes: min and max of theirs, mean and std pooled by
    count, the quantiles' envelope (see the module docstring)."""
    means = np.stack([s["mean"] for s in episodes])  # (E, *shape)
    counts = np.stack([s["count"] for s in episodes])  # (E, 1)
    total = counts.sum(axis=0)  # (1,): broadcasts against each statistic
    counts = counts.reshape(len(episodes), *([1] * (means.ndim - 1)))
    mean = (means * counts).sum(axis=0) / total
    pooled = (np.stack([s["std"] ** 2 for s in episodes]) + (means - mean) ** 2) * counts
    out: Stats = {
        "min": np.min(np.stack([s["min"] for s in episodes]), axis=0),
        "max": np.max(np.stack([s["max"] for s in episodes]), axis=0),
        "mean": mean,
        "std": np.sqrt(pooled.sum(axis=0) / total),
        "count": total,
    }
    for key, q in QUANTILES.items():
        values = np.stack([s[key] for s in episodes])
        out[key] = np.min(values, axis=0) if q <= 0.5 else np.max(values, axis=0)
    return out
