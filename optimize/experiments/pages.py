"""The experiments' pages: each result as ``<name>.json`` (every number) and ``<name>.md`` (its
table) in ``docs/results/``, and the figures beside them.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from morphgym import LINKS, Morphology
from optimize.experiments.scale import Scale

#: When this process began: a result's ``wall_s`` is the wall time of the script's invocation that
#: wrote it (a resumed script's covers only what it had left to do).
_STARTED = time.time()


def history_line(label: str, history: dict[str, Any]) -> str:
    """A sentence on a search's history (:func:`search_history`) for a result page."""
    if history["last_rise"] is None:
        return f"- {label}: no complete design."
    if history["flattened"]:
        verdict = "flattened (no rise over its last third)"
    else:  # a complete design: its late rise and noise are numbers
        below = "below" if history["flat_in_noise"] else "at least"
        verdict = (
            f"still rising in its last third by {history['late_rise']:.3f}, {below} one design's "
            f"standard error (<= {history['noise']:.3f} on its {history['episodes']} episodes): "
            + ("flat within the noise" if history["flat_in_noise"] else "not converged")
        )
    pruned = history["designs"] - history["complete"]
    stopped = f" ({pruned} stopped early by the pruner)" if pruned else ""
    return (
        f"- {label}: {history['designs']} designs{stopped}, best "
        f"{history['running_best'][-1]:.3f} ({history['score']}), last rise at design "
        f"{history['last_rise']}: {verdict}."
    )


def top_designs(
    searches: Mapping[str, dict[str, Any]],
) -> tuple[dict[str, list[dict[str, Any]]], list[str]]:
    """Each search's re-evaluated top designs (its ``best.json``'s ``top_k``) with their link
    lengths [cm], and the lines of a table of them beside the human design's, with the sum of the
    links after the torso (what "shorter links" is read from)."""
    rows = {
        group: [
            {
                "rank": i + 1,
                "trial": d["trial"],
                "value": d["value"],
                **{
                    f"{link} [cm]": v
                    for link, v in zip(
                        LINKS, lengths_cm(Morphology.from_any(d["morph"])), strict=True
                    )
                },
            }
            for i, d in enumerate(best["top_k"])
        ]
        for group, best in searches.items()
    }
    human = lengths_cm(Morphology.human())
    lines = [
        "Top designs of each search (re-evaluated on its top-k episodes), link lengths [cm]; "
        "after the torso: the sum of the links beyond it.",
        "",
        "| search | rank | trial | value | " + " | ".join(LINKS) + " | after the torso |",
        "|---|---|---|---|" + "---|" * (len(LINKS) + 1),
        *(
            f"| {group} | {d['rank']} | {d['trial']} | {d['value']:.3f} | "
            + " | ".join(f"{d[f'{link} [cm]']:.1f}" for link in LINKS)
            + f" | {sum(d[f'{link} [cm]'] for link in LINKS[1:]):.1f} |"
            for group, designs in rows.items()
            for d in designs
        ),
        f"| human | | | | {' | '.join(f'{v:.1f}' for v in human)} | {sum(human[1:]):.1f} |",
    ]
    return rows, lines


def write_result(
    name: str,
    scale: Scale,
    table: Iterable[dict[str, Any]],
    columns: Sequence[str],
    notes: Sequence[str] = (),
    **extra: Any,
) -> Path:
    """Writes ``<name>.json`` and ``<name>.md`` (a table, then ``notes``' lines) to
    ``scale.results`` (``docs/results/`` by default) and returns the md path."""
    rows = list(table)
    payload = {
        "experiment": name,
        "scale": dataclasses.asdict(scale)
        | {
            "base": dataclasses.asdict(scale.base),
            # the steps its policies trained, where the PRISM scales the fields above
            "target_train_steps": scale.target_train_steps,
            "multitask_train_steps": scale.multitask_train_steps,
        },
        "written": time.strftime("%Y-%m-%d %H:%M"),
        "wall_s": round(time.time() - _STARTED),
        "rows": rows,
        **extra,
    }
    lines = [
        f"| {' | '.join(columns)} |",
        f"|{'|'.join('---' for _ in columns)}|",
        *(f"| {' | '.join(_cell(row.get(c)) for c in columns)} |" for row in rows),
        *(["", *notes] if notes else []),
    ]
    return write_table(scale.results, name, payload, lines)


def write_table(folder: Path, name: str, payload: dict[str, Any], lines: Sequence[str]) -> Path:
    """Writes ``<name>.json`` (``payload``, every number) and ``<name>.md`` (``lines``, the
    table, also printed) to ``folder``; returns the md path."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.json").write_text(json.dumps(payload, indent=1, default=_jsonable))
    md = folder / f"{name}.md"
    md.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return md


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3f}"
    if (
        isinstance(value, list | tuple)
        and len(value) == 2
        and all(isinstance(v, float) for v in value)
    ):
        return f"{value[0]:.2f}–{value[1]:.2f}"
    return "" if value is None else str(value)


def _jsonable(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def fmt_design(design: Morphology) -> str:
    """Link deltas in cm, the non-zero ones only (``human`` when none)."""
    parts = [f"{k} {v * 100:+.1f}" for k, v in design.to_dict().items() if abs(v) > 5e-4]
    return ", ".join(parts) if parts else "human"


def fmt_camera(design: Morphology) -> str:
    """The camera mount's deltas from today's (forward and up in cm, pitch in degrees, positive
    tilts down), the non-zero ones only (``today's`` when none)."""
    units = {
        "camera_forward": (100, "cm"),
        "camera_height": (100, "cm"),
        "camera_pitch": (None, "°"),
    }
    parts = []
    for name, (scale, unit) in units.items():
        value = getattr(design, name)
        if abs(value) > 5e-4:
            shown = np.degrees(value) if scale is None else value * scale
            parts.append(f"{name[7:]} {shown:+.1f} {unit}")
    return ", ".join(parts) if parts else "today's"


def lengths_cm(design: Morphology) -> list[float]:
    """Link lengths [cm] in ``LINKS`` order."""
    lengths = design.lengths()
    return [lengths[k] * 100 for k in LINKS]


def save_figure(name: str, scale: Scale, fig: Any) -> Path:
    """Saves a matplotlib ``Figure`` as ``<name>.png`` in ``scale.results`` (``docs/results/``)."""
    scale.results.mkdir(parents=True, exist_ok=True)
    path = scale.results / f"{name}.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    print(f"experiments: wrote {path}")
    return path


def design_bars(
    name: str,
    scale: Scale,
    rows: Sequence[dict[str, Any]],
    series: dict[str, tuple[str, str]],
    title: str,
    width: float,
) -> Path:
    """Saves ``<name>.png`` (:func:`save_figure`): reach success per design (the rows'
    ``design``), one bar per series with its 95 % interval; ``series`` maps a bar's label to the
    rows' columns of its rate and its interval. ``width`` [in] of the figure, ``title`` above it."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, 3.6))
    ax = fig.add_subplot()
    grouped_bars(
        ax,
        [r["design"] for r in rows],
        {label: [r[rate] for r in rows] for label, (rate, _) in series.items()},
        {label: [r[ci] for r in rows] for label, (_, ci) in series.items()},
    )
    ax.set_ylabel(f"reach success ({episodes_label(scale)})")
    ax.set_ylim(0, 1.05)
    ax.set_title(title)
    return save_figure(name, scale, fig)


def episodes_label(scale: Scale) -> str:
    """What a pooled rate of the scale is out of: ``64 held-out episodes × 2 seeds``."""
    seeds = f" × {scale.train_seeds} seeds" if scale.train_seeds > 1 else ""
    return f"{scale.eval_episodes} held-out episodes{seeds}"


def history_figure(name: str, scale: Scale, histories: dict[str, dict[str, Any]]) -> Path:
    """Saves ``<name>_searches.png``: each search's value per design (dots) and its running best
    (a step line) against the designs evaluated, and over the last third a dotted line one design's
    standard error below the final best (:func:`search_history`'s ``noise``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 3.6))
    ax = fig.add_subplot()
    for i, (label, h) in enumerate(histories.items()):
        x = np.arange(1, h["designs"] + 1)
        values = np.array([np.nan if v is None else v for v in h["values"]], dtype=float)
        best = np.array([np.nan if v is None else v for v in h["running_best"]], dtype=float)
        ax.plot(x, values, "o", color=f"C{i}", alpha=0.35, ms=3)
        state = (
            "flattened"
            if h["flattened"]
            else "flat within the noise"
            if h["flat_in_noise"]
            else "still rising"
        )
        ax.step(x, best, where="post", color=f"C{i}", label=f"{label} ({state})")
        if h["noise"] is not None and h["designs"] >= 3:
            top, start = h["running_best"][-1], h["designs"] * 2 // 3
            ax.hlines(top - h["noise"], start, h["designs"], colors=f"C{i}", linestyles=":")
    ax.set_xlabel("designs evaluated (pruned ones: no dot); dotted: best − one standard error")
    ax.set_ylabel("value (dots), running best (line)")
    ax.set_title(f"searches, scale {scale.name!r}")
    ax.legend(fontsize=8, loc="center left")  # the dotted lines lie at the lower right
    return save_figure(f"{name}_searches", scale, fig)


def grouped_bars(
    ax: Any,
    groups: Sequence[str],
    series: dict[str, Sequence[float]],
    errors: dict[str, Sequence[tuple[float, float]]] | None = None,
) -> None:
    """Bars per group, one colour per series; ``errors`` are (low, high) intervals per bar."""
    width = 0.8 / len(series)
    x = np.arange(len(groups))
    for i, (label, values) in enumerate(series.items()):
        pos = x - 0.4 + width * (i + 0.5)
        yerr = None
        if errors and label in errors:
            lo_hi = np.asarray(errors[label], dtype=float)
            v = np.asarray(values, dtype=float)
            yerr = np.vstack([v - lo_hi[:, 0], lo_hi[:, 1] - v]).clip(min=0)
        ax.bar(pos, values, width, label=label, yerr=yerr, capsize=3)
    ax.set_xticks(x, groups)
    ax.legend()
