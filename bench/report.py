"""What the benchmark commands share: percentile and percentage formatting, the source state,
a free port, waiting for a server's ``/readyz``, and the cores a pinned run uses.

The benchmark scripts put ``bench/`` on ``sys.path`` (it is the script's own folder), so they
import this module as ``report``.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from datetime import date
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# the free ports are the suite's helpers (one copy), re-exported for the benchmark scripts
sys.path.insert(0, str(ROOT / "tests"))
from support.ports import free_port as free_port  # type: ignore[import-not-found]  # noqa: E402
from support.ports import free_ports as free_ports  # noqa: E402

#: A pinned run: the server (and its solver worker) on one core, the load generator on the other.
SERVER_CORE, GENERATOR_CORE = 1, 0


def pinned_to(core: int) -> Callable[[], None]:
    """A ``preexec_fn`` that keeps a child process on ``core``."""
    return lambda: os.sched_setaffinity(0, {core})


def wait_ready(
    url: str, server: subprocess.Popen[bytes], timeout_s: float = 60.0, poll_s: float = 0.1
) -> None:
    """Poll ``url + "/readyz"`` every ``poll_s`` until it answers 200; ``RuntimeError`` if
    ``server`` exits first, ``TimeoutError`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(url + "/readyz", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if server.poll() is not None:
            raise RuntimeError(f"the server exited with {server.returncode}")
        time.sleep(poll_s)
    raise TimeoutError(f"{url} not ready after {timeout_s:g} s")


def pct(values: list[float], q: float) -> float | None:
    """The ``q``-th percentile of ``values``, or None when there are none."""
    return float(np.percentile(values, q)) if values else None


def fmt(value: float | None, scale: float = 1.0, spec: str = ".3g") -> str:
    """``value * scale`` in ``spec``, or ``-`` for None."""
    return "-" if value is None else format(value * scale, spec)


def pc(value: float | None) -> str:
    """A share as a percentage with one decimal, or ``-`` for None."""
    return "-" if value is None else f"{100 * value:.1f}%"


def invocation() -> dict[str, str]:
    """How this benchmark was run: its command line and today's date."""
    command = "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])
    return {"command": command, "date": date.today().isoformat()}


def source() -> dict[str, Any]:
    """The commit the figures were measured on, and the paths changed since (bench/ aside)."""

    def git(*args: str) -> str:
        try:
            return subprocess.run(
                ["git", *args], cwd=ROOT, capture_output=True, text=True, check=True, timeout=30
            ).stdout.rstrip("\n")
        except (OSError, subprocess.SubprocessError):
            return ""

    dirty = [line[3:] for line in git("status", "--porcelain").splitlines() if line[:2].strip()]
    return {
        "commit": git("rev-parse", "HEAD") or None,
        "uncommitted_changes": [p for p in dirty if not p.startswith("bench/")],
    }


def finish(out: dict[str, Any], path: Path, started: float) -> None:
    """Record the end load and the wall time in ``out`` and write it to ``path`` as JSON.

    ``started`` is the :func:`time.perf_counter` value at the start of the run.
    """
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    out.setdefault("machine", {})["loadavg_end"] = (
        None if load is None else [round(x, 2) for x in load]
    )
    out["wall_s"] = time.perf_counter() - started
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")


def machine(note: str, **versions: str | None) -> dict[str, Any]:
    """The machine a run is on, its load at the start, package ``versions`` and a ``note``."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor() or None,
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        **versions,
        "loadavg_start": None if load is None else [round(x, 2) for x in load],
        "note": note,
    }


def mujoco_version() -> str | None:
    """MuJoCo's version, or None without the physics extra."""
    try:
        import mujoco
    except ImportError:
        return None
    return str(mujoco.__version__)
