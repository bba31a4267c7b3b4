"""``graspose experiments solver``: the paper's simulations 1-8 as cases (issue 16, item 1)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from graspose_bench import paper_solver as ps

from graspose.cli import main
from support.thesis import THESIS


def test_the_full_tree_is_the_papers() -> None:
    # tables 3.1, 3.2, 3.5, 3.6, 3.7: sum over levels of (segments + 1)^k
    for case in ps.CASES:
        segments = np.array([[[0.0, 0.0], [1.0, 0.0]]] * case.paper.segments)
        vertices = np.array([[0.0, 0.0]] * case.paper.vertices)
        full = sum((case.paper.segments + 1) ** k for k in range(case.paper.vertices + 1))
        assert full == case.paper.full_tree_paths
        if case.paper.vertices <= 6:  # nothing to prune (every vertex on one point)
            counts = ps.paper_tree(segments, vertices)
            assert counts.full_tree_paths == full
            assert counts.expanded_nodes == counts.expanded_paths == full


def test_the_vertex_pair_test_prunes() -> None:
    """Two short segments 10 apart: two vertices 1 apart fit on one segment of length 2, not
    across; so no path holds two assignments on different segments."""
    segments = np.array([[[0.0, 0.0], [2.0, 0.0]], [[0.0, 10.0], [2.0, 10.0]]])
    vertices = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])
    counts = ps.paper_tree(segments, vertices)
    assert not counts.capped
    # unpruned: 1 + 3 + 9 + 27 nodes pass; pruned, far fewer, and no placement path
    assert counts.expanded_paths < 1 + 3 + 9 + 27
    assert counts.placement_paths == 0
    ok = ps.pair_table(segments, vertices)
    assert ok[0, 1, 0, 0] and not ok[0, 1, 0, 1] and not ok[0, 2, 0, 0]


def test_three_segment_answers_are_families_until_the_palm_is_told() -> None:
    """The measured explanation of the verified-pose gap: without ``palm_contact`` a
    three-segment grasp answers families (the part lifted off the palm between the links is
    consistent); told that the part rests on the palm (the paper's equilibrium assumption),
    every answer is an isolated pose, fewer are verified, and the truth is kept."""
    rng = np.random.default_rng(11)
    result = ps.run_case(rng, ps.CASES[0], 4)
    assert result["grasps"] == 4
    for row in result["rows"]:
        told = row["on_palm_told"]
        assert row["families"] >= 1 and row["isolated"] == 0 and not row["determinate"]
        assert told["families"] == 0 and told["isolated"] >= 1
        assert told["verified_poses"] <= row["verified_poses"]
        assert row["recall"] and told["recall"]


def test_the_quick_run_writes_the_papers_rows(tmp_path: Path) -> None:
    assert main(["experiments", "solver", "--quick", "--out", str(tmp_path)]) == 0
    md = (tmp_path / "paper_solver.md").read_text()
    assert (tmp_path / "paper_solver.json").exists()
    for case in ps.CASES:
        assert f"{case.name} (table {case.table})" in md
        assert f"{case.paper.expanded_nodes:,}" in md
    assert "84,844" in md and "137,871" in md  # tables 3.7 and 3.8, each its own


FIELDS = {
    "vertices": "vertices",
    "finger segments": "segments",
    "expanded nodes": "expanded_nodes",
    "expanded paths": "expanded_paths",
    "placement paths": "placement_paths",
    "full tree paths": "full_tree_paths",
    "generated poses": "generated_poses",
    "verified poses": "verified_poses",
}


def test_the_quoted_tables_are_the_thesis_text() -> None:
    """Tables 3.1-3.8 as the thesis text prints them (each row a name, a tab, a number; table
    3.5's verified count is missing from the text) and the Utah-MIT trials' counts."""
    if not THESIS.is_file():
        pytest.skip("the thesis text is not on this machine")
    text = THESIS.read_text(encoding="utf-8")
    tables: dict[str, dict[str, int]] = {}
    row: dict[str, int] = {}
    for line in text.splitlines():
        name, _, value = line.partition("\t")
        if name in FIELDS and value.replace(",", "").strip().isdigit():
            row[FIELDS[name]] = int(value.replace(",", ""))
        elif line.startswith("Table 3.") and ": Simulation" in line:
            tables.setdefault(line.split(":")[0].removeprefix("Table "), row)
            row = {}
    for case in ps.CASES:
        quoted = {k: v for k, v in dataclasses.asdict(case.paper).items() if v is not None}
        assert tables[case.table] == quoted, case.table
    assert "a total of 17 possible placements" in text
    assert "the verifier accepted two poses that were not correct" in text
    # trial 2: three verified (the truth and two symmetric poses), "Six ... additional poses"
    # rejected: 9 generated
    assert "Six" in text and "additional poses were also found" in text
