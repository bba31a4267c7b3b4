"""The command line: solve (JSON and JSON Lines), simulate, render, errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from graspose.cli import main
from graspose.core.model import ObjectModel, Pose
from graspose.core.simulation.scenarios import pose_equivalent

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
REQUEST = EXAMPLES / "requests" / "two_finger_two_link__pentagon.json"
TRUTH = EXAMPLES / "requests" / "two_finger_two_link__pentagon.truth.json"


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    code = main(args)
    out = capsys.readouterr().out
    return code, [line for line in out.splitlines() if line.strip()]


def _truth_found(response: dict, request: dict) -> bool:  # type: ignore[type-arg]
    truth = json.loads(TRUTH.read_text())
    obj = ObjectModel(
        id=request["objects"][0]["id"],
        vertices=tuple(tuple(v) for v in request["objects"][0]["vertices"]),
    )
    pose = Pose(**truth["pose"])
    return any(pose_equivalent(obj, Pose(**c["pose"]), pose, 1e-6) for c in response["candidates"])


def test_solve_one_request(capsys: pytest.CaptureFixture[str]) -> None:
    code, lines = _run(["solve", str(REQUEST)], capsys)
    assert code == 0 and len(lines) == 1
    response = json.loads(lines[0])
    assert set(response) >= {"candidates", "ambiguous", "source", "complete", "stats"}
    assert response["source"] == "solver" and response["complete"] is True
    assert _truth_found(response, json.loads(REQUEST.read_text()))


def test_solve_json_lines_reports_bad_lines_and_keeps_going(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    body = json.loads(REQUEST.read_text())
    bad = dict(body, joint_angles=[[0.1]])
    lines = [json.dumps(body), "{not json", json.dumps(bad), json.dumps(body)]
    path = tmp_path / "batch.jsonl"
    path.write_text("\n".join(lines) + "\n")
    code, out = _run(["solve", str(path)], capsys)
    assert code == 1
    assert len(out) == 4
    parsed = [json.loads(x) for x in out]
    assert "candidates" in parsed[0] and "candidates" in parsed[3]
    assert parsed[1]["error"]["status"] == 400 and parsed[1]["error"]["line"] == 2
    assert parsed[2]["error"]["field"] == "joint_angles" and parsed[2]["error"]["line"] == 3


def test_solve_rejects_nan_literals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = REQUEST.read_text().replace('"joint_noise": 0.0', '"joint_noise": NaN')
    path = tmp_path / "nan.json"
    path.write_text(text)
    code, out = _run(["solve", str(path)], capsys)
    assert code == 1
    assert "non-finite" in json.loads(out[0])["error"]["detail"]


def test_simulate_then_solve_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth = tmp_path / "truth.json"
    code, out = _run(
        [
            "simulate",
            "--hand",
            str(EXAMPLES / "hands" / "two_finger_two_link.json"),
            "--object",
            str(EXAMPLES / "objects" / "pentagon.json"),
            "--pose",
            "0.0",
            "0.041",
            "0.15",
            "--indent",
            "0",
            "--truth",
            str(truth),
        ],
        capsys,
    )
    assert code == 0
    body = json.loads(out[0])
    assert set(body) >= {"hand", "objects", "joint_angles", "torque_flags", "options"}
    request = tmp_path / "req.json"
    request.write_text(json.dumps(body))
    code, out = _run(["solve", str(request)], capsys)
    assert code == 0
    assert json.loads(truth.read_text())["pose"] == {"x": 0.0, "y": 0.041, "theta": 0.15}


def test_simulate_overlapping_start_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    code, out = _run(
        [
            "simulate",
            "--hand",
            str(EXAMPLES / "hands" / "two_finger_two_link.json"),
            "--object",
            str(EXAMPLES / "objects" / "square.json"),
            "--pose",
            "0",
            "0",
            "0",
        ],
        capsys,
    )
    assert code == 1
    assert "overlaps" in json.loads(out[0])["error"]["detail"]


def test_render_writes_svg(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    svg = tmp_path / "g.svg"
    code, _ = _run(["render", str(REQUEST), "--truth", str(TRUTH), "--out", str(svg)], capsys)
    assert code == 0
    assert svg.read_text().lstrip().startswith("<")
    assert "<polygon" in svg.read_text()


def test_console_script_reads_stdin() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "graspose.cli", "solve", "-"],
        input=REQUEST.read_text(),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["complete"] is True


def test_bad_hand_file_exits_2_naming_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    hand = json.loads((EXAMPLES / "hands" / "two_finger_two_link.json").read_text())
    hand["fingers"][0]["links"][0]["length"] = -1
    path = tmp_path / "hand.json"
    path.write_text(json.dumps(hand))
    code = main(
        [
            "simulate",
            "--hand",
            str(path),
            "--object",
            str(EXAMPLES / "objects" / "square.json"),
            "--pose",
            "0",
            "0.05",
            "0",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert json.loads(err)["error"]["field"] == "hand.fingers[0].links[0].length"


def test_serve_refuses_a_password_in_a_flag() -> None:
    """Secrets only from the environment: a password in --redis-url would show in `ps`."""
    for url in (
        "redis://:hunter2-secret@127.0.0.1:1/0",
        "redis://127.0.0.1:1/0?password=hunter2-secret",
    ):
        with pytest.raises(SystemExit, match="GRASPOSE_REDIS_PASSWORD") as info:
            main(["serve", "--redis-url", url])
        assert "hunter2-secret" not in str(info.value)


# ------------------------------------------------------------------ the first hour (issue 15)


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    import graspose

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert graspose.__version__ in out and f"solver {graspose.SOLVER_VERSION}" in out


def test_a_bare_graspose_prints_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: graspose") and "solve" in out and "simulate" in out


def _help(args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit):
        main([*args, "--help"])
    return " ".join(capsys.readouterr().out.split())  # argparse wraps lines


def test_help_gives_units_and_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    simulate = _help(["simulate"], capsys)
    assert "x and y in metres, theta in radians" in simulate
    assert "seed of the added joint noise" in simulate and "indent the JSON" in simulate
    assert "the picture's title" in _help(["render"], capsys)
    build = _help(["memory", "build"], capsys)
    assert "(default: 0.005)" in build and "(default: 256)" in build


def test_the_build_progress_has_an_eta(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.jsonl"
    args = [
        "memory", "build",
        "--hand", str(EXAMPLES / "hands/two_finger_two_link.json"),
        "--object", str(EXAMPLES / "objects/square.json"),
        "--step-xy", "0.02", "--step-theta", "90", "--chunk-size", "8", "--out", str(out),
    ]  # fmt: skip
    assert main(args) == 0
    err = capfd.readouterr().err
    assert "chunk" in err and "<" in err  # tqdm: "done/total [elapsed<remaining, rate]"
