"""docs/quickstart.md works as written: examples/quickstart.sh, whose steps the page copies,
runs here on free ports and says what the page says it says (issue 15)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from support.ports import free_ports

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "examples" / "quickstart.sh"
PAGE = ROOT / "docs" / "quickstart.md"


def _steps() -> list[str]:
    return [
        b.partition("\n")[2].strip()
        for b in re.split(r"^# --- ", SCRIPT.read_text(), flags=re.M)[1:]
    ]


def test_the_page_holds_every_step_of_the_script() -> None:
    page = PAGE.read_text()
    steps = _steps()
    assert len(steps) == 6
    for step in steps:
        assert step in page, step[:60]


@pytest.mark.skipif(shutil.which("redis-server") is None, reason="redis-server is not installed")
def test_the_quickstart_runs(tmp_path: Path) -> None:
    rest, grpc_port, redis_port = free_ports(3)
    env = {
        **os.environ,
        "QS_PORT": str(rest),
        "QS_GRPC_PORT": str(grpc_port),
        "QS_REDIS_PORT": str(redis_port),
        "QS_OUT": str(tmp_path),
    }
    done = subprocess.run(
        ["bash", str(SCRIPT)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=180
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    assert '"id":"cell-hand"' in out and '"id":"pentagon"' in out  # step 2
    assert "candidate(s)" in out and "same over gRPC: True" in out  # step 4
    assert out.rstrip().endswith("source: solver\nsource: memory")  # step 6
    for name in ("answer.json", "grasp.svg", "grasp.png", "truth.json"):
        assert (tmp_path / name).stat().st_size > 0, name
