"""The README's 3-D walkthrough works as written: examples/parts.sh, whose commands the README
copies, runs here on a free port and says what the README says it says (issue 14)."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

from support.ports import free_port

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "examples" / "parts.sh"


def _normalised(text: str) -> str:
    return text.replace('"', "").replace("$OUT/", "/tmp/").replace("$PORT", "8080")


def _readme_commands() -> list[str]:
    readme = (ROOT / "README.md").read_text()
    block = readme.split("**3-D parts.**", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    joined = re.sub(r"\\\n\s*", "", block)  # continued lines as one
    return [
        line.split("  #")[0].strip()
        for line in joined.splitlines()
        if line.strip() and not line.strip().startswith("#")
    ]


def test_the_readme_holds_commands_of_the_script() -> None:
    script = re.sub(r"\\\n\s*", "", _normalised(SCRIPT.read_text()))
    commands = _readme_commands()
    assert len(commands) == 3
    for command in commands:
        assert _normalised(command) in script, command


def test_the_walkthrough_runs(tmp_path: Path) -> None:
    env = {**os.environ, "PW_PORT": str(free_port()), "PW_OUT": str(tmp_path)}
    done = subprocess.run(
        ["bash", str(SCRIPT)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=180
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    assert out.count("\nface ") + out.startswith("face ") == 5  # step 2: the wedge's faces
    assert "face=2" in out and "quaternion=" in out  # step 3: the CLI's summary
    truth = json.loads((tmp_path / "wedge.truth.json").read_text())
    answer = json.loads((tmp_path / "answer.json").read_text())  # step 4: by id, over REST
    best = answer["candidates"][0]
    assert best["face"] == truth["face"] == 2
    for got, want in zip(best["pose3d"]["position"], truth["pose3d"]["position"], strict=True):
        assert abs(got - want) < 1e-9
