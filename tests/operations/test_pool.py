"""The solver pool's workers: they die with the service, and shutdown does not wait on them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from graspose.app.errors import ServiceUnavailableError
from graspose.app.pool import PARENT_POLL_S, SolverPool
from graspose.core.model import GraspReading, Hand, ObjectModel, SolveOptions
from graspose.wire_json import parse_pose_request

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.anyio, pytest.mark.serial]  # wall-clock bounds: run alone


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped) counts as gone.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1][0] != "Z"
    except OSError:
        return False


def _wait_gone(pid: int, timeout_s: float) -> float:
    t0 = time.monotonic()
    while _alive(pid):
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"worker {pid} still alive after {timeout_s} s")
        time.sleep(0.05)
    return time.monotonic() - t0


def _stop(pid: int, timeout_s: float = 5.0) -> None:
    """SIGSTOP ``pid`` and wait until the kernel reports it stopped: it can answer nothing."""
    os.kill(pid, signal.SIGSTOP)
    t0 = time.monotonic()
    while True:
        with open(f"/proc/{pid}/stat") as f:
            if f.read().split(") ", 1)[1][0] == "T":
                return
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"worker {pid} not stopped after {timeout_s} s")
        time.sleep(0.01)


def test_workers_exit_when_the_service_is_killed() -> None:
    """SIGKILL of the service process (an OOM kill, say): its solver worker exits by itself."""
    script = textwrap.dedent(
        """
        import asyncio, os, sys, time
        from graspose.app.pool import SolverPool

        async def main():
            pool = SolverPool(workers=1)
            await pool.start(warm=True)
            print(*pool.worker_pids(), flush=True)
            time.sleep(60)  # killed here

        asyncio.run(main())
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert pids and all(_alive(p) for p in pids)
    finally:
        proc.kill()
        proc.wait()
    for pid in pids:
        _wait_gone(pid, timeout_s=10 * PARENT_POLL_S + 5.0)


def _slow_request() -> tuple[Hand, tuple[ObjectModel, ...], GraspReading, SolveOptions]:
    from support.bad_requests import explosion

    body = explosion(8, 8, 4, 3, {"deadline_ms": 60_000.0, "faces": "inner", "joint_noise": 0.1})
    req = parse_pose_request(body)
    return req.hand, req.objects, req.reading, req.options


async def test_close_kills_a_worker_still_solving() -> None:
    """A solve of several seconds in flight: close(timeout) returns after about the timeout."""
    import asyncio

    pool = SolverPool(workers=1, margin_s=60.0)
    await pool.start(warm=True)
    (pid,) = pool.worker_pids()
    task = asyncio.ensure_future(pool.solve(*_slow_request()))
    await asyncio.sleep(0.5)  # the worker is busy now
    t0 = time.monotonic()
    await pool.close(timeout_s=0.3)
    elapsed = time.monotonic() - t0
    assert elapsed < 3.0, elapsed
    _wait_gone(pid, timeout_s=2.0)
    with pytest.raises(ServiceUnavailableError):  # the pool broke under the solve
        await task
    # ... and a closed pool stays closed: no fresh workers nobody would stop.
    assert pool.worker_pids() == [] and pool.restarts == 0


async def test_a_worker_past_its_deadline_is_replaced() -> None:
    """A stuck worker: the solve outlives its deadline, the pool is replaced, and the next
    solve runs on the fresh workers.

    The worker is SIGSTOPped before the solve, so it provably cannot answer, whatever the
    machine's load.  (A live worker with a 1 ms deadline stops itself and answers
    ``complete: false`` in a few ms; a loaded event loop can wake to that answer together
    with the expired timer, and ``wait_for`` then returns it instead of timing out.)
    """
    import dataclasses

    from graspose.app.errors import SolverTimeoutError

    pool = SolverPool(workers=1, margin_s=0.0)
    await pool.start(warm=True)
    try:
        (old_pid,) = pool.worker_pids()
        hand, objects, reading, options = _slow_request()
        quick = dataclasses.replace(options, deadline_ms=1.0)
        _stop(old_pid)  # stuck: SIGKILL (the pool's replacement) still ends it
        with pytest.raises(SolverTimeoutError):
            await pool.solve(hand, objects, reading, quick)
        assert pool.restarts == 1
        _wait_gone(old_pid, timeout_s=5.0)
        fine = dataclasses.replace(options, deadline_ms=50.0)
        pool.margin_s = 30.0
        result, _seconds = await pool.solve(hand, objects, reading, fine)
        assert result.complete is False  # cut by its own 50 ms deadline, answered
    finally:
        await pool.close(timeout_s=1.0)
