"""Generate the example ``POST /v1/poses`` request bodies from the example hands and objects.

For each (hand, object) pair listed in :data:`PAIRS` the object is placed inside the
open hand (a gap of 5-30 mm above the palm face, a small offset and rotation), the
hand is closed on it with the move-until-contact simulator, and three files are
written to ``examples/requests/``:

``<hand>__<object>.json``
    The request body, exactly what the API accepts (no extra fields).
``<hand>__<object>.truth.json``
    The pose the object was placed at, and the simulated contacts.
``<hand>__<object>.svg``
    A picture of the closed hand and the true pose.

Placements are tried in a fixed order until the grasp has at least three distinct
contact points and every finger touches the object, so the output is deterministic.
Run from anywhere::

    python examples/make_requests.py
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from graspose.core.errors import GraspSimulationError
from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.geometry.overlap import bodies_overlap
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import Hand, ObjectModel, Pose
from graspose.core.simulation.grasp import SimulatedGrasp, simulate_grasp
from graspose.render import contact_marks, contact_points, render_svg
from graspose.wire_json import contact_to_dict, hand_from_dict, object_from_dict

HERE = Path(__file__).resolve().parent
HANDS = HERE / "hands"
OBJECTS = HERE / "objects"
REQUESTS = HERE / "requests"

#: (hand, object) pairs to generate.
PAIRS: list[tuple[str, str]] = [
    ("two_finger_two_link", "square"),
    ("two_finger_two_link", "wedge"),
    ("two_finger_two_link", "pentagon"),
    ("two_finger_two_link", "notched"),
    ("two_finger_four_link", "square"),
    ("two_finger_four_link", "nonagon"),
    ("two_finger_four_link", "notched"),
    ("two_finger_four_link", "wedge"),
    ("thumb_finger", "square"),
    ("thumb_finger", "pentagon"),
    ("thumb_finger", "nonagon"),
    ("thumb_finger", "wedge"),
]

#: The small-set recognition example: these objects are sent, the first named one is grasped.
MULTI_HAND = "two_finger_two_link"
MULTI_OBJECTS = ["pentagon", "square", "nonagon"]
MULTI_GRASPED = "pentagon"

GAPS_MM = (10.0, 5.0, 20.0, 15.0, 25.0, 30.0)
OFFSETS_MM = (0.0, 3.0, -4.0, 6.0)
THETAS = (0.15, -0.1, 0.3, 0.05, -0.25)
MIN_CONTACT_POINTS = 3


def load_json(path: Path) -> Any:
    with path.open(encoding="utf-8") as fh:
        return json.load(fh)


def placements(obj: ObjectModel, start: int) -> Iterator[Pose]:
    """Candidate poses in a fixed order; ``start`` rotates the order for variety.

    Each placement is a gap between the palm face and the object's lowest point,
    a sideways offset and a rotation.
    """
    verts = obj.vertex_array
    grid = list(itertools.product(GAPS_MM, OFFSETS_MM, THETAS))
    shift = (7 * start) % len(grid)
    for gap_mm, dx_mm, theta in grid[shift:] + grid[:shift]:
        lowest = float(np.min(world_from_object(verts, np.array([0.0, 0.0, theta]))[:, 1]))
        yield Pose(x=dx_mm / 1000.0, y=gap_mm / 1000.0 - lowest, theta=theta)


def distinct_points(points: np.ndarray[Any, Any], tol: float = 1e-6) -> int:
    """Number of points (K, 2) that are more than ``tol`` apart (greedy clustering)."""
    kept: list[np.ndarray[Any, Any]] = []
    for p in points:
        if all(math.dist(p, q) > tol for q in kept):
            kept.append(p)
    return len(kept)


def good_grasp(hand: Hand, obj: ObjectModel, pose: Pose) -> SimulatedGrasp | None:
    """The simulated grasp at ``pose`` if it is a usable example, else None."""
    try:
        grasp = simulate_grasp(hand, obj, pose)
    except GraspSimulationError:
        return None
    if len(grasp.contacts) < MIN_CONTACT_POINTS:
        return None
    pts = contact_points(hand, grasp.joint_angles, obj, pose, grasp.contacts)
    if distinct_points(pts) < MIN_CONTACT_POINTS:
        return None
    touched = {c.finger for c in grasp.contacts if c.finger is not None}
    if touched != set(range(len(hand.fingers))):
        return None
    if fingers_collide(hand, grasp):
        return None
    return grasp


def fingers_collide(hand: Hand, grasp: SimulatedGrasp) -> bool:
    """Whether link bodies of two different fingers overlap.

    The simulator (like the paper) only tests the hand against the object, so a
    finger can close through another one; such grasps make poor examples.
    """
    geo = hand_geometry(hand, grasp.joint_angles)
    eps = 1e-6 * hand.scale
    for a in range(len(hand.fingers)):
        for b in range(a + 1, len(hand.fingers)):
            other = geo.corners[geo.finger_bodies[b]]
            for body in geo.finger_bodies[a]:
                rect = geo.corners[body]
                if hand.fingers[a].flex > 0:  # corners run clockwise when flex = +1
                    rect = rect[::-1]
                if np.any(bodies_overlap(rect, other, inset=eps)):
                    return True
    return False


def find_grasp(hand: Hand, obj: ObjectModel, start: int) -> tuple[Pose, SimulatedGrasp]:
    for pose in placements(obj, start):
        grasp = good_grasp(hand, obj, pose)
        if grasp is not None:
            return pose, grasp
    raise RuntimeError(f"no placement of {obj.id!r} gives a usable grasp")


def compact_json(value: Any, indent: int = 0) -> str:
    """JSON indented by two spaces, with short lists and objects kept on one line."""
    flat = json.dumps(value)
    if not isinstance(value, (dict, list)) or len(flat) + 2 * indent <= 96:
        return flat
    pad = "  " * indent
    inner = "  " * (indent + 1)
    if isinstance(value, dict):
        items = [f"{inner}{json.dumps(k)}: {compact_json(v, indent + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    items = [f"{inner}{compact_json(v, indent + 1)}" for v in value]
    return "[\n" + ",\n".join(items) + "\n" + pad + "]"


def write(path: Path, value: Any) -> None:
    path.write_text(compact_json(value) + "\n", encoding="utf-8")


def make_request(
    name: str,
    hand_name: str,
    object_names: list[str],
    grasped: str,
    start: int,
) -> tuple[Pose, SimulatedGrasp]:
    """Write ``<name>.json``, ``<name>.truth.json`` and ``<name>.svg``."""
    hand_dict = load_json(HANDS / f"{hand_name}.json")
    hand = hand_from_dict(hand_dict)
    obj_dicts = [load_json(OBJECTS / f"{o}.json") for o in object_names]
    obj = object_from_dict(obj_dicts[object_names.index(grasped)])
    pose, grasp = find_grasp(hand, obj, start)
    body = {
        "hand": hand_dict,
        "objects": obj_dicts,
        "joint_angles": [list(row) for row in grasp.joint_angles],
        "torque_flags": [list(row) for row in grasp.torque_flags],
        "options": {"joint_noise": 0.0},
    }
    truth = {
        "object_id": obj.id,
        "pose": {"x": pose.x, "y": pose.y, "theta": pose.theta},
        "hand": hand_name,
        "contacts": [contact_to_dict(c) for c in grasp.contacts],
        "link_contacts": [list(row) for row in grasp.link_contacts],
        "palm_contact": grasp.palm_contact,
    }
    write(REQUESTS / f"{name}.json", body)
    write(REQUESTS / f"{name}.truth.json", truth)
    pts, kinds = contact_marks(hand, grasp.joint_angles, obj, pose, grasp.contacts)
    svg = render_svg(
        hand,
        grasp.joint_angles,
        [],
        true_pose=(obj, pose),
        contacts_points=pts,
        contact_kinds=kinds,
        title=f"{hand_name} / {obj.id}  (x={pose.x * 1000:.1f} mm, y={pose.y * 1000:.1f} mm, "
        f"θ={pose.theta:.2f} rad)",
    )
    (REQUESTS / f"{name}.svg").write_text(svg, encoding="utf-8")
    return pose, grasp


def main() -> None:
    REQUESTS.mkdir(parents=True, exist_ok=True)
    for i, (hand_name, obj_name) in enumerate(PAIRS):
        name = f"{hand_name}__{obj_name}"
        pose, grasp = make_request(name, hand_name, [obj_name], obj_name, start=i)
        print(f"{name}: {len(grasp.contacts)} contacts, pose {pose}")
    pose, grasp = make_request(
        "multi_object", MULTI_HAND, MULTI_OBJECTS, MULTI_GRASPED, start=len(PAIRS)
    )
    print(f"multi_object: {len(grasp.contacts)} contacts, pose {pose}")


if __name__ == "__main__":
    main()
