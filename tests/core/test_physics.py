"""The MuJoCo grasp simulator (closing "simultaneous"): settling, sliding, bad starts, the CLI.

They need MuJoCo, the extra ``graspose[physics]`` that ``scripts/setup.sh`` installs, so CI
runs them; without it they fail at import.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import mujoco  # the physics extra (scripts/setup.sh installs it): these tests need it
import numpy as np
import pytest

from graspose.cli import main
from graspose.core.errors import GraspSimulationError, InvalidInputError
from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.geometry.overlap import bodies_overlap
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import Hand, ObjectModel, Pose
from graspose.physics.mujoco_grasp import (
    PhysicsGrasp,
    PhysicsSettings,
    PhysicsSimulationError,
    build_mjcf,
    convex_pieces,
    simulate_physics_grasp,
    torque_table,
)
from graspose.physics.scenarios import random_physics_grasps
from graspose.wire_json import hand_from_dict, object_from_dict

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
HALF = 0.03


def _hand() -> Hand:
    """Palm 0.1 m, two opposed fingers of links 0.06 + 0.03 m."""
    return hand_from_dict(json.loads((EXAMPLES / "hands" / "two_finger_two_link.json").read_text()))


def _square(half: float = HALF) -> ObjectModel:
    return object_from_dict(
        {"id": "square", "vertices": [[-half, -half], [half, -half], [half, half], [-half, half]]}
    )


def _overlaps(hand: Hand, obj: ObjectModel, grasp: PhysicsGrasp, inset: float) -> list[bool]:
    geo = hand_geometry(hand, grasp.raw_joint_angles)
    poly = world_from_object(obj.vertex_array, grasp.final_pose.as_array())
    return [bool(x) for x in bodies_overlap(poly, geo.corners, inset=inset)]


def test_two_finger_square_settles_with_consistent_reading() -> None:
    hand, obj = _hand(), _square()
    grasp = simulate_physics_grasp(hand, obj, Pose(0.0, HALF + 0.005, 0.0), friction=0.5)
    assert grasp.sim_time < PhysicsSettings().time_limit
    for finger, flags, angles in zip(
        hand.fingers, grasp.torque_flags, grasp.joint_angles, strict=True
    ):
        for flag, q, (lo, hi) in zip(flags, angles, finger.joint_limits, strict=True):
            assert isinstance(flag, bool)
            assert lo <= q <= hi
            if flag:
                assert q < hi - PhysicsSettings().limit_eps
            else:
                assert q == pytest.approx(hi, abs=1e-6)
    assert isinstance(grasp.final_pose, Pose)
    assert all(math.isfinite(v) for v in grasp.final_pose.as_array())
    # every finger holds the part, no finger is stopped by the other
    assert grasp.fingers_in_contact() == {0, 1}
    assert grasp.finger_touches == ()
    # the part's final placement, in graspose's own geometry, does not overlap the hand
    assert not any(_overlaps(hand, obj, grasp, inset=1e-5))
    assert grasp.final_penetration < 1e-6
    assert all(c.contact is not None for c in grasp.contacts)
    # the request body is in the wire format
    body = grasp.request
    assert set(body) == {"hand", "objects", "joint_angles", "torque_flags", "options"}
    assert body["options"] == {"joint_noise": 0.0, "closing": "simultaneous"}
    assert body["joint_angles"] == [list(r) for r in grasp.joint_angles]
    assert body["torque_flags"] == [list(r) for r in grasp.torque_flags]


def test_engine_body_frame_is_the_object_frame() -> None:
    """The engine's mesh vertices land where world_from_object puts the model's vertices."""
    hand = _hand()
    notched = object_from_dict(
        json.loads((EXAMPLES / "objects" / "notched.json").read_text()), "object"
    )
    built = build_mjcf(hand, notched, 0.5, torque_table(hand, 0.2), PhysicsSettings())
    model = mujoco.MjModel.from_xml_string(built.xml)
    data = mujoco.MjData(model)
    pose = np.array([0.01, 0.04, 0.7])
    adr = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "part_x")]
    data.qpos[adr : adr + 3] = pose
    mujoco.mj_forward(model, data)
    pts = []
    for g in range(model.ngeom):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        mesh = model.geom_dataid[g]
        a, n = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        xmat = data.geom_xmat[g].reshape(3, 3)
        pts.append((data.geom_xpos[g] + model.mesh_vert[a : a + n] @ xmat.T)[:, :2])
    placed = np.vstack(pts)
    expected = world_from_object(notched.vertex_array, pose)
    d = np.linalg.norm(placed[:, None] - expected[None], axis=-1)
    assert d.min(axis=0).max() < 1e-8  # every model vertex is an engine vertex (float32 mesh)
    assert d.min(axis=1).max() < 1e-8  # and the pieces add no other vertex
    assert len(built.part_geoms) > 1  # the non-convex part was cut into convex pieces


def test_off_centre_start_slides() -> None:
    hand, obj = _hand(), _square()
    start = Pose(0.01, HALF + 0.01, 0.15)
    grasp = simulate_physics_grasp(hand, obj, start, friction=0.3)
    assert grasp.start_pose == start
    assert grasp.slide > 0.005
    assert abs(grasp.final_pose.x - start.x) > 0.001  # sideways, not only down to the palm
    assert grasp.turn > 0.1  # the square is turned flat against the palm
    assert grasp.slide == pytest.approx(
        math.hypot(grasp.final_pose.x - start.x, grasp.final_pose.y - start.y)
    )
    assert not any(_overlaps(hand, obj, grasp, inset=1e-5))


def test_open_hand_overlapping_the_part_is_refused() -> None:
    with pytest.raises(GraspSimulationError, match=r"open hand already overlaps the part \(palm\)"):
        simulate_physics_grasp(_hand(), _square(), Pose(0.0, 0.01, 0.0))


def test_unsettled_and_escaped_grasps_are_refused() -> None:
    hand, obj = _hand(), _square()
    quick = PhysicsSettings(time_limit=0.05)
    with pytest.raises(PhysicsSimulationError, match="did not settle") as info:
        simulate_physics_grasp(hand, obj, Pose(0.0, HALF + 0.005, 0.0), settings=quick)
    assert info.value.reason == "unsettled"
    tiny = _square(0.005)
    with pytest.raises(PhysicsSimulationError, match="escaped") as info:
        simulate_physics_grasp(hand, tiny, Pose(0.0, 0.3, 0.0))  # beyond the fingertips
    assert info.value.reason == "escaped"


def test_torque_and_noise_options() -> None:
    hand = _hand()
    assert torque_table(hand, 0.3) == ((0.3, 0.3), (0.3, 0.3))
    assert torque_table(hand, [0.3, 0.1, 0.2, 0.1]) == ((0.3, 0.1), (0.2, 0.1))
    with pytest.raises(InvalidInputError, match="torque"):
        torque_table(hand, [0.3, 0.1, 0.2])
    with pytest.raises(InvalidInputError, match="torque"):
        torque_table(hand, -1.0)
    start = Pose(0.0, HALF + 0.005, 0.0)
    clean = simulate_physics_grasp(hand, _square(), start)
    noisy = simulate_physics_grasp(hand, _square(), start, joint_noise=0.003, seed=5)
    again = simulate_physics_grasp(hand, _square(), start, joint_noise=0.003, seed=5)
    assert noisy.request["joint_angles"] == again.request["joint_angles"]
    assert noisy.request["options"]["joint_noise"] == 0.003
    assert noisy.joint_angles == clean.joint_angles  # the engine's own angles carry no noise
    diff = np.array(noisy.request["joint_angles"]) - np.array(clean.joint_angles)
    assert 0 < np.abs(diff).max() < 0.02


def test_convex_pieces_cover_a_non_convex_polygon() -> None:
    notched = json.loads((EXAMPLES / "objects" / "notched.json").read_text())
    v = np.asarray(notched["vertices"], dtype=float)
    pieces = convex_pieces(v)
    assert len(pieces) > 1

    def area(p: np.ndarray) -> float:
        return 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))

    for piece in pieces:
        p = v[piece]
        d1 = np.roll(p, -1, axis=0) - p
        d2 = np.roll(d1, -1, axis=0)
        assert np.all(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] > -1e-15)  # convex, CCW
    assert sum(area(v[p]) for p in pieces) == pytest.approx(area(v), rel=1e-12)
    assert convex_pieces(v[[0, 1, 2, 6]]) == [[0, 1, 2, 3]]  # a convex polygon stays whole


def test_random_physics_grasps_keep_held_parts() -> None:
    gen = random_physics_grasps(np.random.default_rng(11), 3, joint_noise=0.003)
    assert len(gen.scenarios) == 3
    assert gen.attempts == 3 + sum(gen.rejected.values())
    for sc in gen.scenarios:
        assert 2 <= len(sc.hand.fingers) <= 3
        assert all(2 <= f.n_joints <= 4 for f in sc.hand.fingers)
        assert 0.2 <= sc.friction <= 0.8
        assert sc.grasp.fingers_in_contact() == set(range(len(sc.hand.fingers)))
        assert sc.grasp.finger_touches == ()
        assert sc.grasp.request["options"] == {"joint_noise": 0.003, "closing": "simultaneous"}


def _run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(argv)
    return code, capsys.readouterr().out


def test_cli_simulate_mujoco_body_is_accepted_by_solve(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    hand_file = EXAMPLES / "hands" / "two_finger_two_link.json"
    obj_file = tmp_path / "square.json"
    obj_file.write_text(json.dumps({"id": "square", "vertices": _square().vertices}))
    truth = tmp_path / "truth.json"
    code, out = _run_cli(
        [
            "simulate",
            "--engine",
            "mujoco",
            "--hand",
            str(hand_file),
            "--object",
            str(obj_file),
            "--pose",
            "0.01",
            str(HALF + 0.01),
            "0.1",
            "--friction",
            "0.4",
            "--torque",
            "0.3",
            "0.15",
            "0.3",
            "0.15",
            "--noise",
            "0.003",
            "--truth",
            str(truth),
        ],
        capsys,
    )
    assert code == 0, out
    body: dict[str, Any] = json.loads(out)
    assert body["options"] == {"joint_noise": 0.003, "closing": "simultaneous"}
    assert all(isinstance(f, bool) for row in body["torque_flags"] for f in row)
    facts = json.loads(truth.read_text())
    assert facts["engine"] == "mujoco"
    assert set(facts["pose"]) == {"x", "y", "theta"}
    assert facts["slide"] > 0.001
    assert facts["torque"] == [[0.3, 0.15], [0.3, 0.15]]
    assert facts["contacts"] and all("depth" in c and "body" in c for c in facts["contacts"])
    request = tmp_path / "request.json"
    request.write_text(out)
    code, answer = _run_cli(["solve", str(request)], capsys)
    response = json.loads(answer)
    assert code == 0, answer
    final = facts["pose"]
    square = _square().vertex_array
    truth_points = world_from_object(square, np.array([final["x"], final["y"], final["theta"]]))

    def same_points(pose: dict[str, float]) -> bool:  # the square's symmetric poses are one
        points = world_from_object(square, np.array([pose["x"], pose["y"], pose["theta"]]))
        d = np.linalg.norm(points[:, None] - truth_points[None], axis=-1)
        return bool(d.min(axis=1).max() <= 0.002 and d.min(axis=0).max() <= 0.002)

    assert any(same_points(c["pose"]) for c in response["candidates"]), response


def test_cli_engine_options_need_mujoco_engine(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    hand_file = EXAMPLES / "hands" / "two_finger_two_link.json"
    obj_file = EXAMPLES / "objects" / "square.json"
    argv = ["simulate", "--hand", str(hand_file), "--object", str(obj_file)]
    argv += ["--pose", "0", "0.04", "0", "--friction", "0.3"]
    assert main(argv) == 2
    assert "--friction" in capsys.readouterr().err


def test_without_mujoco_the_error_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    from graspose.physics.mujoco_grasp import PhysicsUnavailableError, mujoco_available

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import now fails
    assert not mujoco_available()
    with pytest.raises(PhysicsUnavailableError, match=r"pip install 'graspose\[physics\]'"):
        simulate_physics_grasp(_hand(), _square(), Pose(0.0, HALF + 0.005, 0.0))
