"""DAgger rounds (Ross et al. 2011): ``magic dagger`` and :func:`dagger`.

Round r rolls out the policy of round r − 1 (round 0: ``--policy``) on random designs, executes the
expert's action instead with probability ``beta`` per step, labels *every* visited state with the
expert's action (a *patient* expert by default: no timeout moves its plan on, and pick's plan
follows the cube; ``--labels expert`` labels with the plan as it runs when it collects), and
writes the rollouts as shards of ``source = "policy+expert-labels"`` (docs/dataset.md). It then
trains on the union of the expert data and every round so far, starting from the previous policy's
weights (``--finetune``, default) or from scratch. Each round lives in ``<out>/round-<r>/``
(``data/`` and ``policy/``): rollout units are atomic shards and training resumes, so a rerun after
a kill picks up where it stopped.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, cast

import numpy as np
import tyro
from tqdm import tqdm

from optimize.errors import OptimizeError

if TYPE_CHECKING:
    import gymnasium as gym

    from morphgym.env import MorphEnv
    from morphgym.experts import Expert
    from prism.policy import ChunkFollower, Mode, Policy

ROLLOUT_SEED = 2_000_000
"""Rollout seeds start here: apart from collection (0 …) and evaluation (10⁶ …)."""


class DaggerError(OptimizeError):
    """A bad DAgger setting."""


@dataclasses.dataclass(frozen=True)
class DaggerConfig:
    """DAgger: roll out a PRISM policy, label every visited state with the expert, retrain."""

    policy: Annotated[Path, tyro.conf.arg(help="PRISM run (folder) that round 1 rolls out")]
    data: Annotated[tuple[Path, ...], tyro.conf.arg(help="the expert dataset folder(s)")]
    out: Annotated[Path, tyro.conf.arg(help="DAgger folder: round-<r>/data, round-<r>/policy")] = (
        Path("runs/dagger")
    )
    task: Annotated[
        tuple[str, ...],
        tyro.conf.arg(
            help="the task(s) rolled out: reach, pick, place or close; several for a "
            "multi-task policy, each with --episodes rollouts a round"
        ),
    ] = ("reach",)
    rounds: Annotated[int, tyro.conf.arg(help="DAgger rounds")] = 2
    episodes: Annotated[int, tyro.conf.arg(help="rollouts per round (per task)")] = 200
    beta: Annotated[
        float, tyro.conf.arg(help="chance per step that the expert's action is executed")
    ] = 0.3
    max_steps: Annotated[int, tyro.conf.arg(help="rollout length cap [steps]")] = 80
    mode: Annotated[
        str, tyro.conf.arg(help="the branch that drives: onboard (π_R) or privileged")
    ] = "onboard"
    steps: Annotated[int, tyro.conf.arg(help="training steps per round")] = 4000
    finetune: Annotated[
        bool, tyro.conf.arg(help="start each round from the previous weights (else from scratch)")
    ] = True
    seed: Annotated[int, tyro.conf.arg(help="rollout seed of round 1, episode 0")] = ROLLOUT_SEED
    workers: Annotated[int, tyro.conf.arg(help="rollout processes")] = 2
    unit_size: Annotated[int, tyro.conf.arg(help="rollouts per shard")] = 8
    labels: Annotated[
        str,
        tyro.conf.arg(
            help="patient: the expert labels without timeouts and follows the task's state "
            "(pick: the cube where it lies, a lost grasp approached again); expert: its own "
            "plan as when it collects, timeouts moving it on"
        ),
    ] = "patient"
    cache_images: Annotated[
        bool, tyro.conf.arg(help="hold the training images in memory (faster; needs the RAM)")
    ] = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "policy", Path(self.policy))
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "data", tuple(Path(d) for d in self.data))
        for name in ("rounds", "episodes", "max_steps", "steps", "workers", "unit_size"):
            if getattr(self, name) < 1:
                raise DaggerError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.beta <= 1.0:
            raise DaggerError(f"beta must lie in [0, 1], got {self.beta}")
        if isinstance(self.task, str):  # one task, as before several were allowed
            object.__setattr__(self, "task", (self.task,))
        unknown = [t for t in self.task if t not in ("reach", "pick", "place", "close")]
        if unknown or not self.task or len(set(self.task)) < len(self.task):
            raise DaggerError(
                f"task {self.task!r}: give distinct tasks of reach, pick, place, close"
            )
        if self.labels not in ("patient", "expert"):
            raise DaggerError(f"labels {self.labels!r} is not 'patient' or 'expert'")
        if self.mode not in ("onboard", "privileged"):
            raise DaggerError(f"mode {self.mode!r} is not 'onboard' or 'privileged'")
        if not (self.policy / "checkpoint.pt").exists() and not self.policy.is_file():
            raise DaggerError(f"--policy {str(self.policy)!r} holds no PRISM checkpoint")
        missing = [str(d) for d in self.data if not d.is_dir()]
        if missing or not self.data:
            raise DaggerError(f"--data needs existing dataset folders; missing: {missing or '[]'}")

    def round_seed(self, r: int) -> int:
        """Seed of round ``r``'s first rollout (1-based rounds); rounds never share seeds."""
        return self.seed + (r - 1) * self.episodes


# ------------------------------------------------------------------------------ rollouts
_WORKER: dict[str, Any] = {}


def _rollout_unit(
    policy: str,
    mode: str,
    task: str,
    image_size: int,
    seeds: list[int],
    beta: float,
    max_steps: int,
    path: str,
    labels: str = "patient",
) -> dict[str, Any]:
    """Rolls out ``seeds`` with ``policy`` (expert mixed in) and writes one shard at ``path``."""
    import gymnasium as gym
    import torch

    import morphgym
    from morphgym.dataset import write_shard
    from morphgym.episode import record_episode
    from prism import ChunkFollower, load_policy

    torch.set_num_threads(1)
    key = (policy, task, image_size)
    if _WORKER.get("key") != key:
        pol = load_policy(policy)
        # A policy trained across camera mounts rolls out in an env whose designs move it too.
        camera = len(pol.stats.morph_mean) > len(morphgym.LINKS)
        env = gym.make(
            morphgym.ENV_IDS[task], morph="random", image_size=image_size, camera_design=camera
        )
        _WORKER.update(key=key, env=env, expert=morphgym.make_expert(env), pol=pol)
    env, expert, pol = _WORKER["env"], _WORKER["expert"], _WORKER["pol"]
    # a chunked head acts as in evaluation: the temporal ensemble of its chunks
    follower = ChunkFollower(pol, 1) if pol.action_chunk > 1 else None
    expert.patient = labels == "patient"
    episodes, successes, t0 = [], 0, time.perf_counter()
    for seed in seeds:
        if follower is not None:
            follower.reset(0)
        rng = np.random.default_rng([seed, 0xDA66])
        label = _mixed(env, expert, pol, follower, mode, beta, rng)  # type: ignore[arg-type]  # a checked str
        episode, _ = record_episode(
            env, label, seed, expert=expert, source="policy+expert-labels", max_steps=max_steps
        )
        successes += episode.success
        episodes.append(episode)
    stats = {"seeds": seeds, "successes": successes, "wall_s": time.perf_counter() - t0}
    write_shard(Path(path), episodes, stats, morphgym.ENV_IDS[task], image_size)
    return stats


def _mixed(
    env: gym.Env,
    expert: Expert,
    pol: Policy,
    follower: ChunkFollower | None,
    mode: Mode,
    beta: float,
    rng: np.random.Generator,
) -> Callable[[dict[str, Any]], tuple[np.ndarray, np.ndarray]]:
    """A rollout's step (``morphgym.episode.record_episode``'s ``label``): the expert labels the
    state, and the env executes that label with chance ``beta`` (one ``rng`` draw a step), else
    the policy's action (a chunked head's temporal ensemble through ``follower``)."""
    u = cast("MorphEnv", env.unwrapped)

    def label(obs: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        action = expert.act(obs)
        ensembled = None
        if follower is not None:  # every step, the expert's too: the chunks follow the episode
            ensembled = follower.act(obs, 0, mode)
        if rng.random() < beta:
            return action, action
        executed = np.asarray(pol.act(obs, mode=mode)) if ensembled is None else ensembled
        if pol.rotation_action == "target":  # the env and the dataset take a turn
            executed = u.delta_action(executed)
        return action, executed

    return label


def rollout_folders(cfg: DaggerConfig, r: int) -> list[Path]:
    """Round ``r``'s rollout folders: ``round-r/data`` for one task, ``round-r/data/<task>`` each
    for several (a dataset folder holds one task's shards)."""
    folder = cfg.out / f"round-{r}" / "data"
    return [folder] if len(cfg.task) == 1 else [folder / task for task in cfg.task]


def rollouts(cfg: DaggerConfig, r: int, policy: Path, image_size: int) -> list[Path]:
    """Round ``r``'s rollout shards (the missing units only), ``cfg.episodes`` per task; returns
    their folders (`rollout_folders`)."""
    from morphgym.dataset import shard_name
    from morphgym.workers import WorkerPool

    folders = rollout_folders(cfg, r)
    first = cfg.round_seed(r)
    units = -(-cfg.episodes // cfg.unit_size)
    todo = []
    for task, folder in zip(cfg.task, folders, strict=True):
        folder.mkdir(parents=True, exist_ok=True)
        for tmp in folder.glob("*.tmp"):
            tmp.unlink()
        for unit in range(units):
            end = first + min((unit + 1) * cfg.unit_size, cfg.episodes)
            seeds = list(range(first + unit * cfg.unit_size, end))
            if not (folder / shard_name(unit)).exists():
                todo.append((task, seeds, folder / shard_name(unit)))
    total = units * len(folders)
    bar = tqdm(total=total, initial=total - len(todo), desc=f"dagger round {r}", unit="shard")
    calls = [
        (
            str(policy),
            cfg.mode,
            task,
            image_size,
            seeds,
            cfg.beta,
            cfg.max_steps,
            str(path),
            cfg.labels,
        )
        for task, seeds, path in todo
    ]
    # Processes even for one worker, as always: the rollouts' policy copy and renderers go with
    # them, and the trainer that runs next in this process has its memory back.
    with WorkerPool(cfg.workers, "process") as pool:
        for _ in pool.map(_rollout_unit, calls):
            bar.update(1)
    bar.close()
    return folders


# ------------------------------------------------------------------------------ the rounds
def dagger(cfg: DaggerConfig) -> list[Path]:
    """Runs (or resumes) every round; returns the policy folder of each round."""
    from prism import PrismDataset, Trainer, load_policy

    start = load_policy(cfg.policy)
    base = dataclasses.replace(start.config, progress=True, resume=True, steps=cfg.steps)
    image_size = start.model.normalizer.stats.image_size
    folders, policies, previous = [], [], cfg.policy
    for r in range(1, cfg.rounds + 1):
        folders += rollouts(cfg, r, previous, image_size)
        out = cfg.out / f"round-{r}" / "policy"
        train_cfg = dataclasses.replace(base, out=out, init=previous if cfg.finetune else None)
        done = (out / "checkpoint.pt").exists() and load_policy(out).step >= cfg.steps
        if not done:
            union = PrismDataset([*cfg.data, *folders], cache_images=cfg.cache_images)
            Trainer(train_cfg).fit(union)
        (cfg.out / "dagger.json").write_text(
            json.dumps(
                {"config": {k: str(v) for k, v in dataclasses.asdict(cfg).items()}, "rounds": r},
                indent=1,
            )
        )
        policies.append(out)
        previous = out
        print(f"dagger: round {r} policy in {out}", file=sys.stderr)
    return policies


def dagger_cost(policies: list[Path], workers: int) -> float:
    """What the rounds of ``policies`` (``dagger``'s return) cost [s], as recorded on disk: each
    round's rollout units' wall shared among ``workers``, plus its training time."""
    from morphgym.dataset import read_shard_attrs, shard_paths

    cost = 0.0
    for policy in policies:
        units = [
            u for folder in _round_folders(policy.parent / "data") for u in shard_paths(folder)
        ]
        cost += sum(read_shard_attrs(u)["wall_s"] for u in units) / workers
        records = [json.loads(x) for x in (policy / "metrics.jsonl").read_text().splitlines()]
        cost += max(r.get("time_s", 0.0) for r in records)
    return cost


def _round_folders(data: Path) -> list[Path]:
    """A round's rollout folders: ``data`` itself, or its task subfolders (several tasks)."""
    subfolders = sorted(d for d in data.iterdir() if d.is_dir())
    return subfolders or [data]


def main(argv: list[str] | None = None) -> int:
    try:
        cfg = tyro.cli(DaggerConfig, args=argv, prog="magic dagger")
        dagger(cfg)
    except DaggerError as error:
        print(f"magic dagger: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
