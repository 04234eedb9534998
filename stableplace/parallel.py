"""Running independent per-object tasks: in this process, a process pool, or a Ray cluster.

Dataset builds, evaluations and hard-negative labelling all do the same thing: one
function per object, each object with its own derived seed, the results written by the
caller as they arrive. :func:`run_tasks` is that loop for every executor, so a job's
files do not depend on where its tasks ran.

Workers only compute; the calling process writes every file (atomically, as each result
arrives). A Ray cluster therefore needs no storage shared with the machine that started
the job, and killing the job loses only the tasks still running.

Executors:

``process`` (default)
    ``workers`` = 1 runs in this process; more uses a :class:`ProcessPoolExecutor`.
``ray``
    Ray tasks, each asking for one CPU. Without ``address`` it joins the Ray instance this
    process already started (``ray.init`` before the call) or starts a local one with
    ``workers`` CPUs; with ``address`` (``auto`` or ``HOST:PORT``) it connects to an
    existing cluster whose nodes have stableplace installed. Ray is the optional extra
    ``stableplace[ray]``.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass

from stableplace.errors import StableplaceError

EXECUTORS = ("process", "ray")

RAY_MISSING = ("--executor ray needs Ray, an optional extra: "
               "pip install 'stableplace[ray]' (or pip install 'ray>=2.40')")


@dataclass(frozen=True)
class Executor:
    """Where a job's tasks run (see the module docstring)."""

    kind: str = "process"
    workers: int = 1
    address: str | None = None

    def __post_init__(self):
        if self.kind not in EXECUTORS:
            raise StableplaceError(f"unknown executor {self.kind!r}; choose one of "
                                   f"{', '.join(EXECUTORS)}")
        if self.workers < 1:
            raise StableplaceError("--workers must be positive")
        if self.address and self.kind != "ray":
            raise StableplaceError("--address is for --executor ray")
        if self.kind == "ray":
            require_ray()


def require_ray():
    """The ``ray`` module, or a one-line error that says how to install it."""
    try:
        import ray
    except ImportError:
        raise StableplaceError(RAY_MISSING) from None
    return ray


def run_tasks(function: Callable, tasks: Iterable[tuple], executor: Executor,
              initializer: Callable | None = None, initargs: tuple = ()) -> Iterator:
    """Yield ``function(*task)`` for every task, in the order the tasks finish.

    ``tasks`` is consumed lazily, a few per worker ahead, so a generator that reads each
    object from disk keeps memory flat on a large collection. ``initializer(*initargs)``
    runs once in every worker process before its first task (loading networks, setting
    thread counts). The first failing task raises here; the tasks still queued are
    cancelled.
    """
    tasks = iter(tasks)
    if executor.kind == "ray":
        yield from _run_ray(function, tasks, executor, initializer, initargs)
    elif executor.workers <= 1:
        if initializer is not None:
            initializer(*initargs)
        for task in tasks:
            yield function(*task)
    else:
        # Fresh interpreters, not forks: a fork of a process that already simulated or
        # ran torch (threads, PyBullet state) can hang, as a serial build followed by a
        # pooled one in one benchmark did.
        pool = ProcessPoolExecutor(executor.workers, mp_context=multiprocessing.get_context(
            "spawn"), initializer=initializer, initargs=initargs)
        running: set = set()
        completed = False
        try:
            while True:
                while len(running) < 2 * executor.workers and (
                        task := next(tasks, None)) is not None:
                    running.add(pool.submit(function, *task))
                if not running:
                    break
                finished, running = wait(running, return_when=FIRST_COMPLETED)
                for future in finished:
                    yield future.result()
            completed = True
        finally:
            for future in running:
                future.cancel()
            if not completed:
                # Interrupted (Ctrl-C, SIGTERM, a failed task): workers would otherwise go
                # on computing tasks nobody will collect, for minutes, after the job ends.
                # (ProcessPoolExecutor.terminate_workers needs Python 3.14.)
                for process in list((getattr(pool, "_processes", None) or {}).values()):
                    process.terminate()
            pool.shutdown(wait=True, cancel_futures=True)


# -- Ray ----------------------------------------------------------------------------------
#: Initializers already run in this (Ray worker) process, by (function, arguments).
_INITIALIZED: set = set()


def _call_in_ray_worker(function: Callable, initializer: Callable | None, initargs: tuple,
                        task: tuple):
    # Ray reuses worker processes between tasks: initialise each process once, like a
    # process pool's initializer.
    if initializer is not None:
        key = (initializer.__module__, initializer.__qualname__, repr(initargs))
        if key not in _INITIALIZED:
            initializer(*initargs)
            _INITIALIZED.add(key)
    return function(*task)


def _run_ray(function: Callable, tasks: Iterator[tuple], executor: Executor,
             initializer: Callable | None, initargs: tuple) -> Iterator:
    ray = require_ray()
    started_here = False
    if not ray.is_initialized():
        options = {"include_dashboard": False, "log_to_driver": False,
                   "configure_logging": False}
        try:
            if executor.address:
                ray.init(address=executor.address, **options)
            else:
                ray.init(num_cpus=executor.workers, **options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = executor.address or "a local instance"
            raise StableplaceError(f"cannot start Ray ({where}): "
                                   f"{' '.join(str(exc).split())[:200]}") from None
        started_here = True
    remote = ray.remote(num_cpus=1, max_retries=2)(_call_in_ray_worker)
    # A bounded window of submitted tasks: results stream back to this process as they
    # finish instead of piling up in the object store of a 50,000-object job.
    window = max(2 * int(ray.cluster_resources().get("CPU", executor.workers)), 2)
    running: list = []

    def submit(count: int) -> None:
        while len(running) < count and (task := next(tasks, None)) is not None:
            running.append(remote.remote(function, initializer, initargs, task))

    try:
        submit(window)
        while running:
            finished, running[:] = ray.wait(running, num_returns=1)
            for ref in finished:
                yield _ray_result(ray, ref)
            submit(window)
    finally:
        for ref in running:
            ray.cancel(ref, force=True)
        if started_here:
            ray.shutdown()


def _ray_result(ray, ref):
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        # The task's own exception, as a process pool would raise it (a StableplaceError
        # stays a one-line error).
        cause = getattr(exc, "cause", None)
        if isinstance(cause, Exception):
            raise cause from None
        raise
