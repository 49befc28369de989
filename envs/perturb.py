"""Expert labels around the demonstrations: ``magic perturb`` and :func:`perturb`.

A demonstration shows the expert's action only on the states the expert itself visits: the hand on
its straight path, then 20 steps still at the goal. A policy that is a few centimetres off sees
states no demonstration holds, and a one-frame onboard policy has no way back
(docs/notebook/onboard-reach.md, "What makes π_R see"). This pass adds, for each demonstration,
``frames`` states near it: a recorded state with each arm joint moved uniformly within ±s rad, s
drawn per frame in [0.05, 1] × ``joints`` (collision-free, the hand above the table, as the reach
reset draws its start), rendered from the onboard camera and labelled with the expert's action
there, i.e. the correction back to the goal. Nothing is simulated forward, so a frame costs one
render. It is DART's idea (Laskey et al. 2017) without the rollouts, and the diversity of hand poses
it adds is what an image encoder needs to read the hand's pose on new episodes. Beyond the paper.

Each shard of the source dataset gives one shard of the same name in ``out`` (written atomically);
a rerun skips the shards on disk. Its episodes have ``source = "expert-perturbed"`` (one episode of
``frames`` unrelated steps per demonstration, same seed and design) and are kept by the PRISM reader
like relabelled rollouts.

The manipulation tasks (beyond the reach pass): the frames are drawn only from the phases in which a
moved arm leaves a state the simulator could hold (``PHASES``): pick's approach and descent (the cube
lies untouched on the table), place's carry and insertion (the cube moves with the closed hand) and
close's way to the door (rise, over the door, down in front of it). The expert's active waypoint at
each recorded step is found by replaying its plan on the recorded states (no simulation). A
one-frame policy cannot know the phase a state was drawn in, so the label is the expert's action
towards the waypoint of the recorded state *nearest* the moved hand (its phase capped at the last
one allowed, ``labels="nearest"``): below the approach height above the cube that is the
descent, not the approach. With ``labels="next"`` a frame whose hand has reached the last drawn
phase's waypoint, as the expert judges it (within its tolerances), takes the phase after it, as the
expert itself would move on: pick's grasp, place's release, close's first push. A hand at the
release point holding the cube is then told to open, as the demonstrations tell it there, not to
go on inserting with closed fingers. (Labelling with the drawn step's own phase, as the first
version did, gave conflicting labels near the phase boundaries;
docs/notebook/onboard-manipulation.md, "Perturbed frames on the manipulation tasks".)
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Annotated, Any, Literal

import h5py
import numpy as np
import tyro
from tqdm import tqdm

from morphgym.dataset import SOURCES, Episode, read_shard_attrs, shard_paths, write_shard
from morphgym.errors import EnvConfigError
from morphgym.morphology import Morphology
from morphgym.workers import WorkerPool

SOURCE = SOURCES[3]  # "expert-perturbed"
#: The expert waypoints (indices into its plan) during which a frame may be perturbed: the arm
#: touches nothing it would move (reach, pick, close) or carries the cube with it (place).
PHASES: dict[str, tuple[int, ...]] = {
    "reach": (0,),  # goal
    "pick": (0, 1),  # approach, descend
    "place": (0, 1),  # carry, insert
    "close": (0, 1, 2),  # rise, over-door, descend
}
HOLDING = frozenset({"place"})  # tasks whose perturbed hand carries the cube
#: How a frame's phase is chosen (``PerturbConfig.labels``): the nearest recorded state's phase,
#: capped at the last of ``PHASES`` (``nearest``); with ``next`` the phase after that one where the
#: hand has reached its waypoint.
LABELS = ("nearest", "next")
#: Tasks whose ``next`` label starts within the next waypoint's tolerances: place's release is
#: at the insertion point, and letting go within its 5 cm leaves the cube inside the 24 cm
#: cabinet, as the expert's own release would (pick's grasp would close above the cube).
LENIENT_NEXT = frozenset({"place"})
#: Lowest ee above the table for a perturbed frame [m]: pick's grasp point sits ~2 cm above it.
MIN_HEIGHT = {"reach": 0.05, "pick": 0.01, "place": 0.05, "close": 0.05}


@dataclasses.dataclass(frozen=True)
class PerturbConfig:
    """Expert-labelled frames near each demonstration of a dataset (docs/collection.md)."""

    data: Annotated[Path, tyro.conf.arg(help="an expert dataset folder (magic collect)")]
    out: Annotated[Path, tyro.conf.arg(help="folder of the perturbed shards")]
    frames: Annotated[int, tyro.conf.arg(help="perturbed states per demonstration")] = 32
    joints: Annotated[
        float, tyro.conf.arg(help="half-width of the uniform noise on each arm joint [rad]")
    ] = 0.2
    seed: Annotated[int, tyro.conf.arg(help="seed of the draws (with each episode's seed)")] = 0
    workers: Annotated[int, tyro.conf.arg(help="parallel worker processes")] = 1
    labels: Annotated[
        Literal["nearest", "next"],
        tyro.conf.arg(
            help="manipulation labels: the nearest recorded state's phase capped at the last "
            "drawn phase (nearest), or the phase after it where the hand reached that phase's "
            "waypoint (next: grasp, release, push)"
        ),
    ] = "nearest"

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", Path(self.data))
        object.__setattr__(self, "out", Path(self.out))
        # frames 0 is a config of no perturbed frames (magic run's --perturb.frames 0: the
        # paper's data); perturb() refuses it
        if self.frames < 0 or self.workers < 1:
            raise EnvConfigError(
                f"frames must be >= 0 and workers >= 1, got frames={self.frames}, "
                f"workers={self.workers}"
            )
        if not (np.isfinite(self.joints) and 0 < self.joints <= 1.0):
            raise EnvConfigError(f"joints must lie in (0, 1] rad, got {self.joints}")
        if self.labels not in LABELS:
            raise EnvConfigError(f"labels must be one of {LABELS}, got {self.labels!r}")
        if self.out.resolve() == self.data.resolve():
            raise EnvConfigError(
                f"out {str(self.out)!r} is the source folder; write the perturbed shards apart"
            )

    def key(self) -> dict[str, Any]:
        """The settings that define the frames; a rerun into the same folder must match."""
        return {"data": str(self.data.resolve()), "frames": self.frames, "joints": self.joints,
                "seed": self.seed, "labels": self.labels}  # fmt: skip

    def matches(self, stored: dict[str, Any]) -> bool:
        """Whether a ``perturb.json`` config was written with these settings (one written before
        ``labels`` existed had the ``nearest`` labels)."""
        return {"labels": "nearest", **stored} == self.key()


_WORKER: dict[str, Any] = {}


def _env(task: str, image_size: int, collected: dict[str, Any]) -> tuple[Any, Any]:
    """The worker's env and the expert that collected the shard (``collected``: the shard's
    collection key, whose rotation schedule and place insert tolerance the labels follow)."""
    import gymnasium as gym

    from morphgym.experts import make_expert
    from morphgym.registration import ENV_IDS

    schedule, tol = collected.get("rotation_schedule", "fast"), collected.get("insert_tol")
    camera = bool(collected.get("camera_design", False))  # its designs move the camera too
    if _WORKER.get("key") != (task, image_size, schedule, tol, camera):
        if "env" in _WORKER:
            _WORKER["env"].close()
        env = gym.make(ENV_IDS[task], morph=None, image_size=image_size, camera_design=camera)
        expert = make_expert(env, schedule, tol)
        _WORKER.update(key=(task, image_size, schedule, tol, camera), env=env, expert=expert)
    return _WORKER["env"], _WORKER["expert"]


def _reset_as_recorded(u: Any, group: h5py.Group, morph: Morphology) -> None:
    """Resets ``u`` to the recorded episode's start: by its seed, drawing the design as a
    random-design collection did when that gives the recorded one, else with the design given."""
    seed = int(group.attrs["seed"])
    u.reset(seed=seed, options={"morph": "random"})
    if not np.allclose(u.morph.design_array(), morph.design_array()):
        u.reset(seed=seed, options={"morph": morph})
    if not np.allclose(u.data.qpos, group["qpos"][0], atol=1e-6):
        raise EnvConfigError(
            f"episode seed {seed} does not reset to its recorded start (largest gap "
            f"{np.abs(u.data.qpos - group['qpos'][0]).max():.2g}): recollect the dataset with "
            "this code"
        )


def _replayed(u: Any, expert: Any, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The expert's active waypoint and the hand's position at each recorded step, the plan
    replayed on the recorded states."""
    active, hands = [], []
    for q in qpos:
        u.data.qpos[:] = q
        u.forward()
        expert.act()
        active.append(expert._k)
        hands.append(u.scene.ee_pos(u.data))
    return np.array(active), np.array(hands)


def _moves_on(expert: Any, task: str) -> bool:
    """Whether a hand in the last drawn phase takes the next one (``labels="next"``): where it has
    reached that phase's waypoint as the expert judges it; for the tasks of ``LENIENT_NEXT``,
    where it is within the next waypoint's own tolerances."""
    last = max(PHASES[task])
    return expert.reached(expert.plan[last + 1 if task in LENIENT_NEXT else last])


def perturbed_episode(
    env: Any,
    expert: Any,
    group: h5py.Group,
    frames: int,
    joints: float,
    rng: np.random.Generator,
    labels: str = "nearest",
) -> Episode:
    """``frames`` expert-labelled states near the recorded episode ``group`` of a shard."""
    from morphgym.mjcf import mjcf_sha1

    u = env.unwrapped
    task = u.task_name
    morph = Morphology.from_any(np.asarray(group.attrs["morph"], dtype=float).tolist())
    qpos, goal = group["qpos"][:], group["obs/goal"][0]
    if task == "reach":
        u.reset(seed=int(group.attrs["seed"]), options={"morph": morph})
        u.task.goal_pose = goal.astype(np.float64)
        u.data.mocap_pos[u.scene.goal_mocap] = goal[:3]
        expert.reset()
        steps, active = np.arange(len(qpos)), np.zeros(len(qpos), dtype=int)
        hands = None
    else:
        _reset_as_recorded(u, group, morph)
        expert.reset()
        active, hands = _replayed(u, expert, qpos)
        steps = np.flatnonzero(np.isin(active, PHASES[task]))
        if not len(steps):
            raise EnvConfigError(f"episode seed {group.attrs['seed']}: no step in {PHASES[task]}")
    last = max(PHASES[task])
    episode = Episode(task, int(group.attrs["seed"]), u.design_vector, mjcf_sha1(morph, task))
    episode.source, episode.success = SOURCE, True
    for t in steps[rng.integers(0, len(steps), size=frames)]:
        u.data.qpos[:] = qpos[t]
        u.data.qvel[:] = 0.0
        u.writer.set_arm(qpos[t][u.scene.arm_qpos])
        u.writer.perturb_arm(  # near and far from the path
            rng, joints * rng.uniform(0.05, 1.0), min_height=MIN_HEIGHT[task],
            holding=task in HOLDING,
        )  # fmt: skip
        u.forward()
        u.controller.reset(u.data)
        if hands is None:  # reach: one waypoint
            expert._k = int(active[t])
        else:
            nearest = int(np.argmin(np.linalg.norm(hands - u.scene.ee_pos(u.data), axis=1)))
            expert._k = min(int(active[nearest]), last)
            if labels == "next" and expert._k == last and _moves_on(expert, task):
                expert._k += 1  # grasp, release, push
        episode.add(u.observe(), expert.label(), u.data.qpos, u.data.qvel)
    return episode


def _task_of(env_id: str) -> str:
    from morphgym.task_table import TASK_TABLE

    for spec in TASK_TABLE:
        if spec.env_id == env_id:
            return spec.name
    raise EnvConfigError(f"env id {env_id!r} is none of the tasks {[s.env_id for s in TASK_TABLE]}")


def perturb_shard(cfg_key: dict[str, Any], source: str, out: str) -> dict[str, Any]:
    """Writes the perturbed twin of the shard ``source`` at ``out``; returns its statistics."""
    t0 = time.perf_counter()
    attrs = read_shard_attrs(Path(source))
    image_size = int(attrs["image_size"])
    task = _task_of(str(attrs["env_id"]))
    env, expert = _env(task, image_size, dict(attrs.get("config") or {}))
    episodes = []
    with h5py.File(source, "r") as f:
        names = sorted(f["data"], key=lambda name: int(name.split("_")[1]))
        for name in names:
            group = f["data"][name]
            if str(group.attrs.get("task", task)) != task:
                raise EnvConfigError(f"{source}: episode {name} is not a {task} episode")
            rng = np.random.default_rng([cfg_key["seed"], int(group.attrs["seed"]), 0x9E27])
            episodes.append(
                perturbed_episode(
                    env,
                    expert,
                    group,
                    cfg_key["frames"],
                    cfg_key["joints"],
                    rng,
                    cfg_key.get("labels", "nearest"),
                )
            )
    stats = {"source": Path(source).name, "episodes": len(episodes),
             "frames": sum(len(e) for e in episodes), "wall_s": time.perf_counter() - t0}  # fmt: skip
    names = attrs.get("design_variables")  # the source's morph columns, where it names them
    extra = {} if names is None else {"design_variables": names}
    write_shard(
        Path(out), episodes, {**stats, "config": cfg_key, **extra}, attrs["env_id"], image_size
    )
    return stats


def perturb(cfg: PerturbConfig) -> dict[str, Any]:
    """Runs the pass (resuming what is on disk) and returns its summary (also ``perturb.json``)."""
    if cfg.frames < 1:
        raise EnvConfigError(f"frames must be >= 1 to perturb, got {cfg.frames}")
    sources = shard_paths(cfg.data)
    if not sources:
        raise EnvConfigError(f"no shard-*.hdf5 in {str(cfg.data)!r}: collect a dataset first")
    _task_of(str(read_shard_attrs(sources[0]).get("env_id", "")))  # one of the four tasks
    cfg.out.mkdir(parents=True, exist_ok=True)
    meta = cfg.out / "perturb.json"
    if meta.exists() and not cfg.matches(json.loads(meta.read_text())["config"]):
        raise EnvConfigError(
            f"{str(cfg.out)!r} holds frames of other settings {json.loads(meta.read_text())}; "
            "choose another out"
        )
    meta.write_text(json.dumps({"config": cfg.key()}, indent=1))
    todo = [p for p in sources if not (cfg.out / p.name).exists()]
    bar = tqdm(total=len(sources), initial=len(sources) - len(todo), unit="shard", desc="perturb")
    calls = [(cfg.key(), str(p), str(cfg.out / p.name)) for p in todo]
    with WorkerPool(cfg.workers) as pool:  # one worker: in this process
        for _ in pool.map(perturb_shard, calls):
            bar.update(1)
    bar.close()
    shards = [read_shard_attrs(cfg.out / p.name) for p in sources]
    summary = {
        "config": cfg.key(),
        "shards": len(shards),
        "episodes": sum(int(s["episodes"]) for s in shards),
        "frames": sum(int(s["frames"]) for s in shards),
        "wall_s": sum(float(s["wall_s"]) for s in shards),
    }
    meta.write_text(json.dumps(summary, indent=1))
    return summary


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(PerturbConfig, args=argv, description=__doc__.splitlines()[0])
    try:
        summary = perturb(cfg)
    except EnvConfigError as err:
        print(f"magic perturb: {err}")
        return 2
    print(
        f"magic perturb: {summary['frames']} frames near {summary['episodes']} demonstrations "
        f"in {cfg.out}"
    )
    return 0
