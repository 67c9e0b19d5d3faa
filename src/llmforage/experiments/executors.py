"""Where a sweep's tasks run: inline, a local process pool (the default), or Ray.

Every executor runs :func:`llmforage.experiments.tasks.execute` on each task and yields the results as they
finish, in any order; the coordinator (experiments.sweep) writes each to the results store.  A task's
result depends on its seeds alone (engine determinism), so every executor gives the same numbers.

- ``inline``: in this process, one task after another (all numba threads for the task's trial batch).
- ``process``: a spawned process pool, one task per worker at a time and one numba thread per worker
  (the workers fill the cores); a worker that dies fails its task, not the sweep.
- ``ray``: one Ray task per sweep task (``num_cpus=1``); ``address`` is a cluster's (``ray://...`` or
  ``auto``), or None for a local ``ray.init()`` with ``workers`` CPUs.  Needs the ``ray`` extra.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import replace
from typing import Protocol

from llmforage.experiments.tasks import Task, TaskResult, execute

EXECUTORS = ("inline", "process", "ray")


class Executor(Protocol):
    name: str

    def run(self, tasks: Iterable[Task]) -> Iterator[TaskResult]: ...

    def close(self) -> None: ...


class InlineExecutor:
    name = "inline"

    def run(self, tasks: Iterable[Task]) -> Iterator[TaskResult]:
        for task in tasks:
            yield execute(task)

    def close(self) -> None:
        pass


def _failed(task: Task, error: str) -> TaskResult:
    rows = [{"seed": s, "status": "failed", "error": error} for s in task.seeds]
    return TaskResult(task.task, task.cell, task.policy, task.seeds, "failed", 0.0, rows, error)


def _one_numba_thread() -> None:
    import numba

    numba.set_num_threads(1)


def process_pool(workers: int | None = None) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes (default: one per core), each with one numba thread since the
    workers already fill the cores; spawned, not forked: numba's threading layer must not be forked once
    started.  The sweep's process executor runs in one; ``tune --per-config`` hands one to the GA."""
    workers = max(1, int(workers or os.cpu_count() or 1))
    context = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_one_numba_thread)


class ProcessExecutor:
    name = "process"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self._pool = process_pool(self.workers)

    def run(self, tasks: Iterable[Task]) -> Iterator[TaskResult]:
        pending: dict[Future, Task] = {}
        for task in tasks:
            pending[self._pool.submit(execute, replace(task, numba_threads=1))] = task
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                task = pending.pop(future)
                try:
                    yield future.result()
                except Exception as exc:  # a dead worker fails its task only
                    yield _failed(task, f"worker failed: {type(exc).__name__}: {exc}")

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError as exc:  # pragma: no cover - depends on the extra
            raise RuntimeError("the Ray executor needs the ray extra: pip install 'llmforage[ray]'") from exc
        self._ray = ray
        self._own = not ray.is_initialized()
        if self._own:
            options = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                options["num_cpus"] = max(1, int(workers or os.cpu_count() or 1))
            ray.init(address=address, **options)
        self._remote = ray.remote(num_cpus=1)(execute)

    def run(self, tasks: Iterable[Task]) -> Iterator[TaskResult]:
        ray = self._ray
        refs = {self._remote.remote(replace(task, numba_threads=1)): task for task in tasks}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                task = refs.pop(ref)
                try:
                    yield ray.get(ref)
                except Exception as exc:  # a lost Ray worker fails its task only
                    yield _failed(task, f"ray task failed: {type(exc).__name__}: {exc}")

    def close(self) -> None:
        if self._own:
            self._ray.shutdown()


def make_executor(name: str, workers: int | None = None, address: str | None = None) -> Executor:
    if name == "inline":
        return InlineExecutor()
    if name == "process":
        return ProcessExecutor(workers)
    if name == "ray":
        return RayExecutor(address, workers)
    raise ValueError(f"executor = {name!r}; allowed: {', '.join(EXECUTORS)}")
