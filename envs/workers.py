"""One worker pool for every parallel stage: collection, perturbation, DAgger rollouts, evaluation, search.

:class:`WorkerPool` runs module-level functions on ``workers`` workers of one of three backends:

* ``inline``: in this process, each job when it is submitted (one worker: no pickling, and a kill
  leaves no process behind);
* ``process``: spawned processes (``spawn``, not ``fork``: a child forked after a MuJoCo renderer
  exists inherits its GL state and can hang in it);
* ``ray``: Ray tasks of ``num_cpus`` CPUs each, on the cluster at ``ray_address`` (or
  ``RAY_ADDRESS``, or a local Ray this pool starts). Ray is imported only here and only then.

It serves both shapes its callers use: :meth:`WorkerPool.map` keeps ``workers`` calls in flight,
draws the next call only when one finishes (a caller's call iterator may depend on the results so
far) and yields the results as they complete (a progress bar) or in call order;
:meth:`WorkerPool.submit` returns a :class:`concurrent.futures.Future` for every backend, so a
caller that keeps its own jobs in flight (the search) waits with :func:`concurrent.futures.wait`.

A process worker dies with the process that started it (:func:`exit_with_parent`, its
initializer): a SIGKILLed parent (an out-of-memory kill, a preempted job) would otherwise leave its
workers blocked forever on the job queue, whose write end they hold themselves, and with them
multiprocessing's resource tracker, which exits once no process holds its pipe. A worker that
starts its own pool (a search's design worker evaluating on its own workers) is a parent in turn,
so the exit cascades. Ray's workers belong to Ray, which ends a dead driver's tasks itself.
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import inspect
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, Literal, TypeVar

from morphgym.errors import MorphgymError

Backend = Literal["inline", "process", "ray"]
#: The valid values of :class:`WorkerPool`'s ``backend``.
BACKENDS: tuple[str, ...] = ("inline", "process", "ray")
#: Seconds between two looks at the parent where the kernel cannot signal its death.
PARENT_POLL_S = 1.0
#: ``prctl`` option of Linux's ``<sys/prctl.h>``: the signal this process gets when its parent dies.
PR_SET_PDEATHSIG = 1

R = TypeVar("R")


class WorkerPoolError(MorphgymError, ValueError):
    """A bad worker pool argument (worker count, backend)."""


def exit_with_parent(parent: int) -> None:
    """Makes this process exit when process ``parent`` does (a process worker's initializer).

    On Linux the kernel sends SIGKILL at the parent's death (``prctl(PR_SET_PDEATHSIG)``); elsewhere
    a daemon thread looks at ``os.getppid()`` every :data:`PARENT_POLL_S` s and exits when it
    changed. Either way, a parent already gone when this runs (it died during the spawn, before the
    signal was armed) makes this process exit at once.

    The kernel signals the death of the parent *thread* that started this process: start a pool's
    workers from a thread that lives as long as the pool (every caller here uses its main thread).

    Args:
        parent: pid of the process that started this one, read there before the spawn.
    """
    if not _arm_death_signal():
        watch_parent(parent)
    if os.getppid() != parent:  # checked after arming: no window in which a death goes unseen
        os._exit(1)


def watch_parent(parent: int, interval: float = PARENT_POLL_S) -> threading.Thread:
    """Starts a daemon thread that exits this process once its parent is no longer ``parent``
    (the orphan is adopted by another process): :func:`exit_with_parent`'s portable way.

    Args:
        parent: pid of the parent to outlive no longer.
        interval: seconds between two looks at ``os.getppid()``.

    Returns:
        The thread, started.
    """
    thread = threading.Thread(
        target=_poll_parent, args=(parent, interval), name="watch-parent", daemon=True
    )
    thread.start()
    return thread


def _arm_death_signal() -> bool:
    """Asks Linux for SIGKILL at the parent's death; False where ``prctl`` is unavailable."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl  # libc's, linked into the interpreter
    except (OSError, AttributeError):
        return False
    return int(prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)) == 0


def _poll_parent(parent: int, interval: float) -> None:
    while os.getppid() == parent:
        time.sleep(interval)
    os._exit(1)  # no cleanup: the parent that would collect the results is gone


class WorkerPool:
    """``workers`` workers of one backend; a context manager (:meth:`close` on exit).

    Args:
        workers: jobs run at once (>= 1); :meth:`map` keeps this many in flight.
        backend: ``inline``, ``process`` or ``ray`` (module docstring); ``None`` picks ``inline``
            for one worker and ``process`` for more.
        ray_address: the Ray cluster to join when this pool starts Ray (``None``: ``RAY_ADDRESS``,
            else a local Ray); ignored by the other backends and when Ray is already initialised.
        num_cpus: CPUs Ray reserves per task; 1 keeps one env stepper per core.

    Raises:
        WorkerPoolError: ``workers`` < 1, an unknown backend, or ``inline`` with several workers.
        ImportError: backend ``ray`` without Ray installed.
    """

    def __init__(
        self,
        workers: int,
        backend: Backend | None = None,
        *,
        ray_address: str | None = None,
        num_cpus: float = 1.0,
    ) -> None:
        if workers < 1:
            raise WorkerPoolError(f"workers must be >= 1, got {workers}")
        backend = backend or ("inline" if workers == 1 else "process")
        if backend not in BACKENDS:
            raise WorkerPoolError(f"unknown backend {backend!r}; valid backends are {BACKENDS}")
        if backend == "inline" and workers != 1:
            raise WorkerPoolError(
                f"the inline backend runs one job at a time: workers must be 1, got {workers}"
            )
        self.workers, self.backend, self.num_cpus = workers, backend, num_cpus
        self._executor: cf.ProcessPoolExecutor | None = None
        self._ray: Any = None
        self._remotes: dict[Callable[..., Any], Any] = {}
        self._ray_jobs: list[tuple[cf.Future, Any]] = []  # (future, ObjectRef) of a Ray job
        if backend == "process":
            self._executor = cf.ProcessPoolExecutor(
                workers,
                mp_context=mp.get_context("spawn"),
                initializer=exit_with_parent,
                initargs=(os.getpid(),),
            )
        elif backend == "ray":
            self._ray = _start_ray(ray_address)

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"WorkerPool(workers={self.workers}, backend={self.backend!r})"

    def submit(self, fn: Callable[..., R], *args: Any) -> cf.Future[R]:
        """Runs ``fn(*args)`` on a worker; its future holds the result or the exception.

        ``fn`` must be a module-level function and ``args`` picklable (except inline). Inline, the
        call runs now and the future is already done.
        """
        if self._executor is not None:
            return self._executor.submit(fn, *args)
        if self._ray is not None:
            # Ray makes tasks of Python functions only; a builtin (pow) runs through _call.
            target, call = (fn, args) if inspect.isfunction(fn) else (_call, (fn, *args))
            if target not in self._remotes:
                self._remotes[target] = self._ray.remote(num_cpus=self.num_cpus)(target)
            ref = self._remotes[target].remote(*call)
            future: cf.Future[R] = ref.future()
            # The reference stays held until the job is done: Ray frees an unreferenced result.
            self._ray_jobs = [job for job in self._ray_jobs if not job[0].done()] + [(future, ref)]
            return future
        future = cf.Future()
        try:
            future.set_result(fn(*args))
        except Exception as exc:  # as a worker's would be: raised by result()
            future.set_exception(exc)
        return future

    def map(
        self, fn: Callable[..., R], calls: Iterable[Sequence[Any]], *, ordered: bool = False
    ) -> Iterator[R]:
        """``fn(*call)`` for each call, ``workers`` at a time; yields each result.

        The next call is drawn from ``calls`` only when a job finishes, so ``calls`` may be a
        generator that looks at the results yielded so far. Closing the iterator early cancels
        the calls not yet started (its pool's :meth:`close` waits for the running ones).

        Args:
            fn: a module-level function.
            calls: the positional arguments of each call.
            ordered: yield in call order; by default as the jobs complete (jobs that complete
                together in call order).

        Raises:
            Exception: the first failed job's exception, when its result is due.
        """
        todo = iter(calls)
        running: dict[cf.Future[R], int] = {}  # a job's future: its call's index
        finished: dict[int, cf.Future[R]] = {}  # done, not yielded yet
        submitted = due = 0  # due: the index ordered= yields next
        try:
            while True:
                while len(running) < self.workers:
                    call = next(todo, None)
                    if call is None:
                        break
                    running[self.submit(fn, *call)] = submitted
                    submitted += 1
                if not running:
                    return
                done, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                for future in done:
                    finished[running.pop(future)] = future
                if not ordered:
                    for index in sorted(finished):
                        yield finished.pop(index).result()
                while due in finished:
                    yield finished.pop(due).result()
                    due += 1
        finally:
            if self._ray is None:  # a Ray future's cancel() would not stop its task
                for future in running:
                    future.cancel()

    def close(self) -> None:
        """Cancels the jobs not started and waits for the running ones (Ray: for all)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
        if self._ray_jobs:
            # Ray cannot cancel a queued task reliably: wait for every one, so that no job's output
            # (a shard) lands after its caller's summary.
            cf.wait([future for future, _ in self._ray_jobs])
            self._ray_jobs = []


def _call(fn: Callable[..., R], *args: Any) -> R:
    return fn(*args)


def _start_ray(address: str | None) -> Any:
    """The ``ray`` module, initialised (joining ``address``) unless it already is."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            "backend 'ray' needs Ray: pip install 'morphgym[ray]' (or use backend 'process')"
        ) from exc
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    return ray
