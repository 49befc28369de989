"""The surrogate: success rate of a policy (or the scripted expert) on one design, from seeded episodes.

Every design is scored on the same episode seeds (``seed, seed + 1, …``), so two designs are compared on
the same goals, objects and doors (a paired comparison). The envs of one evaluation run side by side in
a ``morphgym.make_vec`` vector env so that the policy acts on a batch of observations at once.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
import tyro

import morphgym
from morphgym.constants import MAX_EPISODE_STEPS
from morphgym.morphology import MorphLike, Morphology
from morphgym.workers import WorkerPool
from optimize.design_space import needs_camera
from optimize.errors import OptimizeError

if TYPE_CHECKING:
    from prism import Policy, PolicyEnsemble

Mode = Literal["onboard", "privileged", "expert"]
Backend = Literal["process", "ray", "warp"]
Precision = Literal["float32", "bfloat16"]
#: What a design's episodes score (``SearchConfig.score``): ``success``, the paper's success rate
#: within the step budget, or ``timed``, that rate averaged over every budget of 1 … 200 steps
#: (:attr:`EvalResult.timed_rate`).
Score = Literal["success", "timed"]
SCORES: tuple[str, ...] = ("success", "timed")
#: The paper's episodes per design: 500 reach episodes, 200 per manipulation sub-task (from the
#: task table).
PAPER_EPISODES: dict[str, int] = {spec.name: spec.paper_episodes for spec in morphgym.TASK_TABLE}
#: First episode seed of every search and experiment evaluation. Collection attempt i uses seed i
#: (from ``--seed``, 0 by default), and a seed fixes the goal, object and door, so a surrogate scored
#: from seed 0 would replay its own training episodes' tasks; evaluations start here instead.
HELD_OUT_SEED = 1_000_000
#: Onboard image side [px] where a run names none and no policy tells it (the expert): the paper's.
DEFAULT_IMAGE_SIZE = 150


class EvaluationError(OptimizeError):
    """A bad evaluator argument."""


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate from ``successes`` out of ``n`` episodes."""
    if n == 0:
        return (0.0, 1.0)
    p, z = successes / n, 1.959963984540054
    center = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, center - half), min(1.0, center + half))


@dataclasses.dataclass(frozen=True)
class EvalResult:
    """Outcome of :func:`evaluate`: success rate, its 95 % Wilson interval, per-episode outcomes."""

    task: str
    morph: tuple[float, ...]
    mode: str
    seeds: tuple[int, ...]
    successes: tuple[bool, ...]
    steps: tuple[int, ...]
    final: tuple[dict[str, float], ...] = ()
    """Per episode, the task's named terms at its last step (reach: ``goal_distance`` [m],
    ``goal_angle`` [rad]; pick: ``object_lift`` [m]; …): *why* an episode failed."""
    smallest: tuple[dict[str, float], ...] = ()
    """Per episode, the smallest value each term took over the episode."""

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.successes)) if self.successes else 0.0

    @property
    def timed_rate(self) -> float:
        """The success rate averaged over every step budget h = 1 … T (T: the envs' 200 steps).

        An episode that succeeds at step t has succeeded within T − t + 1 of the T budgets, so it
        counts (T − t + 1) / T; a failure counts 0. Never above :attr:`success_rate`, and it
        orders designs of equal success by how soon they succeed (the privileged objective of
        experiment C, where π_P succeeds on every design; docs/optimize.md, "Scores").
        """
        if not self.successes:
            return 0.0
        horizon = MAX_EPISODE_STEPS
        counts = [
            (horizon - steps + 1) / horizon if success else 0.0
            for success, steps in zip(self.successes, self.steps, strict=True)
        ]
        return float(np.mean(counts))

    def rate(self, score: str) -> float:
        """:attr:`success_rate` (``score="success"``) or :attr:`timed_rate` (``"timed"``)."""
        if score == "success":
            return self.success_rate
        if score == "timed":
            return self.timed_rate
        raise EvaluationError(f"score {score!r} is not one of {list(SCORES)}")

    def diagnostics(self) -> dict[str, dict[str, float]]:
        """Median over the episodes of each term, final and smallest: ``{"final": {...}, ...}``."""
        out: dict[str, dict[str, float]] = {}
        for name, rows in (("final", self.final), ("smallest", self.smallest)):
            keys = sorted({k for row in rows for k in row})
            out[name] = {k: float(np.median([r[k] for r in rows if k in r])) for k in keys}
        return out

    @property
    def interval(self) -> tuple[float, float]:
        """95 % Wilson score interval of the success rate."""
        return wilson_interval(sum(self.successes), len(self.successes))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self) | {
            "success_rate": self.success_rate,
            "interval": list(self.interval),
            "diagnostics": self.diagnostics(),
        }


def _run_batch(
    policy_path: Any,
    mode: Mode,
    morph: tuple[float, ...],
    task: str,
    seeds: list[int],
    image_size: int | None,
    envs_per_worker: int,
    precision: str = "float32",
    weights: str = "auto",
    chunk_execute: str = "ensemble",
    chunk_m: float | None = None,
) -> list[tuple[int, bool, int, dict[str, float], dict[str, float]]]:
    """Episodes ``seeds`` on ``envs_per_worker`` envs stepped together.

    Its own loop, not ``morphgym.episode.rollout`` (the one-env loop of every other stage): the
    envs step in lockstep so that the policy acts on the batch of their observations in one call
    a step, each env starting the next seed when its episode ends; a loop per env would call the
    policy once per env and step. The expert's episodes run in the same slots, so both modes
    count steps and terms in one place.

    A policy acts through a ``prism.ChunkFollower``: for a chunked head (``model.action_chunk`` >
    1) each env executes the temporal ensemble of its last chunks, its history cleared at every
    episode start; for the paper's one action it is ``policy.act`` on the batch, unchanged.

    Returns:
        Per episode ``(seed, success, steps, final terms, smallest terms)``.
    """
    policy = None
    if mode != "expert":
        import torch

        from prism import ChunkFollower, load_acting

        # One thread: with MuJoCo (or another worker) on the other core, torch's second OpenMP
        # thread stalls every op (a batch of 8 took 77–210 ms instead of 4 ms; docs/performance.md).
        torch.set_num_threads(1)
        if isinstance(policy_path, str):
            key = (policy_path, precision, weights)
            policy = _POLICIES.get(key) or _POLICIES.setdefault(
                key,
                load_acting(policy_path, precision=precision, weights=weights),  # type: ignore[arg-type]
            )
        else:  # a loaded policy (evaluate checked its type), as loaded
            policy = policy_path
    env_id = morphgym.ENV_IDS[task]
    image_size = image_size_for(image_size, policy)
    n = min(envs_per_worker, len(seeds))
    # A policy trained with target orientations runs in an env that reads them as such; one
    # trained on designs with the camera mount, or a design with a moved camera, in an env whose
    # morph observation holds the mount.
    rotation_action = "delta" if policy is None else policy.rotation_action
    vec = morphgym.make_vec(
        env_id,
        [morph] * n,
        image_size=image_size,
        rotation_action=rotation_action,
        camera_design=needs_camera(morph, policy),
    )
    envs = vec.envs
    experts = [morphgym.make_expert(e) for e in envs] if mode == "expert" else None
    follower = None if policy is None else ChunkFollower(policy, n, chunk_execute, chunk_m)  # type: ignore[arg-type]  # a checked str
    queue = list(seeds)
    out: list[tuple[int, bool, int, dict[str, float], dict[str, float]]] = []
    slots: list[dict[str, Any] | None] = [None] * n

    def start(i: int) -> dict[str, Any]:
        if follower is not None:
            follower.reset(i)  # a new episode: no chunk of the last one predicts its steps
        return _start(envs[i], experts[i] if experts else None, queue.pop(0))

    for i in range(n):
        slots[i] = start(i)
    while any(s is not None for s in slots):
        live = [i for i, s in enumerate(slots) if s is not None]
        if follower is not None:
            batch = _stack([slots[i]["obs"] for i in live])  # type: ignore[index]
            actions = follower.act(batch, live, mode=mode)  # type: ignore[arg-type]
        else:
            actions = np.stack([experts[i].act(slots[i]["obs"]) for i in live])  # type: ignore[index]
        for action, i in zip(actions, live):
            slot = slots[i]
            assert slot is not None
            obs, _, terminated, truncated, info = envs[i].step(action)
            slot["obs"], slot["steps"] = obs, slot["steps"] + 1
            terms = {k: float(v) for k, v in info.get("terms", {}).items()}
            smallest = slot["smallest"]
            for k, v in terms.items():
                smallest[k] = min(v, smallest.get(k, v))
            if terminated or truncated:
                row = (slot["seed"], bool(info["is_success"]), slot["steps"], terms, smallest)
                out.append(row)
                slots[i] = start(i) if queue else None
    vec.close()
    return out


_POLICIES: dict[tuple[str | None, str, str], Any] = {}


def image_size_for(image_size: int | None, policy: Any) -> int:
    """``image_size``, or when it is None the size ``policy`` (a ``prism.Policy``) was trained on
    (:data:`DEFAULT_IMAGE_SIZE` without a policy): a stage reads the size back from the run."""
    if image_size is not None:
        return int(image_size)
    return DEFAULT_IMAGE_SIZE if policy is None else int(policy.stats.image_size)


def _start(env: Any, expert: Any, seed: int) -> dict[str, Any]:
    obs, info = env.reset(seed=seed)
    if expert is not None:
        expert.reset(obs, info)
    return {"obs": obs, "seed": seed, "steps": 0, "smallest": {}}


def _stack(observations: list[dict[str, Any]]) -> dict[str, Any]:
    """A batch of observation dicts (nested) as one dict of stacked arrays."""
    first = observations[0]
    return {
        k: _stack([o[k] for o in observations])
        if isinstance(first[k], dict)
        else np.stack([o[k] for o in observations])
        for k in first
    }


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """How :func:`evaluate` scores a design: which branch, on which seeded episodes, with what.

    Attributes:
        mode: ``onboard`` (π_R, camera), ``privileged`` (π_P) or ``expert`` (scripted, no policy).
        episodes: seeded episodes (default: the paper's 500 for reach, 200 otherwise).
        seed: first episode seed; episode k uses ``seed + k`` for every design.
        workers: processes (or Ray tasks); each loads the policy once. Results do not depend on it.
        envs_per_worker: envs stepped together per worker (the policy's batch).
        image_size: onboard image side [px]; must match the policy's training data. None (the
            default): the size the policy was trained on (its ``stats.json``), 150 for the expert.
        backend: ``process`` (a local process pool, or this process when ``workers == 1``),
            ``ray`` (one Ray task per chunk of seeds; joins the cluster of ``RAY_ADDRESS`` or starts
            a local Ray) — results do not depend on these two — or ``warp``: every episode one
            world of a MuJoCo Warp batch (``optimize.evaluate_warp``, the ``warp`` extra; another
            simulator and renderer, so its results are its own).
        device: the warp device of backend ``warp`` (None: warp's default, a GPU where there is one).
        precision: ``float32`` or ``bfloat16`` image convolutions (``prism.Policy``): bfloat16
            convolutions are ~2× faster on CPUs with native bfloat16 and change individual
            episodes, not the success rate beyond the noise (docs/prism.md, "Precision").
        weights: ``auto`` (a run's moving average of its weights where it kept one,
            ``PRISMConfig.ema_decay``), ``raw`` (the optimiser's weights) or ``ema``; see
            ``prism.load_policy``.
        chunk_execute: for a policy whose head predicts action chunks (``model.action_chunk``
            > 1): ``ensemble`` (the temporal ensemble of its last chunks, ACT) or ``first`` (each
            step's chunk's first action: the chunk only a training target); see
            ``prism.ChunkFollower``. No effect on a one-action policy.
        chunk_m: the temporal ensemble's m in place of the policy's ``model.chunk_weight_m``
            (weights exp(−m · i), i = 0 the oldest prediction: m < 0 favours the newer ones);
            None: the policy's.

    On a command line (``magic optimize --eval.workers 2``, :class:`optimize.search.SearchConfig`)
    the last five are flags; mode, episodes and seed are the nesting config's to set (the
    search's ``--objective``, ``--episodes`` and ``--seed``), so they are no flags.
    """

    mode: tyro.conf.Suppress[Mode] = "onboard"
    episodes: tyro.conf.Suppress[int | None] = None
    seed: tyro.conf.Suppress[int] = 0
    workers: Annotated[int, tyro.conf.arg(help="evaluator workers per design")] = 1
    envs_per_worker: Annotated[
        int, tyro.conf.arg(help="envs stepped together per worker: the policy's batch")
    ] = 8
    image_size: Annotated[
        int | None,
        tyro.conf.arg(help="onboard image side [px]; default: the policy's (150 for the expert)"),
    ] = None
    backend: Annotated[
        Backend,
        tyro.conf.arg(
            help="evaluator workers: processes, Ray tasks (RAY_ADDRESS or local), or warp (one "
            "batch of worlds on MuJoCo Warp)"
        ),
    ] = "process"
    device: Annotated[
        str | None, tyro.conf.arg(help="warp device of --eval.backend warp (default: warp's)")
    ] = None
    precision: Annotated[
        Precision,
        tyro.conf.arg(help="the policy's image convolutions; bfloat16 is faster on CPUs with it"),
    ] = "float32"
    weights: tyro.conf.Suppress[Literal["auto", "raw", "ema"]] = "auto"
    chunk_execute: tyro.conf.Suppress[Literal["ensemble", "first"]] = "ensemble"
    chunk_m: tyro.conf.Suppress[float | None] = None

    def __post_init__(self) -> None:
        if self.chunk_m is not None and not math.isfinite(self.chunk_m):
            raise EvaluationError(f"chunk_m {self.chunk_m!r} is not a finite number")
        if self.chunk_execute not in ("ensemble", "first"):
            raise EvaluationError(
                f"chunk_execute {self.chunk_execute!r} is not 'ensemble' or 'first'"
            )
        if self.weights not in ("auto", "raw", "ema"):
            raise EvaluationError(f"weights {self.weights!r} is not 'auto', 'raw' or 'ema'")
        if self.mode not in ("onboard", "privileged", "expert"):
            raise EvaluationError(f"mode {self.mode!r} is not 'onboard', 'privileged' or 'expert'")
        if self.precision not in ("float32", "bfloat16"):
            raise EvaluationError(f"precision {self.precision!r} is not 'float32' or 'bfloat16'")
        if self.backend not in ("process", "ray", "warp"):
            raise EvaluationError(f"backend {self.backend!r} is not 'process', 'ray' or 'warp'")
        counts = (1 if self.episodes is None else self.episodes, self.workers, self.envs_per_worker)
        if min(counts) < 1:
            raise EvaluationError(
                "episodes, workers, envs_per_worker must be >= 1 (got "
                f"{self.episodes}, {self.workers}, {self.envs_per_worker})"
            )

    def episodes_for(self, task: str) -> int:
        """The episodes of ``task``: ``episodes``, or the paper's count when it is None."""
        return PAPER_EPISODES[task] if self.episodes is None else int(self.episodes)


EVAL_FIELDS = tuple(f.name for f in dataclasses.fields(EvalConfig))


def evaluate(
    policy: str | os.PathLike[str] | Policy | PolicyEnsemble | None,
    morph: MorphLike | None,
    task: str,
    episodes: int | None = None,
    seed: int | None = None,
    *,
    config: EvalConfig | None = None,
    **fields: Any,
) -> EvalResult:
    """Success rate of ``policy`` (a run folder, checkpoint or ensemble folder) on design ``morph``
    for ``task``.

    Args:
        policy: path of a PRISM run or checkpoint, or of a folder ``prism.write_ensemble`` made
            (its members act together, ``prism.PolicyEnsemble``); or a policy already loaded
            (``prism.load_policy``, ``prism.load_acting``: a notebook's), which acts with the
            precision and weights it was loaded with (and is copied into each worker);
            ``None`` with ``mode="expert"``.
        morph: the design (``None`` is the human design).
        task: ``reach``, ``pick``, ``place`` or ``close``.
        episodes, seed: :class:`EvalConfig`'s, when given.
        config: how to score it (:class:`EvalConfig`; its defaults when None).
        **fields: other :class:`EvalConfig` fields that override ``config``'s, e.g.
            ``evaluate(path, None, "reach", 64, mode="privileged", image_size=64)``.
    """
    fields |= {k: v for k, v in (("episodes", episodes), ("seed", seed)) if v is not None}
    unknown = sorted(set(fields) - set(EVAL_FIELDS))
    if unknown:
        raise EvaluationError(f"unknown evaluate option(s) {unknown}; valid: {list(EVAL_FIELDS)}")
    cfg = dataclasses.replace(config or EvalConfig(), **fields)
    if task not in morphgym.TASKS:
        raise EvaluationError(f"unknown task {task!r}; valid tasks are {list(morphgym.TASKS)}")
    if (policy is None) != (cfg.mode == "expert"):
        raise EvaluationError(
            "give a policy for modes 'onboard'/'privileged' and none for 'expert'"
        )
    if cfg.backend == "warp":
        from optimize.evaluate_warp import evaluate_designs

        return evaluate_designs(policy, [morph], task, cfg, cfg.device)[0]
    n, workers, mode = cfg.episodes_for(task), cfg.workers, cfg.mode
    m = Morphology.human() if morph is None else Morphology.from_any(morph)
    design = result_design(m)
    seeds = list(range(cfg.seed, cfg.seed + n))
    args = (_policy_argument(policy, cfg), mode, design, task)
    calls = [
        (
            *args,
            c,
            cfg.image_size,
            cfg.envs_per_worker,
            cfg.precision,
            cfg.weights,
            cfg.chunk_execute,
            cfg.chunk_m,
        )
        for c in (seeds[i::workers] for i in range(workers))
        if c
    ]
    backend = "ray" if cfg.backend == "ray" else None  # one process worker: in this process
    with WorkerPool(workers, backend) as pool:
        rows = [r for batch in pool.map(_run_batch, calls, ordered=True) for r in batch]
    rows.sort(key=lambda r: r[0])
    return EvalResult(
        task=task,
        morph=design,
        mode=mode,
        seeds=tuple(r[0] for r in rows),
        successes=tuple(r[1] for r in rows),
        steps=tuple(r[2] for r in rows),
        final=tuple(r[3] for r in rows),
        smallest=tuple(r[4] for r in rows),
    )


def result_design(morph: Morphology) -> tuple[float, ...]:
    """An ``EvalResult``'s ``morph``: the seven link deltas, or with a moved camera (beyond the
    paper) the links and the mount (``design_array``)."""
    return tuple(morph.to_array() if morph.default_camera else morph.design_array())


def _policy_argument(policy: Any, cfg: EvalConfig) -> Any:
    """``policy`` as the workers take it: a path as a string, a loaded policy as it is; any other
    type is an error that names what ``evaluate`` accepts."""
    if policy is None or isinstance(policy, str | os.PathLike):
        return None if policy is None else os.fspath(policy)
    from prism import Policy, PolicyEnsemble

    if not isinstance(policy, Policy | PolicyEnsemble):
        raise EvaluationError(
            f"policy {type(policy).__name__} {policy!r:.80} is none of: a path (str or Path) of "
            "a PRISM run, checkpoint or ensemble folder, a loaded prism.Policy or "
            "prism.PolicyEnsemble, or None (the expert)"
        )
    if (cfg.precision, cfg.weights) != ("float32", "auto"):
        raise EvaluationError(
            f"precision {cfg.precision!r} and weights {cfg.weights!r} are a loaded policy's own: "
            "pass them to prism.load_policy, or give evaluate the run's path"
        )
    return policy
