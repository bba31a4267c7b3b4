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
    assert res["variants"] == ["all", "equilibrium"]  # the default run: both, side by side
    for v in ("all", "equilibrium"):
        f21 = res["fig4_21"][v]  # type: ignore[index]
        for n in ("2", "3", "4", "5"):
            for key in ("share", "share_flags", "share_entries"):
                share = f21[key][n]
                assert all(0.0 <= s <= 100.0 for s in share)
                assert share == sorted(share)  # a looser threshold admits more
            # flags refine the angle buckets: never more ambiguous
            assert all(
                b >= a - 1e-9 for a, b in zip(f21["share"][n], f21["share_flags"][n], strict=True)
            )
            # counting entries, a bucket holds at least as many as it holds families
            assert all(
                e <= a + 1e-9 for a, e in zip(f21["share"][n], f21["share_entries"][n], strict=True)
            )
            assert f21["share_by_scale"][str(f21["scale"])][n] == f21["share"][n]
        f22 = res["fig4_22"][v]  # type: ignore[index]
        scales = f22["scales"]
        for n, share in f22["share_unique"].items():
            s = {w: x - 0.2 * i for i, (w, x) in enumerate(zip(scales, share, strict=True))}
            # nested bucket widths (each a multiple of the finer): unique share cannot rise
            # (slack of 0.2 points per step for float rounding at bucket edges)
            assert s[0.005] >= s[0.01] >= s[0.02]
            assert s[0.01] >= s[0.05] >= s[0.1], n
        f23 = res["fig4_23"][v]  # type: ignore[index]
        for hand_name, keys in f23["hands"].items():
            n = hand_name.split()[0]
            u = [
                keys[k]["unique"] for k in ("angles", "angles+flags", "angles+flags+link contacts")
            ]
            assert u[0] <= u[1] + 1e-9 <= u[2] + 2e-9
            for k in keys.values():  # every entry is counted once
                assert sum(k["histogram"].values()) == f21["entries"][n]
            # sensing can only make unique the entries of buckets it is not blind to
            blind = f23["blind"][hand_name]
            assert 0 <= blind["blind_buckets"] <= blind["ambiguous_buckets"]
            splittable = blind["ambiguous_entries"] - blind["blind_entries"]
            assert u[2] - u[1] <= 100.0 * splittable / f21["entries"][n] + 1e-9
    census = res["equilibrium_filter"]  # type: ignore[index]
    for n in ("2", "3", "4", "5"):
        c = census[n]
        assert res["fig4_21"]["equilibrium"]["entries"][n] == c["kept"]  # type: ignore[index]
        assert res["fig4_21"]["all"]["entries"][n] == c["entries"]  # type: ignore[index]
        assert 0 < c["kept"] <= c["entries"] - c["under_3_contacts"]
        assert c["one_contact"] > 0  # the unfiltered memory holds grasps that fix nothing


def test_equilibrium_filter_keeps_only_determinate_grasps(
    results: tuple[Path, dict[str, object]],
) -> None:
    """The filter against an independent check, on the quick run's two-link memory."""
    from graspose_bench.memory_experiments import (
        PENTAGON,
        ExperimentConfig,
        equilibrium_entries,
        links_hand,
    )

    from graspose.core.memory.grid import GridEntry, workspace_grid
    from graspose.core.memory.precomputed import build_object_space_memory
    from graspose.core.simulation.grasp import SimulatedGrasp
    from graspose.core.simulation.scenarios import conditioning, contact_jacobian

    _, res = results
    cfg = ExperimentConfig.quick()
    hand = links_hand(2)
    grid = workspace_grid(hand, cfg.step_xy, cfg.step_theta)
    mem = build_object_space_memory(
        hand, [PENTAGON], grid, scales=(cfg.ambiguity_scale,), find_triples=False
    )
    kept, census = equilibrium_entries(hand, [PENTAGON], mem.entries)
    assert census == res["equilibrium_filter"]["2"]  # type: ignore[index]

    def determinate(e: GridEntry) -> bool:
        g = SimulatedGrasp(
            e.joint_angles, e.torque_flags, e.contacts, e.link_contacts, e.palm_contact
        )
        jac = contact_jacobian(hand, g, PENTAGON, e.pose)
        return len(set(e.contacts)) >= 3 and conditioning(jac) > 1e-6

    def all_fingers(e: GridEntry) -> bool:
        return all(any(row) for row in e.link_contacts)

    kept_ids = {e.index for e in kept}
    expected = {e.index for e in mem.entries if determinate(e) and all_fingers(e)}
    assert kept_ids == expected
    dropped = [e for e in mem.entries if e.index not in kept_ids]
    assert len(dropped) > len(kept) > 0  # the filter removes most of the memory here
    assert any(len(e.contacts) == 1 for e in dropped)
    assert any(not all_fingers(e) for e in dropped)


def test_markdown_puts_the_paper_next_to_both_variants(
    results: tuple[Path, dict[str, object]],
) -> None:
    out, res = results
    text = (out / "memory_experiments.md").read_text()
    assert "fig. 4.21" in text and "| paper (text) | all entries | equilibrium only |" in text
    f21 = res["fig4_21"]  # type: ignore[index]
    for label, n, i, paper in (
        ("2 links, unique (<= 1)", "2", 0, "68 %"),
        ("3 links, unique (<= 1)", "3", 0, "84 %"),
        ("4 links, <= 3 per bucket", "4", 2, "94 %"),
    ):
        row = next(line for line in text.splitlines() if line.startswith(f"| 4.21 | {label} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[2] == paper
        for cell, v in zip(cells[3:], ("all", "equilibrium"), strict=True):
            assert cell.startswith(f"{f21[v]['share'][n][i]:.1f} %"), (label, v)
    for fig in ("4.22", "4.23"):
        assert any(line.startswith(f"| {fig} |") for line in text.splitlines()), fig
    assert "sensing cannot split" in text and "## The equilibrium filter" in text


def test_paper_assumptions_flag(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """``--paper-assumptions`` runs the figures over the equilibrium entries only."""
    import graspose_bench.memory_experiments as mx

    seen = []

    def fake_run(cfg: mx.ExperimentConfig, out: Path, log: object = None) -> dict[str, object]:
        seen.append(cfg)
        return {}

    monkeypatch.setattr(mx, "run", fake_run)
    monkeypatch.setattr(mx, "markdown", lambda res: "")
    assert (
        main(["experiments", "memory", "--quick", "--paper-assumptions", "--out", str(tmp_path)])
        == 0
    )
    assert main(["experiments", "memory", "--quick", "--out", str(tmp_path)]) == 0
    assert [c.equilibrium_only for c in seen] == [True, False]
    assert [c.variants for c in seen] == [("equilibrium",), ("all", "equilibrium")]


def test_markdown_of_one_variant(results: tuple[Path, dict[str, object]]) -> None:
    """The tables of an equilibrium-only run name only that variant."""
    import copy

    from graspose_bench.memory_experiments import markdown

    _, res = results
    only = copy.deepcopy(res)
    only["variants"] = ["equilibrium"]
    for name in ("fig4_21", "fig4_22", "fig4_23"):
        only[name] = {"equilibrium": only[name]["equilibrium"]}  # type: ignore[index]
    text = markdown(only)
    assert "| paper (text) | equilibrium only |" in text
    assert "## All entries" not in text and "## Equilibrium only" in text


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
