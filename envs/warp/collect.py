"""Algorithm 1 on the warp backend: a work unit's attempts run as one batch of worlds.

``magic collect --backend warp --unit-size N`` runs the N attempts of a unit side by side, world
``i`` the attempt of seed ``first + i`` (the same design and start as on the C backend), and writes
the unit's shard as :func:`morphgym.collect.run_unit` does: the same dataset format, the same
statistics, with ``backend`` and ``renderer`` in the shard's attributes and the renderer in the
dataset key (so that one folder never holds the images of two renderers).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from morphgym.collect import (
    NOISE_FIELDS,
    design_variables,
    noisy_action,
    parse_morph,
    unit_stats,
)
from morphgym.dataset import Episode, shard_name, write_shard
from morphgym.experts import make_expert
from morphgym.mjcf import mjcf_sha1
from morphgym.registration import ENV_IDS
from morphgym.warp.env import RENDERER, BatchedMorphEnv

_ENVS: dict[tuple, BatchedMorphEnv] = {}


def _env(
    task: str, morph: str, image_size: int, n: int, device: str | None, camera_design: bool
) -> BatchedMorphEnv:
    key = (task, morph, image_size, n, device, camera_design)
    if key not in _ENVS:
        _ENVS[key] = BatchedMorphEnv(
            task, n, morph=parse_morph(morph), image_size=image_size, device=device,
            autoreset=False, camera_design=camera_design,
        )  # fmt: skip
    return _ENVS[key]


def world_obs(obs: dict[str, Any], w: int) -> dict[str, Any]:
    """World ``w``'s observation out of a batched one (copies: the batch's arrays are reused)."""
    out: dict[str, Any] = {k: np.array(v[w]) for k, v in obs.items() if k != "privileged"}
    out["privileged"] = {k: np.array(v[w]) for k, v in obs["privileged"].items()}
    return out


def run_unit_warp(
    cfg_key: dict[str, Any], unit: int, out: str, device: str | None = None
) -> dict[str, Any]:
    """Runs the attempts of work unit ``unit`` as one batch of worlds and writes its shard."""
    task, n = cfg_key["task"], cfg_key["unit_size"]
    camera_design = cfg_key.get("camera_design", False)
    env = _env(task, cfg_key["morph"], cfg_key["image_size"], n, device, camera_design)
    first = cfg_key["seed"] + unit * n
    seeds = list(range(first, first + n))
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=seeds)
    schedule = cfg_key.get("rotation_schedule", "fast")
    experts = [make_expert(h, schedule, cfg_key.get("insert_tol")) for h in env.hosts]
    noise = {k: cfg_key[k] for k in NOISE_FIELDS if cfg_key.get(k)}
    rngs = [np.random.default_rng([s, 0xDA27]) for s in seeds]  # as run_episode's
    episodes = []
    for w, (host, expert) in enumerate(zip(env.hosts, experts, strict=True)):
        expert.reset()
        ep = Episode(task, seeds[w], host.design_vector, mjcf_sha1(host.morph, task))
        ep.source = "expert+noise" if noise else "expert"
        ep.final = world_obs(obs, w)
        episodes.append(ep)
    active = np.ones(n, dtype=bool)
    unstable = np.zeros(n, dtype=bool)
    hold = np.array([0, 0, 0, 1, 0, 0, 0, 1], dtype=np.float32)
    while active.any():
        actions = np.tile(hold, (n, 1))
        for w in map(int, np.flatnonzero(active)):
            ob = world_obs(obs, w)
            label = experts[w].act(ob)
            executed = noisy_action(label, rngs[w], noise) if noise else None
            episodes[w].add(ob, label, env.hosts[w].data.qpos, env.hosts[w].data.qvel, executed)
            actions[w] = label if executed is None else executed
        obs, _, terminated, truncated, info = env.step(actions)
        for w in map(int, np.flatnonzero(active & (terminated | truncated))):
            episodes[w].final = world_obs(obs, w)
            episodes[w].success = bool(terminated[w])
            unstable[w] = bool(info["sim_unstable"][w])
            active[w] = False
    outcomes = [(ep, experts[w].result.failure, bool(unstable[w])) for w, ep in enumerate(episodes)]
    kept, stats = unit_stats(unit, outcomes, t0)
    attrs = {**stats, "config": cfg_key, "backend": "warp", "renderer": RENDERER}
    attrs["design_variables"] = design_variables(camera_design)
    write_shard(Path(out) / shard_name(unit), kept, attrs, ENV_IDS[task], cfg_key["image_size"])
    return stats
