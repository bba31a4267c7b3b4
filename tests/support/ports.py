"""Free loopback ports and waiting for a server the test started (one copy for every test)."""

from __future__ import annotations

import contextlib
import socket
import subprocess
import time
from collections.abc import Callable

import httpx


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now (the OS picks it)."""
    return free_ports(1)[0]


def free_ports(n: int) -> list[int]:
    """``n`` distinct TCP ports free on 127.0.0.1 right now.

    All ``n`` sockets stay bound until every port is picked: two calls of :func:`free_port`
    in a row can get the same port back, since the first socket is closed by then (a CI run
    started REST and gRPC on one port that way).
    """
    with contextlib.ExitStack() as stack:
        ports = []
        for _ in range(n):
            s = stack.enter_context(socket.socket())
            s.bind(("127.0.0.1", 0))
            ports.append(int(s.getsockname()[1]))
        return ports


def wait_http(
    url: str,
    timeout_s: float = 30.0,
    proc: subprocess.Popen[bytes] | subprocess.Popen[str] | None = None,
    why_exited: Callable[[], str] | None = None,
) -> None:
    """Poll ``url`` until it answers 200; fail at once if ``proc`` exits first.

    ``why_exited`` says what the process printed (its log), for the failure message.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            said = why_exited() if why_exited is not None else ""
            raise AssertionError(f"the server exited with {proc.returncode} before {url}:\n{said}")
        try:
            if httpx.get(url, timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise AssertionError(f"{url} did not answer 200 within {timeout_s} s")
