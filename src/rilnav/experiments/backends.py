"""Where experiment tasks run: `process` (a local spawn process pool, the default) or `ray` (Ray tasks on a
local Ray or an existing cluster). Either way the coordinator gets each task's result as it finishes and is
the only process that writes results; a task is a plain function of its arguments, so both give the same
results."""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from typing import Any

BACKENDS = ("process", "ray")


def cores() -> int:
    """The cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def check_backend(backend: str, address: str | None = None) -> None:
    """A `ValueError` naming the problem when `backend` is unknown or cannot run here."""
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is unknown: allowed {' or '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ValueError("--address is for --backend ray only")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ValueError("--backend ray needs Ray: pip install 'rilnav[ray]'") from None


def run_tasks(function: Callable[..., Any], tasks: Sequence[tuple], on_result: Callable[[Any], None],
              backend: str = "process", workers: int = 0, address: str | None = None, retries: int = 0) -> None:
    """Call `on_result(function(*task))` for every task, in the order they finish, in this process.

    process: `workers` processes (0: one per core; 1: in this process). ray: a local Ray with `workers` CPUs
    (0: every core) when `address` is None, else the cluster at `address` ("auto", "ray://host:port").
    Ctrl-C, a failed task or an error in `on_result` stops every other task at once (not when they finish).
    `retries` (ray): times Ray runs a task again when the worker running it dies (for idempotent tasks only)."""
    check_backend(backend, address)
    if backend == "ray":
        _run_ray(function, tasks, on_result, workers, address, retries)
        return
    workers = min(len(tasks), workers or cores())
    if workers <= 1:
        for task in tasks:
            on_result(function(*task))
        return
    _run_pool(function, tasks, on_result, workers)


def init_worker(coordinator: int) -> None:
    """A worker ignores Ctrl-C (the coordinator handles it), uses one torch thread, and dies with the
    coordinator (Linux: PR_SET_PDEATHSIG), so a killed run leaves no orphans behind."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if sys.platform.startswith("linux"):
        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
        if os.getppid() != coordinator:  # it died before the line above
            os._exit(1)


def _run_pool(function: Callable[..., Any], tasks: Sequence[tuple], on_result: Callable[[Any], None],
              workers: int) -> None:
    context = multiprocessing.get_context("spawn")  # torch and numba are not fork-safe
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=init_worker,
                               initargs=(os.getpid(),))
    try:
        futures = [pool.submit(function, *task) for task in tasks]
        for future in as_completed(futures):
            on_result(future.result())
    except BaseException:  # Ctrl-C, a failed task or a failed consumer: stop the other tasks now
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _start_ray(workers: int, address: str | None) -> None:
    """Start a local Ray with `workers` CPUs (0: one per core), or connect to the cluster at `address`."""
    import ray  # optional dependency: rilnav[ray]

    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if address is None:
        options["num_cpus"] = workers or cores()
    else:
        options["address"] = address
    try:
        ray.init(**options)
    except ConnectionError as error:
        raise ValueError(f"cannot reach the Ray cluster at {address}: {error}") from None


@contextmanager
def backend_session(backend: str, workers: int = 0, address: str | None = None) -> Iterator[None]:
    """Ray started (or its cluster reached) for the whole block, so an unreachable cluster is refused before the
    caller writes anything; `run_tasks` inside it uses that session. Nothing to do for processes."""
    if backend != "ray":
        yield
        return
    import ray  # optional dependency: rilnav[ray]

    if ray.is_initialized():
        yield
        return
    _start_ray(workers, address)
    try:
        yield
    finally:
        ray.shutdown()


def _run_ray(function: Callable[..., Any], tasks: Sequence[tuple], on_result: Callable[[Any], None], workers: int,
             address: str | None, retries: int = 0) -> None:
    import ray  # optional dependency: rilnav[ray]

    with backend_session("ray", workers, address):
        remote = ray.remote(num_cpus=1, max_retries=retries)(function)
        pending = [remote.remote(*task) for task in tasks]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                on_result(ray.get(done[0]))
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise


def seed_groups(seeds: int, workers: int) -> list[tuple[int, ...]]:
    """The seeds 0 .. seeds - 1 in `workers` contiguous groups as equal as can be (the larger first): a worker
    trains one group, the seeds of a DQN learner together (`rilnav.agents.api.train_group`)."""
    workers = max(1, min(workers, seeds))
    size, extra = divmod(seeds, workers)
    groups, start = [], 0
    for k in range(workers):
        end = start + size + (k < extra)
        groups.append(tuple(range(start, end)))
        start = end
    return groups
