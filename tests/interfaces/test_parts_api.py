"""3-D parts through every interface: REST (JSON and raw uploads), gRPC, the client, the CLI.

The example meshes (``examples/meshes``) are registered and solved; bad meshes must give a
4xx / INVALID_ARGUMENT naming the field, never a 5xx.
"""

from __future__ import annotations

import base64
import json
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import trimesh

from graspose.cli import main as cli_main
from graspose.core.solid.mesh import MAX_MESH_BYTES
from support.service_fixtures import Stack, rest_and_grpc

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "clients" / "python"))

from graspose_client import GrasposeClientError, mesh_object  # noqa: E402

pytestmark = pytest.mark.anyio
MESHES = ROOT / "examples" / "meshes"
HAND = json.loads((ROOT / "examples" / "hands" / "thumb_finger.json").read_text())
#: A wedge grasp on stable face 2 with three contacts: the pose is fixed.
POSE = {"x": 0.0, "y": 0.04, "theta": 0.5}
FACE = 2


@pytest.fixture(scope="module")
async def stack() -> AsyncIterator[Stack]:
    async with rest_and_grpc() as both:
        yield both


def stl(name: str) -> bytes:
    return (MESHES / f"{name}.stl").read_bytes()


def mesh_json(data: bytes, file_format: str = "stl", **extra: Any) -> dict[str, Any]:
    return {"mesh": {"format": file_format, "data": base64.b64encode(data).decode()}, **extra}


async def simulated(stack: Stack, part_id: str, pose: dict[str, float], face: int) -> Any:
    r = await stack.rest.post(
        "/v1/grasps:simulate",
        json={"hand": HAND, "object_id": part_id, "pose": pose, "face": face},
    )
    assert r.status_code == 200, r.text
    return r.json()


def by_id(grasp: Any, part_id: str, **extra: Any) -> dict[str, Any]:
    """A pose request for a simulated grasp of a registered part, as a cell sends it."""
    return {
        "hand": HAND,
        "object_ids": [part_id],
        "joint_angles": grasp["joint_angles"],
        "torque_flags": grasp["torque_flags"],
        **extra,
    }


def is_truth(candidate: dict[str, Any], face: int, pose: dict[str, float]) -> bool:
    p = candidate["pose"]
    return candidate.get("face") == face and all(
        abs(p[k] - pose[k]) < 1e-6 for k in ("x", "y", "theta")
    )


# ------------------------------------------------------------------------- REST


async def test_a_raw_stl_upload_registers_the_part_with_its_stable_faces(stack: Stack) -> None:
    r = await stack.rest.put(
        "/v1/objects/wedge", content=stl("wedge"), headers={"content-type": "model/stl"}
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["mesh"] == {"format": "stl", "unit": "m", "bytes": len(stl("wedge"))}
    faces = body["stable_faces"]
    assert [f["index"] for f in faces] == list(range(len(faces))) and len(faces) == 5
    probabilities = [f["probability"] for f in faces]
    assert probabilities == sorted(probabilities, reverse=True)
    assert all(f["section"]["vertices"] for f in faces)
    got = (await stack.rest.get("/v1/objects/wedge")).json()
    assert got["mesh_hash"] == body["mesh_hash"] and got["fingerprint"] == body["fingerprint"]


async def test_json_obj_and_ply_uploads_give_the_same_faces(stack: Stack) -> None:
    mesh = trimesh.load(MESHES / "hex_prism.stl")
    answers = []
    for fmt, data in (
        ("stl", stl("hex_prism")),
        ("obj", mesh.export(file_type="obj").encode()),
        ("ply", mesh.export(file_type="ply")),
    ):
        r = await stack.rest.put(f"/v1/objects/hex-{fmt}", json=mesh_json(data, fmt))
        assert r.status_code == 200, r.text
        answers.append([x for f in r.json()["stable_faces"] for x in (f["probability"], f["top"])])
    for other in answers[1:]:
        assert other == pytest.approx(answers[0], abs=1e-6)  # OBJ keeps 8 digits
    # the prism's six sides are one resting state, its two ends another
    faces = (await stack.rest.get("/v1/objects/hex-stl")).json()["stable_faces"]
    assert sorted(f["equivalent"] for f in faces) == [2, 6]


async def test_a_mesh_in_millimetres_is_scaled(stack: Stack) -> None:
    mm = trimesh.load(MESHES / "wedge.stl")
    mm.apply_scale(1000.0)
    data = mm.export(file_type="stl")
    r = await stack.rest.put(
        "/v1/objects/wedge-mm",
        content=data,
        headers={"content-type": "model/stl"},
        params={"unit": "mm"},
    )
    assert r.status_code == 200, r.text
    tops = [f["top"] for f in r.json()["stable_faces"]]
    metres = await stack.rest.put("/v1/objects/wedge-m", json=mesh_json(stl("wedge")))
    want = [f["top"] for f in metres.json()["stable_faces"]]
    assert tops == pytest.approx(want, abs=1e-9)


async def test_a_grasp_of_a_registered_part_answers_its_face_and_full_pose(stack: Stack) -> None:
    await stack.rest.put("/v1/objects/wedge", json=mesh_json(stl("wedge")))
    g = await simulated(stack, "wedge", POSE, FACE)
    body = by_id(g, "wedge")
    r = await stack.rest.post("/v1/poses", json=body)
    assert r.status_code == 200, r.text
    answer = r.json()
    assert answer["complete"]
    assert {c["object_id"] for c in answer["candidates"]} == {"wedge"}
    assert sum(c["score"] for c in answer["candidates"]) == pytest.approx(1.0, abs=1e-5)
    truth = [c for c in answer["candidates"] if is_truth(c, FACE, POSE)]
    assert len(truth) == 1
    assert truth[0]["face_probability"] > 0
    q = truth[0]["pose3d"]["quaternion"]
    assert sum(v * v for v in q) == pytest.approx(1.0) and q[3] >= 0
    again = (await stack.rest.post("/v1/poses", json=body)).json()
    assert again["source"] == "memory"
    assert [c["pose3d"] for c in again["candidates"]] == [c["pose3d"] for c in answer["candidates"]]


async def test_the_grasp_height_is_part_of_the_memory_key(stack: Stack) -> None:
    await stack.rest.put("/v1/objects/bracket", json=mesh_json(stl("l_bracket")))
    g = await simulated(stack, "bracket", {"x": 0.0, "y": 0.04, "theta": 0.3}, 0)
    body = by_id(g, "bracket")
    first = (await stack.rest.post("/v1/poses", json=body)).json()
    lower = (await stack.rest.post("/v1/poses", json={**body, "grasp_height": 0.005})).json()
    assert first["source"] == "solver" and lower["source"] == "solver"
    assert (await stack.rest.post("/v1/poses", json=body)).json()["source"] == "memory"


async def test_a_block_grasped_higher_gets_its_own_answer_from_memory(stack: Stack) -> None:
    # a block is cut in the same rectangle at any height, to the last bit: only the memory
    # key's height keeps the first answer's full poses (their z) from answering the second
    block = trimesh.creation.box((0.030, 0.020, 0.024)).export(file_type="stl")
    await stack.rest.put("/v1/objects/block", json=mesh_json(block))
    faces = (await stack.rest.get("/v1/objects/block")).json()["stable_faces"]
    tall = next(f["index"] for f in faces if f["top"] == pytest.approx(0.024))
    g = await simulated(stack, "block", {"x": 0.0, "y": 0.045, "theta": 0.4}, tall)
    body = by_id(g, "block")
    zs = []
    for height in (0.008, 0.016, 0.008):
        answer = (await stack.rest.post("/v1/poses", json={**body, "grasp_height": height})).json()
        on_face = [c for c in answer["candidates"] if c["face"] == tall]
        assert on_face, answer
        zs.append((answer["source"], on_face[0]["pose3d"]["position"][2]))
    assert [s for s, _ in zs] == ["solver", "solver", "memory"]
    assert zs[0][1] - zs[1][1] == pytest.approx(0.008, abs=1e-9)  # the part sits 8 mm lower
    assert zs[2][1] == zs[0][1]


async def test_faces_the_grasp_plane_passes_above_are_left_out(stack: Stack) -> None:
    # the bracket lies 15 mm high on its two sides: a hand grasping 20 mm above the table
    # cannot touch it there, so those faces are no candidates' and the answer stays complete
    await stack.rest.put("/v1/objects/bracket-20", json=mesh_json(stl("l_bracket")))
    faces = (await stack.rest.get("/v1/objects/bracket-20")).json()["stable_faces"]
    low = [f["index"] for f in faces if f["top"] < 0.020]
    high = next(f["index"] for f in faces if f["top"] > 0.025)
    assert low
    r = await stack.rest.post(
        "/v1/grasps:simulate",
        json={
            "hand": HAND,
            "object_id": "bracket-20",
            "pose": {"x": 0.0, "y": 0.045, "theta": 0.3},
            "face": high,
            "grasp_height": 0.020,
        },
    )
    g = r.json()
    body = by_id(g, "bracket-20", grasp_height=0.020)
    answer = (await stack.rest.post("/v1/poses", json=body)).json()
    assert answer["complete"] is True
    assert not {c["face"] for c in answer["candidates"]} & set(low)
    for k in low:
        assert any(f"stable face {k} left out" in w for w in answer["warnings"]), answer
    miss = await stack.rest.post(
        "/v1/poses", json={**body, "grasp_height": 0.045}
    )  # above the part on every face
    assert miss.status_code == 422 and miss.json()["field"] == "grasp_height"


async def test_a_slice_the_part_refuses_is_left_out_and_said(stack: Stack) -> None:
    # a U: at half its height on its back, the slice is its two arms (two pieces)
    base = trimesh.creation.box((0.040, 0.015, 0.008))
    arms = [trimesh.creation.box((0.008, 0.015, 0.030)) for _ in range(2)]
    arms[0].apply_translation((-0.016, 0.0, 0.019))
    arms[1].apply_translation((0.016, 0.0, 0.019))
    u = base.union(arms[0]).union(arms[1])
    r = await stack.rest.put("/v1/objects/u", json=mesh_json(u.export(file_type="stl")))
    assert r.status_code == 200, r.text
    faces = r.json()["stable_faces"]
    refused = [f for f in faces if f["section"]["vertices"] is None]
    assert refused and "pieces" in refused[0]["section"]["error"]
    kept = next(f for f in faces if f["section"]["vertices"] is not None)
    g = await simulated(stack, "u", {"x": 0.0, "y": 0.045, "theta": 0.2}, kept["index"])
    body = by_id(g, "u")
    answer = (await stack.rest.post("/v1/poses", json=body)).json()
    assert answer["complete"] is False
    assert any(f"stable face {refused[0]['index']} not solved" in w for w in answer["warnings"])
    convex = await stack.rest.put(
        "/v1/objects/u-hull", json=mesh_json(u.export(file_type="stl"), section={"convex": True})
    )
    assert all(f["section"]["vertices"] for f in convex.json()["stable_faces"])


def _open_box() -> bytes:
    box = trimesh.creation.box((0.02, 0.02, 0.02))
    return trimesh.Trimesh(box.vertices, box.faces[:-1]).export(file_type="stl")


def _flat() -> bytes:
    tri = [[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.02, 0.0]]
    return trimesh.Trimesh(tri + tri, [[0, 1, 2], [5, 4, 3]], process=False).export(file_type="stl")


BAD_UPLOADS = [
    ("not watertight", _open_box(), "body", "watertight"),
    ("zero volume", _flat(), "body", "volume"),
    ("garbage", b"\x00garbage" * 50, "body", "parse"),
    ("oversized", b"\x00" * (MAX_MESH_BYTES + 1), "body", "larger than"),
]


@pytest.mark.parametrize(("name", "data", "field", "words"), BAD_UPLOADS, ids=lambda x: str(x)[:14])
async def test_bad_meshes_are_refused_naming_the_field(
    stack: Stack, name: str, data: bytes, field: str, words: str
) -> None:
    raw = await stack.rest.put(
        "/v1/objects/bad", content=data, headers={"content-type": "model/stl"}
    )
    assert raw.status_code == 422, raw.text
    assert raw.json()["field"] == field and words in raw.json()["detail"]
    as_json = await stack.rest.put("/v1/objects/bad", json=mesh_json(data))
    assert as_json.status_code == 422, as_json.text
    assert as_json.json()["field"] == "mesh.data" and words in as_json.json()["detail"]
    inline = await stack.rest.post(
        "/v1/poses",
        json={
            "hand": HAND,
            "objects": [{"id": "bad", **mesh_json(data)}],
            "joint_angles": [[0.1, 0.0, 0.0], [0.1, 0.0]],
            "torque_flags": [[True, False, False], [True, False]],
        },
    )
    if len(data) > MAX_MESH_BYTES:  # over the body limit of a pose request first
        assert inline.status_code == 413 and inline.json()["field"] == "body"
    else:
        assert inline.status_code == 422 and inline.json()["field"] == "objects[0].mesh.data"


async def test_bad_upload_parameters_and_heights_are_named(stack: Stack) -> None:
    async def put(params: dict[str, str], ctype: str = "model/stl") -> httpx.Response:
        return await stack.rest.put(
            "/v1/objects/w", content=stl("wedge"), headers={"content-type": ctype}, params=params
        )

    for params, ctype, field in (
        ({}, "application/octet-stream", "format"),
        ({"unit": "furlong"}, "model/stl", "unit"),
        ({"format": "step"}, "model/stl", "format"),
        ({"loops": "some"}, "model/stl", "loops"),
        ({"convex": "yes"}, "model/stl", "convex"),
        ({"min_face_probability": "0.99"}, "model/stl", "min_face_probability"),
        ({"colour": "red"}, "model/stl", "colour"),
    ):
        r = await put(params, ctype)
        assert r.status_code == 422, (params, r.text)
        assert r.json()["field"] == field, (params, r.json())
    r = await stack.rest.put(
        "/v1/objects/w", content=stl("wedge"), headers={"content-type": "image/png"}
    )
    assert r.status_code == 415
    await put({})
    g = await simulated(stack, "w", POSE, FACE)
    body = by_id(g, "w")
    for height, field in ((0.5, "grasp_height"), (-0.01, "grasp_height")):
        r = await stack.rest.post("/v1/poses", json={**body, "grasp_height": height})
        assert r.status_code == 422 and r.json()["field"] == field, r.text
    tall = await stack.rest.post("/v1/poses", json={**body, "hand": {**HAND, "grasp_height": 1.0}})
    assert tall.status_code == 422 and tall.json()["field"] == "hand.grasp_height"
    r = await stack.rest.post(
        "/v1/grasps:simulate", json={"hand": HAND, "object_id": "w", "pose": POSE, "face": 9}
    )
    assert r.status_code == 422 and r.json()["field"] == "face"
    r = await stack.rest.post("/v1/poses", json={**body, "options": {"mode": "precomputed"}})
    assert r.status_code == 422 and r.json()["field"] == "options.mode"


# ------------------------------------------------------------------------- gRPC


async def test_grpc_answers_a_mesh_part_as_rest_does(stack: Stack) -> None:
    await stack.rest.put("/v1/objects/wedge", json=mesh_json(stl("wedge")))
    g = await simulated(stack, "wedge", POSE, FACE)
    body = {
        "hand": HAND,
        "objects": [mesh_object("wedge", MESHES / "wedge.stl")],
        "joint_angles": g["joint_angles"],
        "torque_flags": g["torque_flags"],
        "options": {"mode": "exact"},
    }
    via_rest = (await stack.rest.post("/v1/poses", json=body)).json()
    via_grpc = await stack.grpc.poses(body)
    assert [c["face"] for c in via_grpc["candidates"]] == [
        c["face"] for c in via_rest["candidates"]
    ]
    for a, b in zip(via_grpc["candidates"], via_rest["candidates"], strict=True):
        assert a["pose3d"]["position"] == pytest.approx(b["pose3d"]["position"], abs=1e-12)
        assert a["pose3d"]["quaternion"] == pytest.approx(b["pose3d"]["quaternion"], abs=1e-12)
        assert a["face_probability"] == pytest.approx(b["face_probability"])
    assert any(is_truth(c, FACE, POSE) for c in via_grpc["candidates"])


async def test_grpc_refuses_a_bad_mesh_naming_the_field(stack: Stack) -> None:
    body = {
        "hand": HAND,
        "objects": [mesh_object("bad", _open_box(), file_format="stl")],
        "joint_angles": [[0.1, 0.0, 0.0], [0.1, 0.0]],
        "torque_flags": [[True, False, False], [True, False]],
    }
    with pytest.raises(GrasposeClientError) as err:
        await stack.grpc.poses(body)
    assert err.value.code == "INVALID_ARGUMENT"
    assert err.value.field == "objects[0].mesh.data"


# -------------------------------------------------------------------------- CLI


def test_cli_simulate_then_solve_finds_the_truth_on_its_face(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    hand = tmp_path / "hand.json"
    hand.write_text(json.dumps(HAND))
    truth = tmp_path / "truth.json"
    args = ["simulate", "--hand", str(hand), "--object", str(MESHES / "wedge.stl")]
    pose = [str(POSE[k]) for k in ("x", "y", "theta")]
    assert cli_main([*args, "--face", str(FACE), "--pose", *pose, "--truth", str(truth)]) == 0
    request = tmp_path / "request.json"
    request.write_text(capsys.readouterr().out)
    said = json.loads(truth.read_text())
    assert said["object_id"] == "wedge" and said["face"] == FACE and "pose3d" in said
    assert cli_main(["solve", str(request)]) == 0
    answer = json.loads(capsys.readouterr().out)
    hit = [c for c in answer["candidates"] if is_truth(c, FACE, POSE)]
    assert hit and hit[0]["pose3d"]["position"] == pytest.approx(said["pose3d"]["position"])
    assert cli_main(["solve", str(request), "--summary"]) == 0
    assert f"face={FACE}" in capsys.readouterr().out
    assert cli_main([*args, "--face", "9", "--pose", *pose]) == 2
    assert '"field": "--face"' in capsys.readouterr().err


@pytest.mark.parametrize(
    "path",
    sorted(p for p in (MESHES / "requests").glob("*.json") if ".truth" not in p.name),
    ids=lambda p: p.stem,
)
def test_each_example_mesh_request_finds_its_truth_on_its_face(path: Path) -> None:
    from graspose.cli import solve_request

    truth = json.loads(path.with_name(f"{path.stem}.truth.json").read_text())
    answer = solve_request(json.loads(path.read_text()))
    hits = [c for c in answer["candidates"] if is_truth(c, truth["face"], truth["pose"])]
    assert len(hits) == 1, answer["candidates"]
    assert hits[0]["pose3d"]["position"] == pytest.approx(truth["pose3d"]["position"], abs=1e-9)
    assert hits[0]["pose3d"]["quaternion"] == pytest.approx(truth["pose3d"]["quaternion"], abs=1e-9)


def test_cli_simulates_a_mesh_in_the_physics_engine_and_solves_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("mujoco")
    import numpy as np

    from graspose.core.geometry.frames import palm_from_mesh
    from graspose.core.model import Pose
    from graspose.wire_json import parse_pose_request, part_from_dict

    hand = tmp_path / "hand.json"
    hand.write_text((ROOT / "examples" / "hands" / "two_finger_four_link.json").read_text())
    truth_file = tmp_path / "truth.json"
    mesh = MESHES / "hex_prism.stl"
    args = ["simulate", "--engine", "mujoco", "--hand", str(hand), "--object", str(mesh)]
    pose = ["--pose", "0.003", "0.05", "-0.2", "--face", "1", "--truth", str(truth_file)]
    assert cli_main([*args, *pose]) == 0
    body = json.loads(capsys.readouterr().out)
    truth = json.loads(truth_file.read_text())
    assert body["options"]["closing"] == "simultaneous" and "mesh" in body["objects"][0]
    assert truth["face"] == 1 and len(truth["pose3d"]["quaternion"]) == 4
    from graspose.cli import solve_request

    answer = solve_request(body)
    # the part slid: the truth is where it settled, within 2 mm at every vertex
    part = part_from_dict(body["objects"][0])
    req = parse_pose_request(body)
    slices = {o.section.face: o.section for o in req.objects if o.section}
    p = truth["pose"]
    want = palm_from_mesh(Pose(p["x"], p["y"], p["theta"]), slices[truth["face"]])
    points = part.vertices @ want[:3, :3].T + want[:3, 3]  # type: ignore[union-attr]
    best = np.inf
    for c in answer["candidates"]:
        q = c["pose"]
        m = palm_from_mesh(Pose(q["x"], q["y"], q["theta"]), slices[c["face"]])
        got = part.vertices @ m[:3, :3].T + m[:3, 3]  # type: ignore[union-attr]
        d = np.linalg.norm(got[:, None] - points[None], axis=-1)
        best = min(best, float(max(d.min(axis=0).max(), d.min(axis=1).max())))
    assert best < 0.002, best
