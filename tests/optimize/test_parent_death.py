"""A SIGKILLed ``magic`` command (an out-of-memory kill, a preempted job) leaves no process behind."""

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

GRACE_S = 15.0  # the bound: nothing of the killed command runs this long after the kill


def processes(session: int) -> dict[int, tuple[int, str]]:
    """The live processes of ``session``: pid → (parent pid, command line); zombies have exited."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # exited meanwhile
            continue
        state, ppid, sid = fields[0], int(fields[1]), int(fields[3])
        if sid == session and state != "Z":
            found[int(entry.name)] = (ppid, cmdline)
    return found


def workers_below(pid: int, session: int, depth: int) -> int:
    """The pool workers ``depth`` generations below ``pid`` (1: its children) that have imported
    morphgym (MuJoCo mapped), i.e. reached their initializer, which arms the exit."""
    procs, level = processes(session), {pid}
    for _ in range(depth):
        level = {p for p, (ppid, _) in procs.items() if ppid in level}
    return sum("spawn_main" in procs[p][1] and _maps_mujoco(p) for p in level)


def _maps_mujoco(pid: int) -> bool:
    try:
        return "mujoco" in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def kill_leaves_nothing(
    command: str, out: Path, workers: int, depth: int, timeout: float = 240
) -> None:
    """Starts ``magic <command> --out <out>`` in its own session, waits for ``workers`` pool
    workers ``depth`` generations below it, SIGKILLs it alone and asserts that its session is
    empty within GRACE_S."""
    args = [*command.split(), "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "optimize.app.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # session id = its pid: every process it starts is found by it
    )
    sid = proc.pid
    try:
        deadline = time.time() + timeout
        while workers_below(sid, sid, depth) < workers:
            assert proc.poll() is None, f"magic {args[0]} ended (rc {proc.returncode}) early"
            assert time.time() < deadline, f"no {workers} workers at depth {depth} in {timeout} s"
            time.sleep(0.2)
        time.sleep(1.0)  # the workers at work, past their initializer
        kill_and_expect_nothing_left(proc)
    finally:
        clean_up(proc)


def kill_and_expect_nothing_left(proc: subprocess.Popen) -> None:
    """SIGKILLs ``proc`` alone (started with its own session) and asserts that its session is
    empty within GRACE_S."""
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    killed = time.time()
    while processes(proc.pid) and time.time() - killed < GRACE_S:
        time.sleep(0.2)
    left = processes(proc.pid)
    assert not left, f"{time.time() - killed:.0f} s after the kill, still running: {left}"


def clean_up(proc: subprocess.Popen) -> None:
    """Kills whatever of ``proc``'s session a failed test left running."""
    for pid in processes(proc.pid):
        os.kill(pid, signal.SIGKILL)
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def test_killed_collect_leaves_no_worker(tmp_path):
    """``magic collect --workers 2`` killed: its workers and the resource tracker exit."""
    command = "collect --task reach --episodes 50 --workers 2 --image-size 24"
    kill_leaves_nothing(command, tmp_path / "data", workers=2, depth=1)


def test_killed_optimize_leaves_no_nested_worker(tmp_path):
    """``magic optimize --parallel 2 --eval.workers 2`` killed: the design workers and the evaluation
    workers each of them started exit (the exit cascades)."""
    command = (
        "optimize --objective expert --budget 50 --parallel 2 --eval.workers 2 "
        "--eval.envs-per-worker 1 --eval.image-size 24 --episodes 8 --top-k 1 --top-k-episodes 2"
    )
    kill_leaves_nothing(command, tmp_path / "search", workers=2, depth=2)


def test_killed_run_leaves_no_worker(tmp_path):
    """``magic run --config tiny --collect.workers 2`` killed in its collection: nothing left."""
    kill_leaves_nothing(
        "run --config tiny --collect.workers 2", tmp_path / "run", workers=2, depth=1
    )


#: A notebook's first try: an env made, reset and stepped (it renders), then gymnasium's async
#: vector env, whose default context forks the rendering parent.
_NOTEBOOK = """
import sys, time
import gymnasium as gym
import morphgym

env = gym.make("MorphReach-v0", image_size=24)
env.reset(seed=0)
env.step(env.action_space.sample())
vec = gym.make_vec("MorphReach-v0", num_envs=2, vectorization_mode="async", image_size=24)
vec.reset(seed=0)
vec.step(vec.action_space.sample())
print("stepped", flush=True)
time.sleep(600)
"""


def test_async_vector_env_after_a_render_steps_and_dies_with_its_parent():
    """``gym.make_vec(..., vectorization_mode="async")`` after a render in the same process resets
    and steps within seconds (it hung forever in llvmpipe's threads), and its forked workers exit
    when that process is SIGKILLed."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _NOTEBOOK],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # session id = its pid
    )
    try:
        assert proc.stdout is not None
        deadline, out = time.time() + 60, b""
        while b"stepped" not in out and time.time() < deadline and proc.poll() is None:
            if select.select([proc.stdout], [], [], 0.2)[0]:
                out += os.read(proc.stdout.fileno(), 1024)
        assert b"stepped" in out, "the async vector env hung (or failed) after a render"
        assert len(processes(proc.pid)) >= 3  # the parent and its two env workers
        kill_and_expect_nothing_left(proc)
    finally:
        clean_up(proc)
