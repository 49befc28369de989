"""Cross-morphology data collection (Algorithm 1 of the paper): ``magic collect`` and :func:`collect`.

Sample a design, reset, plan, execute, keep only successes, until N successful episodes. Attempt ``i``
uses episode seed ``seed + i``; with ``--morph random`` that seed also draws the design, so an attempt
is the same on any worker and any backend. Attempts are grouped into work units of ``unit_size``; a
unit writes one shard (complete or absent) holding its successes. The dataset is the first N successes
in attempt order, whatever the number of workers: a rerun skips the units on disk, and units computed
past N are dropped.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import time
from collections.abc import Generator, Iterator
from pathlib import Path
from typing import Annotated, Any, Literal

import gymnasium as gym
import imageio.v2 as imageio
import mujoco
import numpy as np
import tyro
from tqdm import tqdm

from morphgym import constants as C
from morphgym.constants import LINKS
from morphgym.dataset import (
    Episode,
    episode_groups,
    keep_first,
    read_shard_attrs,
    shard_name,
    shard_paths,
    write_shard,
)
from morphgym.episode import record_episode
from morphgym.errors import EnvConfigError
from morphgym.experts import make_expert
from morphgym.experts.place import INSERT_TOL, RELEASE_EARLY, check_insert_tol
from morphgym.mjcf import TASKS, build_model
from morphgym.morphology import DESIGN_VARIABLES, Morphology
from morphgym.registration import ENV_IDS
from morphgym.rendering import side_by_side
from morphgym.schema import FORMAT_VERSION
from morphgym.spatial import axis_angle_quat, quat_mul
from morphgym.tasks.place import PlaceTask
from morphgym.workers import WorkerPool

NOISE_FIELDS = ("noise_xyz", "noise_rot", "kick_prob")
#: The renderer of each backend's images, recorded in every shard (``renderer``).
RENDERER = "mujoco-opengl"
WARP_RENDERER = "mujoco_warp-raycast"
KICK_SCALE = 4.0  # a kick is this many times the step noise


@dataclasses.dataclass(frozen=True)
class CollectConfig:
    """Collect N successful expert demonstrations into a dataset folder."""

    task: Annotated[str, tyro.conf.arg(help=f"one of {TASKS}")] = "pick"
    episodes: Annotated[int, tyro.conf.arg(help="successful episodes to keep (N)")] = 20
    morph: Annotated[
        str, tyro.conf.arg(help="'random' (Algorithm 1), 'human', or a JSON list/dict of deltas")
    ] = "random"
    workers: Annotated[int, tyro.conf.arg(help="parallel workers (processes or Ray tasks)")] = 1
    backend: Annotated[
        Literal["process", "ray", "warp"],
        tyro.conf.arg(
            help="how attempts run: worker processes, Ray tasks, or each unit's attempts as one "
            "batch of worlds on MuJoCo Warp (--unit-size worlds; the warp extra)"
        ),
    ] = "process"
    device: Annotated[
        str | None, tyro.conf.arg(help="warp device for --backend warp (default: warp's, a GPU)")
    ] = None
    ray_address: Annotated[
        str | None, tyro.conf.arg(help="Ray cluster address; default starts a local Ray")
    ] = None
    out: Annotated[Path, tyro.conf.arg(help="dataset folder")] = Path("runs/data")
    seed: Annotated[int, tyro.conf.arg(help="seed of attempt 0; attempt i uses seed + i")] = 0
    image_size: Annotated[int, tyro.conf.arg(help="onboard image side [px]")] = 150
    unit_size: Annotated[int, tyro.conf.arg(help="attempts per work unit (one shard each)")] = 8
    max_attempts: Annotated[
        int, tyro.conf.arg(help="give up after this many attempts (0: 20 x episodes)")
    ] = 0
    video: Annotated[int, tyro.conf.arg(help="save this many episodes as mp4")] = 0
    noise_xyz: Annotated[
        float, tyro.conf.arg(help="DART: std of the noise added to each executed dx, dy, dz [m]")
    ] = 0.0
    noise_rot: Annotated[
        float, tyro.conf.arg(help="DART: std of the executed rotation's noise per axis [rad]")
    ] = 0.0
    kick_prob: Annotated[
        float, tyro.conf.arg(help="DART: chance per step of a kick of 4 x the noise instead")
    ] = 0.0
    rotation_schedule: Annotated[
        Literal["fast", "slerp"],
        tyro.conf.arg(help="expert's turn: fast (at once) or slerp (spread along the approach)"),
    ] = "fast"
    camera_design: Annotated[
        bool,
        tyro.conf.arg(
            help="the camera mount is part of the design: --morph random draws it too and the "
            "dataset's morph holds it (10 values; beyond the paper, docs/robot.md)"
        ),
    ] = False
    insert_tol: Annotated[
        float | None,
        tyro.conf.arg(
            help="place: how near the insertion point the expert's hand comes before it releases "
            f"[m] (default {INSERT_TOL}; {RELEASE_EARLY} lets go sooner)"
        ),
    ] = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))  # a str from Python callers, too
        if self.task not in TASKS:
            raise EnvConfigError(f"unknown task {self.task!r}; valid tasks are {list(TASKS)}")
        for name in ("episodes", "workers", "unit_size", "image_size"):
            if getattr(self, name) < 1:
                raise EnvConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.max_attempts < 0 or self.video < 0:
            raise EnvConfigError("max_attempts and video must be >= 0")
        for name in NOISE_FIELDS:
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0) or (name == "kick_prob" and value > 1):
                bound = "in [0, 1]" if name == "kick_prob" else ">= 0"
                raise EnvConfigError(f"{name} must be {bound}, got {value}")
        if self.backend == "warp" and self.workers != 1:
            raise EnvConfigError(
                f"workers={self.workers} with backend 'warp': a warp unit is one batch of "
                "--unit-size worlds in this process; set --unit-size for more at once"
            )
        design = parse_morph(self.morph)  # fail early on a bad design
        if isinstance(design, Morphology) and not (design.default_camera or self.camera_design):
            raise EnvConfigError(
                f"--morph {self.morph} moves the camera off today's mount: add --camera-design"
            )
        if self.insert_tol is not None:
            check_insert_tol(self.insert_tol, self.task)

    @property
    def attempt_limit(self) -> int:
        return self.max_attempts or 20 * self.episodes

    def dataset_key(self) -> dict[str, Any]:
        """The settings that define the episodes; a rerun into the same folder must match.

        The noise settings, a rotation schedule other than ``fast`` and a place insert tolerance
        other than ``INSERT_TOL`` join only when set, so that an older folder keeps its key."""
        key = {k: getattr(self, k) for k in ("task", "morph", "seed", "image_size", "unit_size")}
        if self.backend == "warp":  # its images come from another renderer: never one folder
            key["renderer"] = WARP_RENDERER
        if self.camera_design:  # the camera mount varies too (2026-12-21): (10,) morph
            key["camera_design"] = True
        key |= {k: getattr(self, k) for k in NOISE_FIELDS if getattr(self, k)}
        if self.rotation_schedule != "fast":
            key["rotation_schedule"] = self.rotation_schedule
        if self.task == "place":  # its success gained a hold on 2026-12-17: older folders differ
            key["hold_steps"] = PlaceTask.hold_steps
            if self.insert_tol is not None and self.insert_tol != INSERT_TOL:
                key["insert_tol"] = self.insert_tol
        return key


def parse_morph(spec: str) -> Morphology | str:
    """'random', 'human' or a JSON list/dict of deltas."""
    if spec == "random":
        return "random"
    if spec == "human":
        return Morphology.human()
    try:
        value = json.loads(spec)
    except json.JSONDecodeError:
        raise EnvConfigError(
            f"--morph {spec!r} is not 'random', 'human' or JSON (a list of 7 deltas or a dict)"
        ) from None
    return Morphology.from_any(value)


# ---------------------------------------------------------------------------- one work unit
_ENVS: dict[tuple, tuple[gym.Env, Any]] = {}  # per worker process: env and expert, built once


def _env_and_expert(
    task: str,
    morph: str,
    image_size: int,
    schedule: str = "fast",
    insert_tol: float | None = None,
    camera_design: bool = False,
) -> tuple[gym.Env, Any]:
    key = (task, morph, image_size, schedule, insert_tol, camera_design)
    if key not in _ENVS:
        env = gym.make(
            ENV_IDS[task],
            morph=parse_morph(morph),
            image_size=image_size,
            camera_design=camera_design,
        )
        _ENVS[key] = (env, make_expert(env, schedule, insert_tol))
    return _ENVS[key]


def unit_stats(
    unit: int, outcomes: list[tuple[Episode, str | None, bool]], t0: float
) -> tuple[list[Episode], dict[str, Any]]:
    """A unit's kept episodes and statistics from its attempts' ``(episode, the expert's failure
    or None, whether the simulation went unstable)``, in attempt order (both backends)."""
    kept, attempts = [], []
    for episode, failure, unstable in outcomes:
        reason = None if episode.success else (failure or "timeout")
        if unstable:
            reason = "sim_unstable"
        attempts.append({"seed": episode.seed, "morph": episode.morph.tolist(), "failure": reason})
        if episode.success:
            kept.append(episode)
    stats = {
        "unit": unit,
        "attempts": attempts,
        "successes": len(kept),
        "steps": sum(len(e) for e, _, _ in outcomes),
        "wall_s": time.perf_counter() - t0,
    }
    return kept, stats


def design_variables(camera_design: bool) -> list[str]:
    """The names of a dataset's ``morph`` columns (root attribute ``design_variables``; a shard
    without it holds the seven links)."""
    return list(DESIGN_VARIABLES if camera_design else LINKS)


def noisy_action(
    action: np.ndarray, rng: np.random.Generator, noise: dict[str, float]
) -> np.ndarray:
    """DART (Laskey et al. 2017): the expert's ``action`` (8,) with Gaussian noise on the executed
    displacement (std ``noise_xyz`` [m] per axis) and rotation (a rotation vector of std
    ``noise_rot`` [rad] per axis, applied after the expert's); with probability ``kick_prob`` the
    noise of the step is ``KICK_SCALE`` times larger. The finger command is left as it is."""
    scale = KICK_SCALE if rng.random() < noise.get("kick_prob", 0.0) else 1.0
    out = np.array(action, dtype=np.float64)
    out[:3] += rng.normal(0.0, scale * noise.get("noise_xyz", 0.0), 3)
    rotvec = rng.normal(0.0, scale * noise.get("noise_rot", 0.0), 3)
    angle = float(np.linalg.norm(rotvec))
    if angle > 0:
        out[3:7] = quat_mul(axis_angle_quat(rotvec / angle, angle), out[3:7])
    return out.astype(np.float32)


def run_episode(
    env: gym.Env, expert: Any, seed: int, noise: dict[str, float] | None = None
) -> tuple[Episode, dict[str, Any]]:
    """One expert episode from ``env.reset(seed=seed)``; returns the recording and the last info.

    With ``noise`` (DART) the env executes :func:`noisy_action` of the expert's action, seeded by
    the episode seed, while the episode records the clean expert action as the label and the
    executed one in ``executed_actions``.
    """
    rng = np.random.default_rng([seed, 0xDA27])

    def label(obs: dict[str, Any]) -> tuple[np.ndarray, np.ndarray | None]:
        action = expert.act(obs)
        return action, noisy_action(action, rng, noise) if noise else None

    source = "expert+noise" if noise else "expert"
    episode, result = record_episode(env, label, seed, expert=expert, source=source)
    return episode, result.info


def run_unit(cfg_key: dict[str, Any], unit: int, out: str) -> dict[str, Any]:
    """Runs the attempts of work unit ``unit`` and writes its shard; returns its statistics."""
    env, expert = _env_and_expert(
        cfg_key["task"],
        cfg_key["morph"],
        cfg_key["image_size"],
        cfg_key.get("rotation_schedule", "fast"),
        cfg_key.get("insert_tol"),
        cfg_key.get("camera_design", False),
    )
    first = cfg_key["seed"] + unit * cfg_key["unit_size"]
    t0 = time.perf_counter()
    noise = {k: cfg_key[k] for k in NOISE_FIELDS if cfg_key.get(k)}
    outcomes = []
    for seed in range(first, first + cfg_key["unit_size"]):
        episode, info = run_episode(env, expert, seed, noise or None)
        outcomes.append((episode, expert.result.failure, bool(info.get("sim_unstable"))))
    kept, stats = unit_stats(unit, outcomes, t0)
    write_shard(
        Path(out) / shard_name(unit),
        kept,
        {
            **stats,
            "config": cfg_key,
            "backend": "mujoco",
            "renderer": RENDERER,
            "design_variables": design_variables(cfg_key.get("camera_design", False)),
        },
        ENV_IDS[cfg_key["task"]],
        cfg_key["image_size"],
    )
    return stats


# ---------------------------------------------------------------------------- workers
def _results(cfg: CollectConfig, units: Iterator[int]) -> Generator[dict[str, Any], None, None]:
    """Each unit's statistics as it finishes, ``cfg.workers`` units in flight (one worker: in this
    process, where no pickling happens and a kill leaves no orphan worker). Closing it stops the
    workers; units already running finish."""
    key, out = cfg.dataset_key(), str(cfg.out.resolve())  # a Ray worker's cwd is not ours
    if cfg.backend == "warp":  # one batch of worlds at a time, in this process
        from morphgym.warp.collect import run_unit_warp

        for unit in units:
            yield run_unit_warp(key, unit, out, cfg.device)
        return
    backend = "ray" if cfg.backend == "ray" else None
    with WorkerPool(cfg.workers, backend, ray_address=cfg.ray_address) as pool:
        yield from pool.map(run_unit, ((key, unit, out) for unit in units))


# ---------------------------------------------------------------------------- the driver
def _check_folder(cfg: CollectConfig) -> None:
    cfg.out.mkdir(parents=True, exist_ok=True)
    for tmp in cfg.out.glob("*.tmp"):
        tmp.unlink()  # left by a killed worker; never read
    meta = cfg.out / "collect.json"
    key = cfg.dataset_key()
    if meta.exists():
        old = json.loads(meta.read_text())
        if old.get("renderer", RENDERER) != key.get("renderer", RENDERER):
            raise EnvConfigError(
                f"{cfg.out} holds images of renderer {old.get('renderer', RENDERER)!r}; this run "
                f"renders with {key.get('renderer', RENDERER)!r} (backend {cfg.backend!r}). One "
                "dataset never mixes two renderers: use another --out."
            )
        if old != key:
            raise EnvConfigError(
                f"{cfg.out} holds a dataset collected with {old}; this run asks for {key}. "
                "Use another --out or the same settings."
            )
    else:
        meta.write_text(json.dumps(key, indent=2))


def _forget_trimmed(cfg: CollectConfig, done: dict[int, dict]) -> None:
    """A shard an earlier run trimmed to its first ``kept`` episodes (the unit that crossed that run's
    N) lost its other successes. A run that needs no more than those keeps it as ``kept`` successes;
    a run that needs more deletes it, so the unit is collected again in full (seeded: the same
    episodes, then the ones that were dropped)."""
    before = 0
    for unit in sorted(done):
        attrs = done[unit]
        kept = int(attrs.get("kept", attrs["successes"]))
        if kept < int(attrs["successes"]):
            if cfg.episodes > before + kept:
                (cfg.out / shard_name(unit)).unlink()
                del done[unit]
                continue
            attrs["successes"] = kept
        before += int(attrs["successes"])


def collect(cfg: CollectConfig) -> dict[str, Any]:
    """Runs (or resumes) a collection; returns the summary that is also written to summary.json."""
    _check_folder(cfg)
    done = {int(read_shard_attrs(p)["unit"]): read_shard_attrs(p) for p in shard_paths(cfg.out)}
    versions = sorted({attrs.get("format_version") for attrs in done.values()} - {FORMAT_VERSION})
    if versions:
        raise EnvConfigError(
            f"{cfg.out} holds shards of dataset format_version {versions}; this morphgym writes "
            f"version {FORMAT_VERSION} (docs/dataset.md: version 2 added obs/privileged/ee_cmd, "
            "3 obs_final). "
            "Collect into another --out, or delete the folder to collect it again."
        )
    _forget_trimmed(cfg, done)
    max_units = -(-cfg.attempt_limit // cfg.unit_size)
    if done:
        print(f"collect: resuming, {len(done)} unit(s) already in {cfg.out}")

    def prefix_successes() -> int:
        total = 0
        for unit in range(max_units):
            if unit not in done:
                break
            total += done[unit]["successes"]
        return total

    def needed() -> Iterator[int]:
        for unit in range(max_units):
            if prefix_successes() >= cfg.episodes:
                return
            if unit not in done:
                yield unit

    bar = tqdm(total=cfg.episodes, desc=f"collect {cfg.task}", unit="ep")
    before = min(prefix_successes(), cfg.episodes)  # kept from an earlier run
    bar.update(before)
    t0, steps = time.perf_counter(), 0
    results = _results(cfg, needed())
    try:
        for stats in results:
            done[stats["unit"]] = stats
            steps += stats["steps"]
            bar.n = min(prefix_successes(), cfg.episodes)
            attempts = sum(len(s["attempts"]) for s in done.values())
            rate = steps / (time.perf_counter() - t0)
            bar.set_postfix(attempts=attempts, steps_per_s=f"{rate:.0f}")
            bar.refresh()
            if prefix_successes() >= cfg.episodes:
                break
    finally:
        results.close()  # stops the workers; units still running finish and are dropped below
        bar.close()
    wall = time.perf_counter() - t0
    summary = _finalize(cfg, done, max_units)
    summary.update(
        {"wall_s": wall, "steps_this_run": steps, "steps_per_s": steps / wall if wall else 0.0}
    )
    summary["episodes_this_run"] = summary["episodes"] - before
    summary["successes_per_min"] = (
        summary["episodes_this_run"] / (wall / 60) if steps and wall else None
    )
    (cfg.out / "summary.json").write_text(json.dumps(summary, indent=2))
    if cfg.video:
        write_videos(cfg.out, cfg.video)
    print(
        f"collect: {summary['episodes']} episodes from {summary['attempts']} attempts "
        f"({summary['success_rate']:.0%}) in {cfg.out}; failures {summary['failures']}"
    )
    return summary


def _finalize(cfg: CollectConfig, done: dict[int, dict], max_units: int) -> dict[str, Any]:
    """Keeps the first N successes in attempt order: trims the unit that crosses N, drops later ones."""
    total, kept_units, attempts = 0, [], []
    for unit in range(max_units):
        if unit not in done or total >= cfg.episodes:
            break
        take = min(done[unit]["successes"], cfg.episodes - total)
        if take < done[unit]["successes"]:
            keep_first(cfg.out / shard_name(unit), take)
        for attempt in done[unit]["attempts"]:  # the attempts up to the last kept success
            if total >= cfg.episodes:
                break
            attempts.append(attempt)
            total += attempt["failure"] is None
        kept_units.append(unit)
    for path in shard_paths(cfg.out):
        if int(read_shard_attrs(path)["unit"]) not in kept_units:
            path.unlink()
    failures = collections.Counter(a["failure"] for a in attempts if a["failure"])
    by_design: dict[str, dict[str, int]] = {}
    for a in attempts:
        design = json.dumps(np.round(a["morph"], 4).tolist())
        entry = by_design.setdefault(design, {"attempts": 0, "successes": 0})
        entry["attempts"] += 1
        entry["successes"] += a["failure"] is None
        if a["failure"]:
            entry[a["failure"]] = entry.get(a["failure"], 0) + 1
    if total < cfg.episodes:
        print(f"collect: only {total} successes within {cfg.attempt_limit} attempts")
    return {
        "config": dataclasses.asdict(cfg) | {"out": str(cfg.out)},
        "episodes": total,
        "attempts": len(attempts),
        "success_rate": total / len(attempts) if attempts else 0.0,
        "failures": dict(failures),
        "by_design": by_design,
    }


# ---------------------------------------------------------------------------- videos
def write_videos(folder: Path, count: int) -> list[Path]:
    """Re-renders the first ``count`` episodes from their stored qpos: overview | onboard mp4s."""
    out = Path(folder) / "videos"
    out.mkdir(exist_ok=True)
    written: list[Path] = []
    for g in episode_groups(folder):
        if len(written) >= count:
            break
        model = build_model(Morphology.from_any(g.attrs["morph"]), str(g.attrs["task"]))
        data = mujoco.MjData(model)
        frames: list[np.ndarray] = []
        with mujoco.Renderer(model, *C.OVERVIEW_SIZE) as renderer:
            h = C.OVERVIEW_SIZE[0]
            with mujoco.Renderer(model, h, h) as onboard:
                for qpos in g["qpos"][:]:
                    data.qpos[:] = qpos
                    mujoco.mj_forward(model, data)
                    renderer.update_scene(data, camera="overview")
                    onboard.update_scene(data, camera="onboard")
                    frames.append(side_by_side(renderer.render(), onboard.render()))
        video = out / f"{g.attrs['task']}_seed{int(g.attrs['seed'])}.mp4"
        # imageio's stub wants List[ArrayLike] (invariant); its docs take any sequence of arrays.
        imageio.mimwrite(video, frames, fps=int(C.CONTROL_HZ), macro_block_size=1)  # type: ignore[arg-type]
        written.append(video)
    return written


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(CollectConfig, args=argv, prog="magic collect")
    summary = collect(cfg)
    return 0 if summary["episodes"] >= cfg.episodes else 1
