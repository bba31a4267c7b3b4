"""docker/: the compose file parses into Redis + two replicas with health checks, and the
image's entry command (ENTRYPOINT + CMD, with the image's environment) starts a server that
becomes ready.  No Docker engine runs here, so the image itself is not built."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import yaml

from support.ports import free_ports, wait_http

ROOT = Path(__file__).resolve().parents[2]


def _dockerfile_runtime() -> tuple[list[str], dict[str, str]]:
    """ENTRYPOINT + CMD (exec form) and ENV of the Dockerfile's last stage."""
    lines = (ROOT / "docker" / "Dockerfile").read_text().replace("\\\n", " ").splitlines()
    last = max(i for i, line in enumerate(lines) if line.startswith("FROM "))
    entry: list[str] = []
    cmd: list[str] = []
    env: dict[str, str] = {}
    for line in lines[last:]:
        if line.startswith("ENTRYPOINT "):
            entry = json.loads(line.removeprefix("ENTRYPOINT "))
        elif line.startswith("CMD "):
            cmd = json.loads(line.removeprefix("CMD "))
        elif line.startswith("ENV "):
            for item in line.removeprefix("ENV ").split():
                key, _, value = item.partition("=")
                env[key] = value
    return entry + cmd, env


def test_compose_has_redis_and_two_replicas_with_health_checks() -> None:
    spec = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    services = spec["services"]
    assert {"redis", "graspose-a", "graspose-b"} <= set(services)
    for name in ("graspose-a", "graspose-b"):
        svc = services[name]
        assert svc["environment"]["GRASPOSE_REDIS_URL"].startswith("redis://redis:")
        assert "/readyz" in " ".join(svc["healthcheck"]["test"])
        assert svc["depends_on"]["redis"]["condition"] == "service_healthy"
        assert (ROOT / "docker" / svc["build"]["context"] / svc["build"]["dockerfile"]).exists()
    assert services["graspose-a"]["ports"] != services["graspose-b"]["ports"]


def test_image_entry_command_starts_a_ready_server() -> None:
    argv, env = _dockerfile_runtime()
    assert argv[:2] == ["graspose", "serve"]
    exe = shutil.which("graspose", path=str(Path(sys.executable).parent))
    assert exe is not None
    rest, grpc_port = free_ports(2)
    args = [exe, *argv[1:]]
    args[args.index("--grpc-port") + 1] = str(grpc_port)
    run_env = {**os.environ, **env, "GRASPOSE_PORT": str(rest), "GRASPOSE_HOST": "127.0.0.1"}
    proc = subprocess.Popen(args, env=run_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        said = lambda: proc.stdout.read().decode() if proc.stdout else ""  # noqa: E731
        wait_http(f"http://127.0.0.1:{rest}/readyz", 60.0, proc, said)
        with socket.create_connection(("127.0.0.1", grpc_port), timeout=2):
            pass
    finally:
        proc.terminate()
        proc.wait(timeout=30)
