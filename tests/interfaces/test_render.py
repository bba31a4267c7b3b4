"""Tests of the grasp pictures (SVG and PNG) and of the example files in ``examples/``."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.geometry.planar import point_segment_distance, world_from_object
from graspose.core.model import Contact, Hand, ObjectModel, Pose
from graspose.core.simulation.grasp import simulate_grasp
from graspose.render import RenderPanel, contact_points, render_grid_png, render_png, render_svg
from graspose.wire_json import hand_from_dict, object_from_dict

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SVG_NS = "{http://www.w3.org/2000/svg}"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
REQUEST_KEYS = {
    "hand",
    "hand_id",
    "objects",
    "object_ids",
    "joint_angles",
    "torque_flags",
    "link_contacts",
    "palm_contact",
    "options",
}


def load(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def example_hand(name: str) -> Hand:
    return hand_from_dict(load(EXAMPLES / "hands" / f"{name}.json"))


def example_object(name: str) -> ObjectModel:
    return object_from_dict(load(EXAMPLES / "objects" / f"{name}.json"))


def request_paths() -> list[Path]:
    return sorted(p for p in (EXAMPLES / "requests").glob("*.json") if ".truth" not in p.name)


@pytest.fixture(scope="module")
def grasp_scene() -> tuple[Hand, tuple[tuple[float, ...], ...], ObjectModel, Pose]:
    hand = example_hand("two_finger_two_link")
    obj = example_object("square")
    pose = Pose(0.002, 0.034, 0.12)
    grasp = simulate_grasp(hand, obj, pose)
    return hand, grasp.joint_angles, obj, pose


def parse_svg(text: str) -> ET.Element:
    return ET.fromstring(text.encode("utf-8"))


def polygon_points(el: ET.Element) -> np.ndarray[Any, Any]:
    pts = [[float(v) for v in p.split(",")] for p in (el.get("points") or "").split()]
    return np.asarray(pts, dtype=float)


def classes(el: ET.Element) -> set[str]:
    return set((el.get("class") or "").split())


# --------------------------------------------------------------------------- SVG


def test_svg_parses_and_has_one_polygon_per_body_and_candidate(
    grasp_scene: tuple[Hand, Any, ObjectModel, Pose],
) -> None:
    hand, q, obj, pose = grasp_scene
    cands = [(obj, pose), (obj, Pose(pose.x + 0.003, pose.y, pose.theta + 0.2))]
    svg = render_svg(hand, q, cands, true_pose=(obj, pose), scores=[0.9, 0.4], title="t")
    root = parse_svg(svg)
    assert root.tag == f"{SVG_NS}svg"
    polys = list(root.iter(f"{SVG_NS}polygon"))
    bodies = [p for p in polys if "body" in classes(p)]
    candidates = [p for p in polys if "candidate" in classes(p)]
    truths = [p for p in polys if "truth" in classes(p)]
    n_bodies = hand_geometry(hand, q).n_bodies
    assert n_bodies == 1 + sum(f.n_joints for f in hand.fingers)
    assert len(bodies) == n_bodies
    assert sum("palm" in classes(p) for p in bodies) == 1
    assert len(candidates) == 2
    assert sorted(int(p.get("data-index", "-1")) for p in candidates) == [0, 1]
    assert len(truths) == 1
    assert len(polys) == n_bodies + 2 + 1
    # candidate 0 solid, the others dashed
    by_index = {int(p.get("data-index", "-1")): p for p in candidates}
    assert by_index[0].get("stroke-dasharray") is None
    assert by_index[1].get("stroke-dasharray") is not None
    # one joint circle per joint
    joints = [c for c in root.iter(f"{SVG_NS}circle") if "joint" in classes(c)]
    assert len(joints) == hand.n_joints
    texts = " ".join(t.text or "" for t in root.iter(f"{SVG_NS}text"))
    assert "mm" in texts
    # the legend: rank, probability and colour per candidate, and the truth
    legend = [t.text for t in root.iter(f"{SVG_NS}text") if "legend" in classes(t)]
    assert legend == ["#0  p = 0.90", "#1  p = 0.40", "true pose"]


def test_labels_do_not_collide_and_contacts_show_their_kind(
    grasp_scene: tuple[Hand, Any, ObjectModel, Pose],
) -> None:
    hand, q, obj, pose = grasp_scene
    # five candidates a millimetre apart: their centroids (the old label places) coincide
    cands = [(obj, Pose(pose.x + 0.001 * k, pose.y, pose.theta)) for k in range(5)]
    points = np.array([[0.0, 0.05], [0.01, 0.05]])
    svg = render_svg(hand, q, cands, contacts_points=points, contact_kinds=["vertex", "edge"])
    root = parse_svg(svg)
    labels = [t for t in root.iter(f"{SVG_NS}text") if "label" in classes(t)]
    assert [t.text for t in labels] == [f"#{k}" for k in range(5)]
    at = np.array([[float(t.get("x", "nan")), float(t.get("y", "nan"))] for t in labels])
    gaps = np.linalg.norm(at[:, None] - at[None], axis=-1) + np.eye(5) * 1e9
    assert gaps.min() > 2.0  # mm apart: each label readable (2.8-unit text, 3.6-unit gap)
    dots = [c for c in root.iter(f"{SVG_NS}circle") if "contact" in classes(c)]
    kinds = [c for c in dots if classes(c) & {"contact-vertex", "contact-edge"}]
    assert len(kinds) == 4  # two in the picture, one swatch of each kind in the legend
    legend = [t.text for t in root.iter(f"{SVG_NS}text") if "legend" in classes(t)]
    assert "contact, part vertex" in legend and "contact, part edge" in legend
    with pytest.raises(ValueError, match="contact_kinds"):
        render_svg(hand, q, cands, contacts_points=points, contact_kinds=["vertex"])


def test_svg_geometry_is_the_palm_frame_in_mm_with_y_flipped(
    grasp_scene: tuple[Hand, Any, ObjectModel, Pose],
) -> None:
    hand, q, obj, pose = grasp_scene
    root = parse_svg(render_svg(hand, q, [(obj, pose)]))
    polys = list(root.iter(f"{SVG_NS}polygon"))
    geo = hand_geometry(hand, q)
    for el in polys:
        if "body" in classes(el):
            b = int(el.get("data-body", "-1"))
            expect = geo.corners[b] * 1000.0 * np.array([1.0, -1.0])
            np.testing.assert_allclose(polygon_points(el), expect, atol=1e-3)
    cand = next(p for p in polys if "candidate" in classes(p))
    world = world_from_object(obj.vertex_array, pose.as_array()) * 1000.0
    np.testing.assert_allclose(polygon_points(cand), world * np.array([1.0, -1.0]), atol=1e-3)
    # the fingers are above the palm: SVG y of every link body is above (smaller than) the palm's
    palm = polygon_points(next(p for p in polys if "palm" in classes(p)))
    links = [polygon_points(p) for p in polys if "link" in classes(p)]
    assert min(float(lk[:, 1].min()) for lk in links) < float(palm[:, 1].min())


def test_svg_view_box_contains_every_vertex(
    grasp_scene: tuple[Hand, Any, ObjectModel, Pose],
) -> None:
    hand, q, obj, pose = grasp_scene
    far = Pose(0.08, 0.15, 1.0)  # a candidate well outside the hand still fits
    pts_in = np.array([[-0.07, 0.01], [0.0, 0.2]])
    svg = render_svg(
        hand, q, [(obj, pose), (obj, far)], true_pose=(obj, pose), contacts_points=pts_in
    )
    root = parse_svg(svg)
    x0, y0, w, h = (float(v) for v in (root.get("viewBox") or "").split())
    assert w > 0 and h > 0
    width, height = float(root.get("width", "0")), float(root.get("height", "0"))
    assert max(width, height) == 480
    assert width / height == pytest.approx(w / h, rel=0.01)

    def inside(x: float, y: float) -> bool:
        return x0 < x < x0 + w and y0 < y < y0 + h

    for el in root.iter(f"{SVG_NS}polygon"):
        for x, y in polygon_points(el):
            assert inside(x, y), (el.get("class"), x, y)
    for el in root.iter(f"{SVG_NS}circle"):
        assert inside(float(el.get("cx", "nan")), float(el.get("cy", "nan")))
    for el in root.iter(f"{SVG_NS}text"):
        assert inside(float(el.get("x", "nan")), float(el.get("y", "nan")))
    for el in root.iter(f"{SVG_NS}path"):
        nums = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", el.get("d", ""))]
        for x, y in zip(nums[0::2], nums[1::2], strict=True):
            assert inside(x, y)
    contacts = [c for c in root.iter(f"{SVG_NS}circle") if "contact" in classes(c)]
    assert len(contacts) == 2


def test_svg_escapes_text(grasp_scene: tuple[Hand, Any, ObjectModel, Pose]) -> None:
    hand, q, _, _ = grasp_scene
    obj = ObjectModel(id="a<b>&\"c'", vertices=((0.0, 0.03), (0.01, 0.03), (0.0, 0.04)))
    title = "<script>alert('x')</script> & \"q\""
    svg = render_svg(hand, q, [(obj, Pose(0.0, 0.0, 0.0))], title=title, size_px=200)
    assert "<script>" not in svg
    root = parse_svg(svg)
    titles = [t for t in root.iter(f"{SVG_NS}text") if "title" in classes(t)]
    assert [t.text for t in titles] == [title]


def test_svg_without_candidates_and_bad_scores(
    grasp_scene: tuple[Hand, Any, ObjectModel, Pose],
) -> None:
    hand, q, obj, pose = grasp_scene
    root = parse_svg(render_svg(hand, q, []))
    assert not [p for p in root.iter(f"{SVG_NS}polygon") if "candidate" in classes(p)]
    with pytest.raises(ValueError, match="scores"):
        render_svg(hand, q, [(obj, pose)], scores=[1.0, 2.0])


def test_contact_points_lie_on_object_and_hand(
    grasp_scene: tuple[Hand, Any, ObjectModel, Pose],
) -> None:
    hand, q, obj, pose = grasp_scene
    grasp = simulate_grasp(hand, obj, pose)
    pts = contact_points(hand, q, obj, pose, grasp.contacts)
    assert pts.shape == (len(grasp.contacts), 2)
    poly = world_from_object(obj.vertex_array, pose.as_array())
    d_obj = point_segment_distance(pts[:, None, :], poly, np.roll(poly, -1, axis=0)).min(axis=1)
    corners = hand_geometry(hand, q).corners
    d_hand = point_segment_distance(
        pts[:, None, None, :], corners, np.roll(corners, -1, axis=1)
    ).min(axis=(1, 2))
    assert np.all(d_obj < 1e-6) and np.all(d_hand < 1e-6)
    assert contact_points(hand, q, obj, pose, [Contact(kind="vertex_on_palm")]).shape == (0, 2)


# --------------------------------------------------------------------------- PNG


def test_png_files_have_the_png_magic(
    tmp_path: Path, grasp_scene: tuple[Hand, Any, ObjectModel, Pose]
) -> None:
    hand, q, obj, pose = grasp_scene
    out = render_png(
        hand,
        q,
        [(obj, pose)],
        tmp_path / "one.png",
        true_pose=(obj, pose),
        scores=[1.0],
        title="one",
        size_px=200,
    )
    assert out.read_bytes()[:8] == PNG_MAGIC
    panel = RenderPanel(hand=hand, joint_angles=q, candidates=[(obj, pose)], title="p")
    grid = render_grid_png(
        [panel, panel, panel], tmp_path / "sub" / "grid.png", cols=2, panel_px=120
    )
    data = grid.read_bytes()
    assert data[:8] == PNG_MAGIC
    # IHDR: width and height of a 2 x 2 grid of 120 px cells
    assert int.from_bytes(data[16:20], "big") == 240
    assert int.from_bytes(data[20:24], "big") == 240
    with pytest.raises(ValueError):
        render_grid_png([], tmp_path / "none.png")


# --------------------------------------------------------------------------- examples


def test_example_hands_and_objects_load() -> None:
    hands = sorted((EXAMPLES / "hands").glob("*.json"))
    objects = sorted((EXAMPLES / "objects").glob("*.json"))
    assert {p.stem for p in hands} >= {
        "two_finger_two_link",
        "two_finger_four_link",
        "thumb_finger",
    }
    assert {p.stem for p in objects} >= {"square", "wedge", "pentagon", "notched", "nonagon"}
    for p in hands:
        hand_from_dict(load(p))
    for p in objects:
        obj = object_from_dict(load(p))
        assert obj.id == p.stem
    four = example_hand("two_finger_four_link")
    assert 1 + sum(f.n_joints for f in four.fingers) == 9
    assert len(example_object("nonagon").vertices) == 9
    assert len(example_object("notched").vertices) == 8
    thumb = example_hand("thumb_finger")
    assert sorted(f.n_joints for f in thumb.fingers) == [2, 3]


def test_example_requests_cover_the_brief() -> None:
    names = {p.stem for p in request_paths()}
    assert len(names - {"multi_object"}) >= 8
    assert {"two_finger_four_link__square", "two_finger_four_link__nonagon"} <= names
    assert {n.split("__")[0] for n in names if "__" in n} == {
        "two_finger_two_link",
        "two_finger_four_link",
        "thumb_finger",
    }
    multi = load(EXAMPLES / "requests" / "multi_object.json")
    assert len(multi["objects"]) == 3
    assert load(EXAMPLES / "requests" / "multi_object.truth.json")["object_id"] in {
        o["id"] for o in multi["objects"]
    }


@pytest.mark.parametrize("path", request_paths(), ids=lambda p: p.stem)
def test_example_request_resimulates_from_its_truth(path: Path) -> None:
    body = load(path)
    truth = load(path.with_name(f"{path.stem}.truth.json"))
    assert set(body) <= REQUEST_KEYS, "the API rejects unknown fields"
    assert body["options"] == {"joint_noise": 0.0}
    hand = hand_from_dict(body["hand"])
    objects = {o["id"]: object_from_dict(o, f"objects[{i}]") for i, o in enumerate(body["objects"])}
    obj = objects[truth["object_id"]]
    pose = Pose(**truth["pose"])
    grasp = simulate_grasp(hand, obj, pose)
    assert len(body["joint_angles"]) == len(hand.fingers)
    for got, want in zip(grasp.joint_angles, body["joint_angles"], strict=True):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9)
    assert [list(r) for r in grasp.torque_flags] == body["torque_flags"]
    assert len(grasp.contacts) >= 3
    assert (path.with_suffix(".svg")).is_file()
    parse_svg(path.with_suffix(".svg").read_text(encoding="utf-8"))
