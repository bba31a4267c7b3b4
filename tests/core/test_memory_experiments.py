"""The memory commands and the chapter-4 experiments on a small grid (CI smoke + invariants)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from graspose.memory_cli import main
from memory_store.object_space_file import read_memory_file

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    out = tmp_path_factory.mktemp("memx")
    assert main(["experiments", "memory", "--quick", "--out", str(out)]) == 0
    return out, json.loads((out / "memory_experiments.json").read_text())


def test_writes_tables_and_plots(results: tuple[Path, dict[str, object]]) -> None:
    out, _ = results
    for name in (
        "memory_experiments.md",
        "fig4_21_links.png",
        "fig4_22_bucket.png",
        "fig4_23_sensing.png",
        "fig4_8_interpolation.png",
        "on_demand_growth.png",
    ):
        assert (out / name).stat().st_size > 500, name
    assert "fig. 4.21" in (out / "memory_experiments.md").read_text()


def test_ambiguity_invariants(results: tuple[Path, dict[str, object]]) -> None:
    _, res = results
    f21 = res["fig4_21"]
    assert isinstance(f21, dict)
    for n in ("2", "3", "4", "5"):
        for key in ("share", "share_flags"):
            share = f21[key][n]
            assert all(0.0 <= s <= 100.0 for s in share)
            assert share == sorted(share)  # a looser threshold admits more
        # flags refine the angle buckets: never more ambiguous
        assert all(
            b >= a - 1e-9 for a, b in zip(f21["share"][n], f21["share_flags"][n], strict=True)
        )
    f22 = res["fig4_22"]
    assert isinstance(f22, dict)
    scales = f22["scales"]
    for n, share in f22["share_unique"].items():
        s = {w: x - 0.2 * i for i, (w, x) in enumerate(zip(scales, share, strict=True))}
        # nested bucket widths (each a multiple of the finer): unique share cannot rise
        # (slack of 0.2 points per step for float rounding at bucket edges)
        assert s[0.005] >= s[0.01] >= s[0.02]
        assert s[0.01] >= s[0.05] >= s[0.1], n
    hands = res["fig4_23"]["hands"]  # type: ignore[index]
    for variants in hands.values():
        u = [
            variants[k]["unique"] for k in ("angles", "angles+flags", "angles+flags+link contacts")
        ]
        assert u[0] <= u[1] + 1e-9 <= u[2] + 2e-9
    for hand_name, variants in hands.items():
        n = hand_name.split()[0]
        for v in variants.values():  # every entry is counted once
            assert sum(v["histogram"].values()) == res["fig4_21"]["entries"][n]  # type: ignore[index]


def test_memory_modes_agree_and_verify(results: tuple[Path, dict[str, object]]) -> None:
    _, res = results
    modes = res["agreement"]["modes"]  # type: ignore[index]
    for name, c in modes.items():
        assert c["unverified"] == 0, name
    assert modes["on_demand"]["missed_found_by_search"] == 0
    interp = res["interpolation"]
    assert interp["fitted"] > 0 and interp["refused"] > 0  # type: ignore[index]
    stream = res["on_demand_regrasp"]
    assert stream[-1]["hit_rate"] > stream[0]["hit_rate"]  # type: ignore[index]


def test_build_resume_and_query_commands(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "mem.jsonl"
    args = [
        "memory", "build",
        "--hand", str(ROOT / "examples/hands/two_finger_two_link.json"),
        "--object", str(ROOT / "examples/objects/square.json"),
        "--step-xy", "0.02", "--step-theta", "45", "--chunk-size", "16", "--out", str(out),
    ]  # fmt: skip
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["entries"] > 0 and summary["bytes"] == out.stat().st_size
    assert main(args) == 2  # exists: refuses without --resume
    capsys.readouterr()
    assert main([*args, "--resume"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["entries"] == summary["entries"]

    mem = read_memory_file(out)
    e = next(x for x in mem.entries if x.triple is not None)
    body = {
        "hand": json.loads((ROOT / "examples/hands/two_finger_two_link.json").read_text()),
        "objects": [json.loads((ROOT / "examples/objects/square.json").read_text())],
        "joint_angles": [list(r) for r in e.joint_angles],
        "torque_flags": [list(r) for r in e.torque_flags],
        "options": {"mode": "precomputed"},
    }
    req = tmp_path / "req.json"
    req.write_text(json.dumps(body))
    assert main(["memory", "query", str(req), "--memory", str(out)]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["source"] == "precomputed" and answer["candidates"]
    got = answer["candidates"][0]["pose"]
    assert abs(got["x"] - e.pose.x) < 1e-7 and abs(got["y"] - e.pose.y) < 1e-7
