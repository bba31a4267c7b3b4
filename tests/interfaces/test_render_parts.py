"""Pictures of 3-D parts' grasps: each candidate on its own stable face's slice, and ``--3d``.

A wedge resting on stable face 1 is grasped by the two-finger hand; its answer holds
candidates on two faces (1 and 2: their slices are mirror triangles), so a candidate drawn
on any slice but its own face's shows up as a wrong polygon.
"""

from __future__ import annotations

import base64
import json
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from graspose.cli import main, solve_request
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import ObjectModel, section_id
from graspose.core.simulation.grasp import simulate_grasp
from graspose.wire_json import parse_pose_request, parse_simulate_request
from support.service_fixtures import rest_in_process

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
SVG_NS = "{http://www.w3.org/2000/svg}"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PLANAR_REQUEST = EXAMPLES / "requests" / "two_finger_two_link__pentagon.json"
#: The wedge's true rest: stable face 1, at this planar pose of its slice.
FACE = 1
POSE = {"x": 0.0, "y": 0.035, "theta": 0.1}


def _hand() -> dict[str, Any]:
    hand: dict[str, Any] = json.loads((EXAMPLES / "hands" / "two_finger_two_link.json").read_text())
    return hand


def _wedge() -> dict[str, Any]:
    data = base64.b64encode((EXAMPLES / "meshes" / "wedge.stl").read_bytes()).decode("ascii")
    return {"id": "wedge", "mesh": {"format": "stl", "data": data}}


@pytest.fixture(scope="module")
def wedge_grasp() -> tuple[dict[str, Any], dict[str, Any]]:
    """A pose request for the wedge grasped on face 1, and its answer."""
    sim = parse_simulate_request({"hand": _hand(), "object": _wedge(), "pose": POSE, "face": FACE})
    grasp = simulate_grasp(sim.hand, sim.obj, sim.pose)
    body = {
        "hand": _hand(),
        "objects": [_wedge()],
        "joint_angles": [list(r) for r in grasp.joint_angles],
        "torque_flags": [list(r) for r in grasp.torque_flags],
    }
    return body, solve_request(body)


@pytest.fixture
def files(tmp_path: Path, wedge_grasp: tuple[dict[str, Any], dict[str, Any]]) -> dict[str, Path]:
    body, answer = wedge_grasp
    out = {"request": tmp_path / "wedge.json", "response": tmp_path / "answer.json"}
    out["request"].write_text(json.dumps(body))
    out["response"].write_text(json.dumps(answer))
    out["truth"] = tmp_path / "truth.json"
    out["truth"].write_text(json.dumps({"object_id": "wedge", "face": FACE, "pose": POSE}))
    return out


def _slices(body: dict[str, Any]) -> dict[str, ObjectModel]:
    return {o.id: o for o in parse_pose_request(body).objects}


def _svg_mm(obj: ObjectModel, pose: dict[str, float]) -> np.ndarray[Any, Any]:
    """The polygon the SVG should hold for ``obj`` at ``pose``: mm, y negated."""
    at = np.array([pose["x"], pose["y"], pose["theta"]])
    out: np.ndarray[Any, Any] = world_from_object(obj.vertex_array, at) * 1000.0 * [1.0, -1.0]
    return out


def _points(el: ET.Element) -> np.ndarray[Any, Any]:
    return np.array([[float(v) for v in p.split(",")] for p in (el.get("points") or "").split()])


def _classes(el: ET.Element) -> set[str]:
    return set((el.get("class") or "").split())


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == PNG_MAGIC
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def _pixels_near(path: Path, colour: str, tol: float = 0.08) -> int:
    """How many pixels of the PNG are within ``tol`` (per channel, 0-1) of ``colour``."""
    from matplotlib.colors import to_rgb
    from matplotlib.image import imread

    rgb = imread(str(path))[..., :3]
    return int(np.sum(np.all(np.abs(rgb - np.array(to_rgb(colour))) < tol, axis=-1)))


def test_the_wedge_answer_lies_on_two_faces(
    wedge_grasp: tuple[dict[str, Any], dict[str, Any]],
) -> None:
    """The premise of the tests below: candidates on more than one face, all on the wedge."""
    _, answer = wedge_grasp
    cands = answer["candidates"]
    assert {c["object_id"] for c in cands} == {"wedge"}
    assert len({c["face"] for c in cands}) >= 2


def test_svg_draws_each_candidate_on_its_own_faces_slice(
    files: dict[str, Path],
    wedge_grasp: tuple[dict[str, Any], dict[str, Any]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    body, answer = wedge_grasp
    svg = files["request"].with_suffix(".svg")
    args = ["render", str(files["request"]), "--response", str(files["response"])]
    code = main([*args, "--truth", str(files["truth"]), "--out", str(svg)])
    assert code == 0, capsys.readouterr().err
    root = ET.fromstring(svg.read_bytes())
    polys = list(root.iter(f"{SVG_NS}polygon"))
    drawn = {int(p.get("data-index", "-1")): p for p in polys if "candidate" in _classes(p)}
    cands = answer["candidates"]
    assert sorted(drawn) == list(range(len(cands)))  # none dropped
    slices = _slices(body)
    for i, c in enumerate(cands):
        own = slices[section_id("wedge", c["face"])]
        np.testing.assert_allclose(_points(drawn[i]), _svg_mm(own, c["pose"]), atol=2e-3)
        for other in slices.values():  # and no other face's slice would pass for it
            if other is not own and len(other.vertices) == len(own.vertices):
                assert not np.allclose(_points(drawn[i]), _svg_mm(other, c["pose"]), atol=0.1)
    # the true pose on its face's slice
    truth = next(p for p in polys if "truth" in _classes(p))
    np.testing.assert_allclose(
        _points(truth), _svg_mm(slices[section_id("wedge", FACE)], POSE), atol=2e-3
    )
    # labels: the face in the picture and in the legend, and the faces in the title
    texts: dict[str, list[str]] = {}
    for t in root.iter(f"{SVG_NS}text"):
        texts.setdefault(t.get("class") or "", []).append(t.text or "")
    assert texts["label"] == [f"#{i} f{c['face']}" for i, c in enumerate(cands)]
    for i, c in enumerate(cands):
        assert f"#{i}  face {c['face']}  p = {c['score']:.2f}" in texts["legend"]
    assert f"true pose, face {FACE}" in texts["legend"]
    faces = len({c["face"] for c in cands})
    (title,) = texts["title"]
    assert title.startswith(f"wedge: {len(cands)} candidate(s) on {faces} stable face(s)")


def test_png_gives_each_face_a_panel(
    files: dict[str, Path],
    wedge_grasp: tuple[dict[str, Any], dict[str, Any]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    _, answer = wedge_grasp
    faces = len({c["face"] for c in answer["candidates"]})
    png = files["request"].with_suffix(".png")
    args = ["render", str(files["request"]), "--response", str(files["response"])]
    assert main([*args, "--out", str(png.with_suffix(".svg")), "--png", str(png)]) == 0
    width, height = _png_size(png.read_bytes())
    assert width == faces * 420  # render_answer_png: one 420-px panel a face, side by side
    assert 0 < height < width


def test_3d_png_shows_the_part_and_the_truth(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["render", str(files["request"]), "--response", str(files["response"])]
    args += ["--out", str(files["request"].with_suffix(".svg"))]
    plain = files["request"].with_name("part.png")
    with_truth = files["request"].with_name("part_truth.png")
    second = files["request"].with_name("part_1.png")
    assert main([*args, "--3d", str(plain)]) == 0, capsys.readouterr().err
    assert main([*args, "--truth", str(files["truth"]), "--3d", str(with_truth)]) == 0
    assert main([*args, "--3d", str(second), "--candidate", "1"]) == 0
    assert "wrote" in capsys.readouterr().err
    for path in (plain, with_truth, second):
        assert _png_size(path.read_bytes()) == (720, 576)
    # the part is drawn (shaded in the candidates' blue), the truth only when given (orange)
    assert _pixels_near(plain, "#6d93d3", 0.15) > 2000
    assert _pixels_near(plain, "#e07000") < 20
    assert _pixels_near(with_truth, "#e07000") > 300
    assert plain.read_bytes() != second.read_bytes()  # another candidate, another picture


def test_3d_refuses_a_planar_request_and_a_bad_candidate(
    tmp_path: Path, files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    svg, png = tmp_path / "p.svg", tmp_path / "p.png"
    code = main(["render", str(PLANAR_REQUEST), "--out", str(svg), "--3d", str(png)])
    assert code == 1
    error = json.loads(capsys.readouterr().err)["error"]
    assert error["field"] == "--3d" and "--3d" in error["detail"]
    assert not png.exists() and not svg.exists()  # refused before anything is drawn
    args = ["render", str(files["request"]), "--response", str(files["response"])]
    code = main([*args, "--out", str(svg), "--3d", str(png), "--candidate", "99"])
    assert code == 1
    assert json.loads(capsys.readouterr().err)["error"]["field"] == "--candidate"
    assert not png.exists()


@pytest.mark.anyio
async def test_service_render_draws_each_face_candidate(
    wedge_grasp: tuple[dict[str, Any], dict[str, Any]],
) -> None:
    """``POST /v1/poses:render`` (``PoseService.render``): no 3-D candidate dropped."""
    body, answer = wedge_grasp
    async with rest_in_process() as (_app, client):
        r = await client.post("/v1/poses:render", json=body)
    if r.status_code == 501:
        pytest.skip("renderer not available")
    assert r.status_code == 200, r.text
    root = ET.fromstring(r.content)
    drawn = [p for p in root.iter(f"{SVG_NS}polygon") if "candidate" in _classes(p)]
    assert len(drawn) == len(answer["candidates"]) > 0
    slices = _slices(body)
    for p in drawn:
        c = answer["candidates"][int(p.get("data-index", "-1"))]
        own = slices[section_id("wedge", c["face"])]
        np.testing.assert_allclose(_points(p), _svg_mm(own, c["pose"]), atol=2e-3)
    legend = [t.text or "" for t in root.iter(f"{SVG_NS}text") if "legend" in _classes(t)]
    assert any(f"face {c['face']}" in text for text in legend for c in answer["candidates"])
