"""Start a real three-master Redis Cluster on loopback in a temporary folder (tests, benches).

::

    with RedisClusterServers() as cluster:      # three masters, no replicas
        cluster.url                             # redis://127.0.0.1:P1 (a seed node)
        cluster.stop_node(1)                    # SIGKILL, like a crash
        cluster.start_node(1)                   # same port and folder: nodes.conf rejoins it

The nodes run with ``cluster-require-full-coverage no``, so the surviving masters keep
serving their slots while one master is down (there are no replicas to fail over to).
"""

from __future__ import annotations

import random
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from types import TracebackType


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def cluster_ports(n: int, low: int = 20000, high: int = 45000) -> list[int]:
    """``n`` ports P with P and its cluster bus port P + 10000 free (random, below 55535)."""
    rng = random.Random()
    out: list[int] = []
    for _ in range(10_000):
        p = rng.randrange(low, high)
        if p in out or p + 10000 in out or p - 10000 in out:
            continue
        if _port_free(p) and _port_free(p + 10000):
            out.append(p)
            if len(out) == n:
                return out
    raise RuntimeError("no free cluster ports")


def resp(port: int, *args: str, password: str | None = None, timeout_s: float = 1.0) -> bytes:
    """One raw RESP command to ``127.0.0.1:port`` (after ``AUTH`` when ``password``)."""
    payload = b""
    cmds = [("AUTH", password), args] if password is not None else [args]
    for cmd in cmds:
        payload += f"*{len(cmd)}\r\n".encode()
        for a in cmd:
            b = str(a).encode()
            payload += b"$" + str(len(b)).encode() + b"\r\n" + b + b"\r\n"
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as s:
        s.sendall(payload)
        data = b""
        deadline = time.monotonic() + timeout_s
        # AUTH's +OK first, then the command's reply: read until both are in.
        while time.monotonic() < deadline:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
            if password is None or data.count(b"\r\n") >= 2:
                break
        if password is not None and data.startswith(b"+OK\r\n"):
            data = data[5:]
        return data


class RedisClusterServers:
    """``n`` cluster-enabled ``redis-server`` processes joined by ``redis-cli --cluster create``."""

    def __init__(
        self, n: int = 3, *, password: str | None = None, node_timeout_ms: int = 1000
    ) -> None:
        self.ports = cluster_ports(n)
        self.password = password
        self.node_timeout_ms = node_timeout_ms
        self.root = Path(tempfile.mkdtemp(prefix="graspose-cluster-"))
        self.procs: list[subprocess.Popen[bytes] | None] = [None] * n

    @property
    def url(self) -> str:
        """A seed node's URL (no credentials: give the password separately)."""
        return f"redis://127.0.0.1:{self.ports[0]}"

    def node_dir(self, i: int) -> Path:
        d = self.root / f"node{i}"
        d.mkdir(exist_ok=True)
        return d

    def command(self, i: int, *args: str) -> bytes:
        return resp(self.ports[i], *args, password=self.password)

    # ------------------------------------------------------------------ processes

    def start_node(self, i: int, timeout_s: float = 10.0) -> None:
        exe = shutil.which("redis-server")
        if exe is None:
            raise RuntimeError("redis-server is not installed")
        d = self.node_dir(i)
        cmd = [exe, "--port", str(self.ports[i]), "--bind", "127.0.0.1",
               "--cluster-enabled", "yes", "--cluster-config-file", "nodes.conf",
               "--cluster-node-timeout", str(self.node_timeout_ms),
               "--cluster-require-full-coverage", "no",
               "--save", "", "--appendonly", "no", "--dir", str(d),
               "--protected-mode", "no", "--daemonize", "no", "--loglevel", "warning",
               "--logfile", str(d / "redis.log")]  # fmt: skip
        if self.password is not None:
            cmd += ["--requirepass", self.password, "--masterauth", self.password]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=d)
        self.procs[i] = proc
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                raise RuntimeError(f"redis-server (cluster node {i}) exited with {proc.returncode}")
            try:
                if self.command(i, "PING").startswith(b"+PONG"):
                    return
            except OSError:
                pass
            time.sleep(0.02)
        raise RuntimeError(f"cluster node {i} did not answer on port {self.ports[i]}")

    def stop_node(self, i: int) -> None:
        """Kill node ``i`` (SIGKILL: like a crash) and wait for it."""
        proc = self.procs[i]
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        self.procs[i] = None

    def running(self, i: int) -> bool:
        proc = self.procs[i]
        return proc is not None and proc.poll() is None

    def start(self, timeout_s: float = 30.0) -> RedisClusterServers:
        try:
            for i in range(len(self.ports)):
                self.start_node(i)
            cli = shutil.which("redis-cli")
            if cli is None:
                raise RuntimeError("redis-cli is not installed")
            cmd = [cli, "--cluster", "create", *(f"127.0.0.1:{p}" for p in self.ports),
                   "--cluster-replicas", "0", "--cluster-yes"]  # fmt: skip
            if self.password is not None:
                cmd[1:1] = ["--no-auth-warning", "-a", self.password]
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
            if out.returncode != 0:
                raise RuntimeError(f"redis-cli --cluster create failed: {out.stdout}{out.stderr}")
            self.wait_ok(timeout_s)
        except BaseException:
            self.close()
            raise
        return self

    def cluster_ok(self, i: int) -> bool:
        try:
            return b"cluster_state:ok" in self.command(i, "CLUSTER", "INFO")
        except OSError:
            return False

    def wait_ok(self, timeout_s: float = 30.0) -> None:
        """Wait until every running node reports ``cluster_state:ok`` and knows every slot."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            live = [i for i in range(len(self.ports)) if self.running(i)]
            if all(self.cluster_ok(i) for i in live):
                return
            time.sleep(0.05)
        raise RuntimeError("the cluster did not reach cluster_state:ok")

    def node_of_slot(self, slot: int) -> int:
        """Index of the master that owns ``slot`` (from a running node's ``CLUSTER NODES``)."""
        i = next(i for i in range(len(self.ports)) if self.running(i))
        for line in self.command(i, "CLUSTER", "NODES").decode().splitlines():
            parts = line.split()
            if len(parts) < 9 or "master" not in parts[2]:
                continue
            port = int(parts[1].split("@")[0].rsplit(":", 1)[1])
            for rng in parts[8:]:
                if rng.startswith("["):
                    continue  # a slot being migrated
                lo, _, hi = rng.partition("-")
                if int(lo) <= slot <= int(hi or lo):
                    return self.ports.index(port)
        raise RuntimeError(f"no master owns slot {slot}")

    def close(self) -> None:
        for i in range(len(self.ports)):
            self.stop_node(i)
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> RedisClusterServers:
        return self.start()

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
