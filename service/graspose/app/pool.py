"""The solver off the event loop: a spawn-context process pool.

A semaphore admits at most ``workers`` solves at a time, so the timeout that
guards a solve measures its run, not its wait in a queue.  The solver stops
itself at ``options.deadline_ms`` (answering ``complete: false``); only a stuck
worker reaches the pool's timeout, and then the pool is replaced.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.process import BaseProcess

from graspose.app.errors import ServiceUnavailableError, SolverTimeoutError
from graspose.core.model import GraspReading, Hand, ObjectModel, SolveOptions, SolveResult

log = logging.getLogger("graspose.pool")


def _solve_in_worker(
    hand: Hand, objects: Sequence[ObjectModel], reading: GraspReading, options: SolveOptions
) -> SolveResult:
    from graspose.core.solver.search import solve

    return solve(hand, objects, reading, options)


#: How often a worker checks that the service process that started it is still there.
PARENT_POLL_S = 0.5


def _exit_with_parent(parent_pid: int) -> None:
    """Worker initializer: exit when the service process is gone (SIGKILLed, say).

    A worker holds its own end of the executor's pipes, so it would otherwise wait forever
    for work from a parent that no longer exists.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(0)

    threading.Thread(target=watch, name="graspose-parent-watch", daemon=True).start()


def _warm_worker() -> bool:
    """Import the solver in the worker so the first request does not pay for it."""
    try:
        import graspose.core.solver.search  # noqa: F401
    except ImportError:
        return False
    return True


def _workers(executor: ProcessPoolExecutor | None) -> list[BaseProcess]:
    """The worker processes of ``executor`` (its private table: the stdlib has no public one)."""
    procs = getattr(executor, "_processes", None) or {}
    return list(procs.values())


class SolverPool:
    """A :class:`ProcessPoolExecutor` (spawn) with admission control and stuck-worker recovery."""

    def __init__(
        self, workers: int = 1, margin_s: float = 0.5, queue_timeout_s: float = 10.0
    ) -> None:
        self.workers = workers
        self.margin_s = margin_s
        self.queue_timeout_s = queue_timeout_s
        self._executor: ProcessPoolExecutor | None = None
        self._slots = asyncio.Semaphore(workers)
        self.restarts = 0

    def _new_executor(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_exit_with_parent,
            initargs=(os.getpid(),),
        )

    def worker_pids(self) -> list[int]:
        """Process ids of the running workers (for tests and diagnostics)."""
        return [p.pid for p in _workers(self._executor) if p.pid is not None]

    async def start(self, warm: bool = True) -> None:
        self._executor = self._new_executor()
        if warm:
            loop = asyncio.get_running_loop()
            ex = self._executor
            await asyncio.gather(
                *(loop.run_in_executor(ex, _warm_worker) for _ in range(self.workers))
            )

    async def close(self, timeout_s: float | None = None) -> None:
        """Stop the workers; with ``timeout_s``, kill those still solving after it."""
        ex, self._executor = self._executor, None
        if ex is None:
            return
        procs = _workers(ex)
        done = asyncio.ensure_future(asyncio.to_thread(ex.shutdown, True, cancel_futures=True))
        try:
            await asyncio.wait_for(asyncio.shield(done), timeout_s)
        except TimeoutError:
            log.warning("solver workers still busy %.1f s into shutdown: killing them", timeout_s)
            for proc in procs:
                proc.kill()
            await done

    def _replace(self, broken: ProcessPoolExecutor | None) -> None:
        """Kill the workers of ``broken`` (one is stuck) and start a fresh pool.

        Only while ``broken`` is still the running pool: after :meth:`close` (or another
        request's replacement) there is nothing to replace.
        """
        old = self._executor
        if old is None or old is not broken:
            return
        self._executor = self._new_executor()
        self.restarts += 1
        for proc in _workers(old):
            proc.kill()
        old.shutdown(wait=False, cancel_futures=True)

    async def solve(
        self,
        hand: Hand,
        objects: Sequence[ObjectModel],
        reading: GraspReading,
        options: SolveOptions,
    ) -> tuple[SolveResult, float]:
        """Run one search; returns the result and its wall time (s, queue excluded)."""
        if self._executor is None:
            raise ServiceUnavailableError("the solver pool is not running")
        try:
            await asyncio.wait_for(self._slots.acquire(), self.queue_timeout_s)
        except TimeoutError:
            raise ServiceUnavailableError(
                "every solver worker is busy", retry_after_s=1.0
            ) from None
        try:
            loop = asyncio.get_running_loop()
            t0 = time.perf_counter()
            executor = self._executor
            if executor is None:  # closed while this request waited for a slot
                raise ServiceUnavailableError("the solver pool is shutting down")
            fut = loop.run_in_executor(
                executor, _solve_in_worker, hand, tuple(objects), reading, options
            )
            timeout = options.deadline_ms / 1000.0 + self.margin_s
            try:
                result = await asyncio.wait_for(fut, timeout)
            except TimeoutError:
                log.error(
                    "solver worker stuck past its deadline (%.0f ms): replacing the pool",
                    options.deadline_ms,
                )
                self._replace(executor)
                raise SolverTimeoutError(
                    f"the solver did not answer within its deadline ({options.deadline_ms:g} ms)"
                ) from None
            except BrokenProcessPool:
                self._replace(executor)
                raise ServiceUnavailableError(
                    "a solver worker died; the pool was restarted", retry_after_s=0.5
                ) from None
            return result, time.perf_counter() - t0
        finally:
            self._slots.release()
