"""Peer environments stepped with a 150² camera image each step (run by ``bench_env.py``).

This script runs inside its own virtual environment (mujoco 3.3.7, gymnasium-robotics, robosuite: both
peers fail on mujoco 4.0.1), never the project's, and so imports nothing from morphgym. It prints one
JSON object on its last line: for each peer, the median wall time of a step and the parts of it.

- ``fetch``: gymnasium-robotics ``FetchPickAndPlace-v4``, random actions, then one render of its head
  camera ``head_camera_rgb`` (the model's own visual settings: 4× multisampling, no shadow-casting
  light). Also timed apart: the step alone and the render alone.
- ``lift``: robosuite 1.5 ``Lift`` with a Panda, ``use_camera_obs`` on camera ``agentview`` at 150²
  (robosuite's settings: 4096² shadow map, 4× multisampling); also the same env without camera obs.

    /tmp/peers-venv/bin/python bench/bench_peers.py [--fetch-steps 300] [--lift-steps 40] [--size 150]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np


def _median_ms(samples: list[float]) -> float:
    return round(float(np.median(samples)) * 1e3, 3)


def bench_fetch(steps: int, size: int) -> dict:
    import gymnasium as gym
    import gymnasium_robotics
    import mujoco

    gym.register_envs(gymnasium_robotics)
    env = gym.make("FetchPickAndPlace-v4")
    u = env.unwrapped
    renderer = mujoco.Renderer(u.model, size, size)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    low, high = env.action_space.low, env.action_space.high
    step_s, render_s, total_s, cpu_s = [], [], [], []
    for i in range(steps + 10):
        action = rng.uniform(low, high)
        c0 = time.process_time()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        t1 = time.perf_counter()
        renderer.update_scene(u.data, camera="head_camera_rgb")
        renderer.render()
        t2 = time.perf_counter()
        c2 = time.process_time()
        if i >= 10:  # warm-up left out
            cpu_s.append(c2 - c0)
            step_s.append(t1 - t0)
            render_s.append(t2 - t1)
            total_s.append(t2 - t0)
        if terminated or truncated:
            env.reset(seed=i)
    model = u.model
    renderer.close()
    env.close()
    return {
        "name": "gymnasium-robotics FetchPickAndPlace-v4 + head camera",
        "step_ms": _median_ms(total_s),
        "steps_per_s": round(1e3 / _median_ms(total_s), 1),
        "steps_per_cpu_s": round(1e3 / _median_ms(cpu_s), 1),
        "parts_ms": {
            "env.step (physics, 20 substeps)": _median_ms(step_s),
            "render": _median_ms(render_s),
        },
        "visual": {
            "shadowsize": int(model.vis.quality.shadowsize),
            "offsamples": int(model.vis.quality.offsamples),
            "ngeom": int(model.ngeom),
            "nmesh": int(model.nmesh),
        },
        "steps": steps,
    }


def _robosuite_step_times(steps: int, size: int, camera: bool) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of each step."""
    import robosuite as suite

    kwargs = {"camera_names": "agentview", "camera_heights": size, "camera_widths": size}
    env = suite.make(
        "Lift",
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=camera,
        use_camera_obs=camera,
        **(kwargs if camera else {}),
    )
    env.reset()
    low, high = env.action_spec
    rng = np.random.default_rng(0)
    times, cpu, changed, previous = [], [], 0, None
    for i in range(steps + 3):
        action = rng.uniform(low, high)
        c0 = time.process_time()
        t0 = time.perf_counter()
        obs, _, done, _ = env.step(action)
        if i >= 3:
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        if camera:
            image = obs["agentview_image"]
            assert image.shape == (size, size, 3)
            changed += previous is not None and not np.array_equal(image, previous)
            previous = image.copy()
        if done:
            env.reset()
    env.close()
    # A fast but stale camera would flatter robosuite's figure (one run measured 0.5 ms per camera
    # obs against its usual ~40 ms, once): the arm moves, so most frames must differ.
    if camera and changed < steps // 2:
        raise RuntimeError(f"robosuite's camera image changed in {changed} of {steps + 2} steps")
    return times, cpu


def bench_lift(steps: int, size: int) -> dict:
    with_camera, cpu = _robosuite_step_times(steps, size, camera=True)
    without, _ = _robosuite_step_times(steps * 4, size, camera=False)
    return {
        "name": f"robosuite Lift (Panda) + agentview {size}² camera obs",
        "step_ms": _median_ms(with_camera),
        "steps_per_s": round(1e3 / _median_ms(with_camera), 1),
        "steps_per_cpu_s": round(1e3 / _median_ms(cpu), 1),
        "parts_ms": {
            "step without camera obs": _median_ms(without),
            "camera obs (difference)": round(_median_ms(with_camera) - _median_ms(without), 3),
        },
        "steps": steps,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--fetch-steps", type=int, default=300)
    parser.add_argument("--lift-steps", type=int, default=40)
    parser.add_argument("--size", type=int, default=150)
    parser.add_argument("--only", choices=["fetch", "lift"], default=None)
    args = parser.parse_args()
    import mujoco

    out: dict = {"mujoco": mujoco.__version__}
    if args.only in (None, "fetch"):
        out["fetch"] = bench_fetch(args.fetch_steps, args.size)
    if args.only in (None, "lift"):
        out["lift"] = bench_lift(args.lift_steps, args.size)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
