"""Env step, design switch and peers: where the time of ``MorphEnv`` goes, against what it must cost.

Three measurements in one process, each a ratio of figures taken in the same run (the machine is
shared and noisy; every time is the median over many calls):

1. **Env step** (issue 7: ≤ 1.25×). ``env.step`` of the registered env (gymnasium wrappers included)
   driven by the task's scripted expert, against the sum of its unavoidable parts timed on the same
   env instance, inside the same steps: the 25 physics substeps (``mujoco.mj_step(..., nstep=25)``),
   the IK solve (``controller.step``) and one onboard render (``update_scene`` + ``render``). The
   other calls of the step (``mj_forward``, the stability check, the task's success test, the
   privileged dict) are timed too, so a regression shows where. Blocks of plain and instrumented
   steps alternate; the ratio is the median over steps of (step / unavoidable parts), paired within
   each instrumented step, and the plain steps check that the instrumentation costs nothing.
2. **Design switch** (≤ 50 ms). ``reset(options={"morph": new})`` of the env as it is (one GL
   context for the env's life, reset-time IK that stops once converged: both in morphgym now) for
   designs never seen (MJCF generation and compilation included) and for designs already compiled
   (``build_model`` cache hit), each paired with a reset of the same seed that keeps the design;
   the parts of ``_load`` are timed and the state of ``build_model``'s caches is reported.
   Also the onboard render with parts of the scene left out (what a cheaper image would save).
3. **Peers** (≥ 5× Fetch, ≥ 30× robosuite Lift, in steps/s at 150²). ``bench_peers.py`` runs in a
   separate virtual environment (mujoco 3.3.7; created at ``--peers-venv`` if missing: ~2 min and
   ~1.3 GB once) between two blocks of our env stepped with random actions, all three with a 150²
   image each step; steps/s in wall time and per CPU-second (what CPU-hours bill).

    python bench/bench_env.py [--task pick] [--steps 600] [--switches 12] [--no-peers]

Writes ``bench/results/bench_env.json``; docs/performance.md holds the latest table.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import platform
import subprocess
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

# isort: off
import morphgym  # first: it chooses the GL backend before mujoco is imported
from morphgym.rendering import CameraRenderer

import gymnasium as gym
import mujoco
import numpy as np

# isort: on
import morphgym.env as env_module
import morphgym.mjcf as mjcf
from morphgym.controller import IKController
from morphgym.mjcf import build_model
from morphgym.morphology import Morphology
from morphgym.scene import Scene

TARGETS = {"step_over_parts": 1.25, "switch_ms": 50.0, "vs_fetch": 5.0, "vs_lift": 30.0}
UNAVOIDABLE = ("physics (mj_step x25)", "IK (controller.step)", "render (update_scene + render)")
PART_ORDER = (
    UNAVOIDABLE[0],
    UNAVOIDABLE[1],
    "  of which collision limit",
    UNAVOIDABLE[2],
    "mj_forward",
    "stability check",
    "task success test",
    "privileged dict",
    "rest (action check, obs dict, wrappers)",
)
PEER_PACKAGES = ("mujoco==3.3.7", "gymnasium-robotics", "robosuite")
ROOT = Path(__file__).resolve().parent


# ---------------------------------------------------------------------------------------- timing
class Probe:
    """Wall times [s] of named calls during the current env step (reset before each step)."""

    def __init__(self) -> None:
        self.times: dict[str, float] = {}

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t0

        return timed


class _TimedMujoco(types.SimpleNamespace):
    """Stands in for the ``mujoco`` module inside morphgym/env.py: times mj_step and mj_forward."""

    def __init__(self, probe: Probe) -> None:
        super().__init__(
            mj_step=probe.wrap(UNAVOIDABLE[0], mujoco.mj_step),
            mj_forward=probe.wrap("mj_forward", mujoco.mj_forward),
        )

    def __getattr__(self, name: str) -> Any:
        return getattr(mujoco, name)


class Instrumented:
    """While entered, the env instance's step calls report their wall time to ``probe``."""

    def __init__(self, env: gym.Env, probe: Probe) -> None:
        self.u, self.probe = env.unwrapped, probe

    def __enter__(self) -> Instrumented:
        u, p = self.u, self.probe
        env_module.mujoco = _TimedMujoco(p)  # type: ignore[assignment]
        u.controller.step = p.wrap(UNAVOIDABLE[1], type(u.controller).step.__get__(u.controller))
        render = type(u._onboard)
        u._onboard.update_scene = p.wrap(UNAVOIDABLE[2], render.update_scene.__get__(u._onboard))
        u._onboard.render = p.wrap(UNAVOIDABLE[2], render.render.__get__(u._onboard))
        u._unstable = p.wrap("stability check", type(u)._unstable.__get__(u))
        u.privileged = p.wrap("privileged dict", type(u).privileged.__get__(u))
        u.task.update = p.wrap("task success test", type(u.task).update.__get__(u.task))
        ik = u.controller
        ik.limits[2].compute_qp_inequalities = p.wrap(
            "  of which collision limit",
            type(ik.limits[2]).compute_qp_inequalities.__get__(ik.limits[2]),
        )
        return self

    def __exit__(self, *exc: object) -> None:
        env_module.mujoco = mujoco
        u = self.u
        for obj, names in (
            (u.controller, ("step",)),
            (u._onboard, ("update_scene", "render")),
            (u, ("_unstable", "privileged")),
            (u.task, ("update",)),
            (u.controller.limits[2], ("compute_qp_inequalities",)),
        ):
            for name in names:
                obj.__dict__.pop(name, None)


def median_ms(values: list[float]) -> float:
    return float(np.median(values)) * 1e3


# ---------------------------------------------------------------------------------- 1. env step
def bench_step(task: str, steps: int, image_size: int, per_block: int = 20) -> dict[str, Any]:
    env = gym.make(morphgym.ENV_IDS[task], image_size=image_size)
    expert = morphgym.make_expert(env)
    probe = Probe()
    seed = 0
    obs, info = env.reset(seed=seed)
    expert.reset(obs, info)
    plain: list[float] = []
    instrumented: list[float] = []
    parts: dict[str, list[float]] = {}
    ratios: list[float] = []
    for block in range(2 * max(steps // (2 * per_block), 1)):
        timed = block % 2 == 1
        with Instrumented(env, probe) if timed else contextlib.nullcontext():
            for _ in range(per_block):
                action = expert.act(obs)
                probe.times = {}
                t0 = time.perf_counter()
                obs, _, terminated, truncated, info = env.step(action)
                total = time.perf_counter() - t0
                if not timed:
                    plain.append(total)
                elif len(probe.times) >= 6:  # a complete step (not a sim_unstable early return)
                    instrumented.append(total)
                    for name, value in probe.times.items():
                        parts.setdefault(name, []).append(value)
                    measured = sum(v for k, v in probe.times.items() if not k.startswith(" "))
                    parts.setdefault("rest (action check, obs dict, wrappers)", []).append(
                        total - measured
                    )
                    ratios.append(total / sum(probe.times[k] for k in UNAVOIDABLE))
                if terminated or truncated:
                    seed += 1
                    obs, info = env.reset(seed=seed)
                    expert.reset(obs, info)
    env.close()
    unavoidable = sum(median_ms(parts[k]) for k in UNAVOIDABLE)
    return {
        "task": task,
        "image_size": image_size,
        "steps_timed": len(plain) + len(instrumented),
        "step_ms": median_ms(plain),
        "step_ms_instrumented": median_ms(instrumented),
        "steps_per_s": 1e3 / median_ms(plain),
        "parts_ms": {k: median_ms(parts[k]) for k in PART_ORDER if k in parts},
        "unavoidable_ms": unavoidable,
        "ratio": float(np.median(ratios)),
        "ratio_of_medians": median_ms(plain) / unavoidable,
        "target": TARGETS["step_over_parts"],
    }


# ------------------------------------------------------------------------------ 2. design switch
_LOAD = env_module.MorphEnv._load
_SET_MODEL = CameraRenderer.set_model


def _switch_probe(probe: Probe) -> None:
    """Times the parts of a design switch: build_model, MjData, Scene, IKController, renderer."""
    env_module.build_model = probe.wrap("build_model (MJCF + compile)", build_model)
    env_module.Scene = probe.wrap("Scene + IKController + MjData", Scene)
    env_module.IKController = probe.wrap("Scene + IKController + MjData", IKController)
    env_module.mujoco = types.SimpleNamespace(  # type: ignore[assignment]
        **{k: getattr(mujoco, k) for k in dir(mujoco) if not k.startswith("__")}
    )
    env_module.mujoco.MjData = probe.wrap("Scene + IKController + MjData", mujoco.MjData)
    CameraRenderer.set_model = probe.wrap("renderer", _SET_MODEL)  # type: ignore[method-assign]
    env_module.MorphEnv._load = probe.wrap("_load (whole switch)", _LOAD)  # type: ignore[method-assign]


def _unprobe() -> None:
    env_module.build_model = build_model
    env_module.Scene = Scene
    env_module.IKController = IKController
    env_module.mujoco = mujoco
    CameraRenderer.set_model = _SET_MODEL  # type: ignore[method-assign]
    env_module.MorphEnv._load = _LOAD  # type: ignore[method-assign]


def _timed_reset(env: gym.Env, seed: int, options: dict | None) -> dict[str, float]:
    probe = Probe()
    _switch_probe(probe)
    try:
        t0 = time.perf_counter()
        env.reset(seed=seed, options=options)
        total = time.perf_counter() - t0
    finally:
        _unprobe()
    return {"reset total": total, **probe.times}


def _cache_state() -> dict[str, dict[str, int | None]]:
    """Entries, capacity, hits and misses of ``build_model``'s caches (model and MJCF string)."""
    out: dict[str, dict[str, int | None]] = {}
    for name, cache in (("compiled models", mjcf._model), ("MJCF strings", mjcf._xml)):
        info = cache.cache_info()
        out[name] = {
            "entries": info.currsize,
            "maxsize": info.maxsize,
            "hits": info.hits,
            "misses": info.misses,
        }
    return out


def bench_switch(task: str, image_size: int, switches: int) -> dict[str, Any]:
    """Each switch is paired with a reset of the same seed that keeps the design (same task set-up,
    same reset-time IK), so new - same is what the switch adds."""
    mjcf._xml.cache_clear()  # every design below is compiled afresh at its first switch
    mjcf._model.cache_clear()
    env = gym.make(morphgym.ENV_IDS[task], image_size=image_size)
    env.reset(seed=0)
    gl = env.unwrapped._onboard._gl
    rng = np.random.default_rng(100)
    seen = [Morphology.sample(rng) for _ in range(2)]
    for m in seen:  # compiled now: later switches to them hit the cache
        env.reset(seed=0, options={"morph": m})
    rows: dict[str, list[dict[str, float]]] = {"new": [], "cached": [], "same": []}
    added: dict[str, list[float]] = {"new": [], "cached": []}
    for i in range(switches):
        for kind, morph in (("new", Morphology.sample(rng)), ("cached", seen[i % 2])):
            switched = _timed_reset(env, i, {"morph": morph})
            same = _timed_reset(env, i, None)
            rows[kind].append(switched)
            rows["same"].append(same)
            added[kind].append(switched["reset total"] - same["reset total"])
    gl_kept = env.unwrapped._onboard._gl is gl
    env.close()
    out: dict[str, Any] = {"switches": switches, "target_ms": TARGETS["switch_ms"]}
    for kind, values in rows.items():
        names = sorted({k for r in values for k in r})
        out[kind] = {k: median_ms([r.get(k, 0.0) for r in values]) for k in names}
    out["switch_new_ms"] = median_ms(added["new"])
    out["switch_cached_ms"] = median_ms(added["cached"])
    out["reset_same_design_ms"] = out["same"]["reset total"]
    out["reset_new_design_ms"] = out["new"]["reset total"]
    out["cache"] = _cache_state()
    out["gl_context_kept"] = gl_kept
    return out


# ------------------------------------------------------------------------------- render variants
def bench_render(task: str, image_size: int, frames: int = 300) -> dict[str, float]:
    """Median wall time [ms] of the onboard render (update_scene + render) of the human design with
    parts of the scene left out: what a cheaper image would save (each changes the images)."""
    base = build_model(None, task)
    skybox = mujoco.mjtRndFlag.mjRND_SKYBOX

    def variant(textures: bool, sky: bool, geoms: bool) -> Callable[[], Any]:
        model = copy.deepcopy(base)
        option = mujoco.MjvOption()
        if not textures:
            model.mat_texid[:] = -1
        if not geoms:
            model.geom_group[:] = 5
            option.geomgroup[5] = 0
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        renderer = mujoco.Renderer(model, image_size, image_size)
        renderers.append(renderer)

        def render() -> None:
            renderer.update_scene(data, camera="onboard", scene_option=option)
            renderer.scene.flags[skybox] = sky
            renderer.render()

        return render

    renderers: list[mujoco.Renderer] = []
    variants = {
        "as is": variant(True, True, True),
        "no skybox": variant(True, False, True),
        "no textures (floor checker), no skybox": variant(False, False, True),
        "no geoms, no skybox (per-frame floor)": variant(False, False, False),
    }
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(frames):
        for name, render in variants.items():
            t0 = time.perf_counter()
            render()
            times[name].append(time.perf_counter() - t0)
    for renderer in renderers:
        renderer.close()
    return {k: median_ms(v[10:]) for k, v in times.items()}


# -------------------------------------------------------------------------------------- 3. peers
def ensure_peer_venv(path: Path) -> dict[str, Any]:
    python = path / "bin" / "python"
    if python.exists():
        return {"created": False}
    print(f"bench_env: creating {path} for the peers ({' '.join(PEER_PACKAGES)}), ~2 min once")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "-q", *PEER_PACKAGES], check=True)
    size = subprocess.run(["du", "-sm", str(path)], capture_output=True, text=True).stdout
    return {"created": True, "seconds": time.perf_counter() - t0, "MiB": int(size.split()[0])}


def our_random_steps(task: str, image_size: int, steps: int) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of each step, random actions."""
    env = gym.make(morphgym.ENV_IDS[task], image_size=image_size)
    env.reset(seed=0)
    env.action_space.seed(0)
    times, cpu = [], []
    for i in range(steps):
        action = env.action_space.sample()
        c0 = time.process_time()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        if terminated or truncated:
            env.reset(seed=i)
    env.close()
    return times[10:], cpu[10:]


def bench_peers(task: str, image_size: int, steps: int, venv: Path, lift_steps: int) -> dict:
    venv_info = ensure_peer_venv(venv)
    ours, ours_cpu = our_random_steps(task, image_size, steps)
    run = subprocess.run(
        [
            str(venv / "bin" / "python"),
            str(ROOT / "bench_peers.py"),
            "--fetch-steps",
            str(steps),
            "--lift-steps",
            str(lift_steps),
            "--size",
            str(image_size),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
    )
    if run.returncode != 0:
        raise RuntimeError(f"bench_peers.py failed:\n{run.stderr[-3000:]}")
    peers = json.loads(run.stdout.strip().splitlines()[-1])
    more, more_cpu = our_random_steps(task, image_size, steps)
    ours, ours_cpu = ours + more, ours_cpu + more_cpu
    ours_rate = 1e3 / median_ms(ours)
    ours_cpu_rate = 1e3 / median_ms(ours_cpu)
    return {
        "ours_steps_per_cpu_s": ours_cpu_rate,
        "vs_fetch_cpu": ours_cpu_rate / peers["fetch"]["steps_per_cpu_s"],
        "vs_lift_cpu": ours_cpu_rate / peers["lift"]["steps_per_cpu_s"],
        "venv": str(venv),
        "venv_setup": venv_info,
        "ours_steps_per_s": ours_rate,
        "ours_step_ms": median_ms(ours),
        "peers": peers,
        "vs_fetch": ours_rate / peers["fetch"]["steps_per_s"],
        "vs_lift": ours_rate / peers["lift"]["steps_per_s"],
        "targets": {"vs_fetch": TARGETS["vs_fetch"], "vs_lift": TARGETS["vs_lift"]},
    }


# -------------------------------------------------------------------------------------- report
def print_report(result: dict[str, Any]) -> None:
    s = result["step"]
    print(
        f"\nEnv step: {s['task']}, {s['image_size']}² image, expert actions, {s['steps_timed']} steps"
    )
    print(f"  {'part':<44} {'ms':>7}")
    for name, ms in s["parts_ms"].items():
        mark = "*" if name in UNAVOIDABLE else " "
        print(f"  {mark}{name:<43} {ms:7.3f}")
    plain, timed = s["step_ms"], s["step_ms_instrumented"]
    print(f"  {'env.step (plain) / (instrumented)':<44} {plain:7.3f} / {timed:.3f}")
    print(f"  {'* unavoidable parts':<44} {s['unavoidable_ms']:7.3f}")
    print(
        f"  step / unavoidable: {s['ratio']:.3f} (paired per step), "
        f"{s['ratio_of_medians']:.3f} (plain medians); target <= {s['target']}"
    )
    print("  onboard render with parts of the scene left out (changes the image):")
    for name, ms in result["render_variants_ms"].items():
        print(f"    {name:<42} {ms:7.3f}")
    if "switch" in result:
        w = result["switch"]
        print(
            f"\nDesign switch ({s['task']}): reset(options={{'morph': m}}), median of {w['switches']}"
        )
        print(f"  {'ms':<42} {'median':>8}")
        for key, label in (
            ("switch_new_ms", "switch to a new design (adds)"),
            ("switch_cached_ms", "switch to a compiled design (adds)"),
            ("reset_same_design_ms", "reset keeping the design"),
            ("reset_new_design_ms", "reset with a new design (total)"),
        ):
            print(f"  {label:<42} {w[key]:8.1f}")
        for part in sorted(set(w["new"]) - {"reset total"}):
            print(f"    new design: {part:<28} {w['new'][part]:8.1f}")
        print(f"  target <= {w['target_ms']} ms")
        cached = ", ".join(
            f"{name} {c['entries']}/{c['maxsize']} ({c['hits']} hits, {c['misses']} misses)"
            for name, c in w["cache"].items()
        )
        print(f"  cached by build_model: {cached}")
        print(
            f"  onboard GL context kept across all switches: {w['gl_context_kept']}\n"
            "  rebuilt at each switch: MjData, Scene, IKController, MjrContext + MjvScene"
        )
    if "peers" in result:
        p = result["peers"]
        print(f"\nPeers, {s['image_size']}² image each step, random actions (median step)")
        print(
            f"  {'env':<56} {'steps/s':>8} {'ours/it':>8} {'per CPU-s':>10} {'ours/it':>8} "
            f"{'target':>7}"
        )
        print(
            f"  {'morphgym ' + s['task'] + ' (this run)':<56} {p['ours_steps_per_s']:8.1f} "
            f"{'':>8} {p['ours_steps_per_cpu_s']:10.1f}"
        )
        for key in ("fetch", "lift"):
            peer = p["peers"][key]
            print(
                f"  {peer['name']:<56} {peer['steps_per_s']:8.1f} {p['vs_' + key]:8.2f} "
                f"{peer['steps_per_cpu_s']:10.1f} {p['vs_' + key + '_cpu']:8.2f} "
                f"{p['targets']['vs_' + key]:7.1f}"
            )
            for part, ms in peer["parts_ms"].items():
                print(f"      {part:<54} {ms:8.2f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="pick", choices=morphgym.TASKS)
    parser.add_argument("--image-size", type=int, default=150)
    parser.add_argument("--steps", type=int, default=600, help="env steps of the breakdown")
    parser.add_argument("--switches", type=int, default=12, help="design switches of each kind")
    parser.add_argument("--peer-steps", type=int, default=300)
    parser.add_argument("--lift-steps", type=int, default=40)
    parser.add_argument("--no-peers", action="store_true")
    parser.add_argument("--peers-venv", type=Path, default=Path("/tmp/peers-venv"))
    parser.add_argument("--json", type=Path, default=ROOT / "results" / "bench_env.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    result: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}, "
        f"mujoco {mujoco.__version__}, MUJOCO_GL={os.environ.get('MUJOCO_GL')}",
    }
    result["step"] = bench_step(args.task, args.steps, args.image_size)
    result["render_variants_ms"] = bench_render(args.task, args.image_size)
    if args.switches:
        result["switch"] = bench_switch(args.task, args.image_size, args.switches)
    if not args.no_peers:
        result["peers"] = bench_peers(
            args.task, args.image_size, args.peer_steps, args.peers_venv, args.lift_steps
        )
    result["wall_s"] = time.perf_counter() - t0
    print_report(result)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1) + "\n")
    print(f"\nbench_env: {result['wall_s']:.0f} s; figures in {args.json}")


if __name__ == "__main__":
    main()
