"""The worker pool: each backend maps and submits alike; a process worker dies with its parent."""

import concurrent.futures as cf
import os
import subprocess
import sys
import time

import pytest

from morphgym.workers import WorkerPool, WorkerPoolError

CALLS = [(3, n, 1000) for n in range(7)]  # pow(3, n, 1000): picklable by reference everywhere
EXPECTED = [pow(*call) for call in CALLS]


def check_pool(pool: WorkerPool) -> None:
    """Map (ordered and as completed) and submit/wait give pow's results; a job's error is raised."""
    assert list(pool.map(pow, CALLS, ordered=True)) == EXPECTED
    assert sorted(pool.map(pow, CALLS)) == sorted(EXPECTED)
    futures = [pool.submit(pow, *call) for call in CALLS]
    done, _ = cf.wait(futures)
    assert [f.result() for f in futures] == EXPECTED and len(done) == len(CALLS)
    with pytest.raises(ZeroDivisionError):
        list(pool.map(divmod, [(1, 1), (1, 0)], ordered=True))
    with pytest.raises(ZeroDivisionError):
        pool.submit(divmod, 1, 0).result()


@pytest.mark.parametrize(("workers", "backend"), [(1, None), (1, "process"), (2, None)])
def test_inline_and_process_pools_give_the_same_results(workers, backend):
    """Inline (one worker) and spawned processes map, submit and raise alike."""
    with WorkerPool(workers, backend) as pool:
        assert pool.backend == (backend or ("inline" if workers == 1 else "process"))
        check_pool(pool)


@pytest.mark.slow
def test_ray_pool_gives_the_same_results():
    """A local Ray maps, submits and raises as the processes do."""
    ray = pytest.importorskip("ray")
    if ray.is_initialized():  # another test's Ray, started with other settings
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        with WorkerPool(2, "ray") as pool:
            check_pool(pool)
    finally:
        ray.shutdown()


def test_map_draws_the_next_call_when_a_job_finishes():
    """A call generator sees the results yielded before it is asked again (collect relies on it)."""
    seen: list[int] = []

    def calls():
        for n in range(4):
            assert len(seen) >= n - 1  # one worker in flight: all but the last one yielded
            yield (2, n)

    with WorkerPool(1) as pool:
        for result in pool.map(pow, calls()):
            seen.append(result)
    assert seen == [1, 2, 4, 8]


def test_bad_pool_arguments_name_the_valid_ones():
    """Workers < 1, an unknown backend and several inline workers are refused, saying why."""
    with pytest.raises(WorkerPoolError, match="workers must be >= 1, got 0"):
        WorkerPool(0)
    with pytest.raises(WorkerPoolError, match=r"unknown backend 'dask'; valid backends are \("):
        WorkerPool(2, "dask")  # type: ignore[arg-type]
    with pytest.raises(WorkerPoolError, match="workers must be 1, got 3"):
        WorkerPool(3, "inline")


ORPHAN = """
import os, subprocess, sys
child = subprocess.Popen(
    [sys.executable, "-c", sys.argv[1], str(os.getpid())], stdout=subprocess.PIPE, text=True
)
if sys.argv[2] == "armed":
    child.stdout.readline()
print(child.pid, flush=True)
"""  # starts the watched child, waits until it is armed (or not: the race), prints its pid, exits

WATCHED = """
import sys, time
from morphgym.workers import {fn}
{fn}(int(sys.argv[1]){extra})
print("armed", flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize(
    ("fn", "extra", "when"),
    [
        ("exit_with_parent", "", "armed"),
        ("exit_with_parent", "", "race"),
        ("watch_parent", ", interval=0.1", "armed"),
    ],
)
def test_orphaned_worker_exits(fn, extra, when):
    """A process armed by exit_with_parent (prctl) or watch_parent (polling) outlives no parent,
    nor one that died before it was armed."""
    watched = WATCHED.format(fn=fn, extra=extra)
    out = subprocess.run(
        [sys.executable, "-c", ORPHAN, watched, when], capture_output=True, text=True, check=True
    )
    pid = int(out.stdout.split()[0])
    deadline = time.time() + 30
    while time.time() < deadline and _alive(pid):
        time.sleep(0.05)
    alive = _alive(pid)
    if alive:
        os.kill(pid, 9)
    assert not alive, f"{fn} ({when}): the orphan {pid} still runs"


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie has exited)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
