"""A grasp closed by a physics engine (MuJoCo): every joint at once, under a torque limit.

The model (all in the palm frame, z out of the grasp plane, gravity off: the plane is
horizontal and the part lies on a table):

* the **palm** is a fixed box behind its contact face, ``width`` deep (docs/conventions.md);
* each **finger** is a chain of bodies with one hinge (axis ``flex * z``) at the proximal end
  of each link, so that link ``i`` points along ``base_angle + flex * (q_1 + ... + q_i)``; each
  link is a box on the outer side of its inner face, ``width`` deep; joint ranges are the
  joint limits (limited);
* every joint has a **velocity servo** toward closing, ``force = kv (closing_speed - qdot)``
  clamped to the joint's torque limit (``forcerange``), with ``kv = servo_gain * torque /
  closing_speed``: a free joint closes at about the set speed, and a joint slowed below
  ``1 - 1 / servo_gain`` of it (blocked, stalled) pushes with exactly its torque limit, as a
  current-limited motor does.  All joints are driven from the first step on.  (A gain of 1 is
  a plain DC-motor line; it damps the slow folding of a finger whose tip is stuck so much that
  grasps take seconds to settle.  Gains of 20 are no better, and below an armature of 1e-4
  kg m^2 the clamped servo chatters under the implicit integrator);
* the **part** is a planar free body (slide x, slide y, hinge z) whose body frame is the object
  frame, so its pose reads straight off the engine (``xpos``, ``xquat``; MuJoCo recentres a
  mesh on its centroid and offsets the geom, never the body).  A convex polygon is one prism
  mesh; a non-convex one is cut into convex pieces (:func:`convex_pieces`), one prism geom per
  piece in the same body: MuJoCo collides a mesh through its convex hull, so a single
  non-convex mesh would be wrong;
* the **table** is viscous damping on the part's three planar joints (no Coulomb friction: at
  rest it exerts no force, so the final pose is decided by the hand's contacts alone);
* contacts and joint limits are stiff soft constraints (``solref`` 2 ms at a 1 ms step,
  ``solimp`` 0.9999), elliptic friction cones with ``impratio`` 100 and MuJoCo's no-slip pass
  (soft friction otherwise lets stuck contacts creep).  Penetration at rest grows with the
  contact force: over 200 random grasps it is 3e-8 m at the median and 4e-7 m at the 99th
  percentile (:attr:`PhysicsGrasp.final_penetration`), more only where a nearly straight finger
  locks like a toggle clamp and the forces reach kN (1e-5 m); during impacts it reaches ~0.7 mm
  (:attr:`PhysicsGrasp.max_penetration`).  Mesh vertices are float32 in MuJoCo (~1e-9 m).

Fingers collide with the part and with each other (a real hand's fingers share the plane;
fingers that share a base point are taken to sit side by side out of the plane and pass each
other, see :func:`finger_groups`), never with the palm or with their own links.  The simulation
runs until every joint and the part have been still (speed below
:attr:`PhysicsSettings.settle_speed`) for :attr:`PhysicsSettings.settle_time`, or raises
:class:`PhysicsSimulationError` (a :class:`~graspose.core.errors.GraspSimulationError`) at the
time limit.  A grasp takes some 20-300 ms of wall time (about 1 s simulated).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import GrasposeError, GraspSimulationError, InvalidInputError
from graspose.core.geometry.kinematics import HandGeometry, body_contact, hand_geometry, open_angles
from graspose.core.geometry.overlap import bodies_overlap
from graspose.core.geometry.planar import point_segment_distance, world_from_object
from graspose.core.model import Contact, Hand, ObjectModel, Pose
from graspose.wire_json import contact_to_dict, hand_to_dict, object_to_dict

if TYPE_CHECKING:  # pragma: no cover
    from types import ModuleType

FloatArray = NDArray[np.float64]

#: A conditioning (smallest over largest singular value of the contact Jacobian, rotation
#: scaled by the hand's size) above this counts as determinate.  Engine normals of flush
#: contacts carry float error, so the floor is well above the kinematic simulator's 1e-6.
DETERMINATE_COND = 1e-4


class PhysicsUnavailableError(GrasposeError, ImportError):
    """MuJoCo is not installed (it is the optional extra ``graspose[physics]``)."""


class PhysicsSimulationError(GraspSimulationError):
    """A grasp the engine cannot close to a usable state.

    ``reason`` is one of ``overlap`` (the open hand already overlaps the part), ``unsettled``
    (still moving at the time limit), ``diverged`` (the engine blew up) and ``escaped`` (the
    part left the hand, or ends touching nothing).
    """

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(message)


def _mujoco() -> ModuleType:
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise PhysicsUnavailableError(
            "the physics simulator needs MuJoCo: pip install 'graspose[physics]' "
            f"(import failed: {exc})"
        ) from exc
    module: ModuleType = mujoco
    return module


def mujoco_available() -> bool:
    """Whether MuJoCo can be imported."""
    try:
        _mujoco()
    except PhysicsUnavailableError:
        return False
    return True


@dataclass(frozen=True)
class PhysicsSettings:
    """Engine and model parameters (SI units).

    Attributes
    ----------
    timestep : float
        Integration step (s).
    solref : tuple of float
        Contact and joint-limit reference (time constant s, damping ratio); the time constant
        must be at least twice the step.
    solimp : tuple of float
        Contact and joint-limit impedance (d0, dwidth, width, midpoint, power).
    impratio : float
        Friction-to-normal impedance ratio (elliptic cones): soft friction lets a stuck
        contact creep at a speed proportional to ``1 / impratio``.
    noslip_iterations : int
        Iterations of MuJoCo's no-slip post-pass, which removes most of the remaining creep.
    closing_speed : float
        Speed the velocity servos drive every joint at (rad/s).
    servo_gain : float
        Servo gain as a multiple of ``torque / closing_speed``: the servo saturates at its
        torque limit once the joint is slowed below ``1 - 1 / servo_gain`` of the speed.
    part_mass : float
        Mass of the part (kg), spread over its area.
    link_mass : float
        Mass of each link (kg).
    armature : float
        Rotor inertia reflected at each joint (kg m^2).
    joint_damping : float
        Viscous damping of each hand joint (N m s / rad).
    table_damping : float
        The table: viscous damping of the part's slides (N s / m); its hinge gets
        ``table_damping * r^2`` with ``r`` the part's radius.
    thickness : float
        Height (z) of the hand's boxes (m); the part is half as high, centred.
    time_limit : float
        Simulated time after which an unsettled grasp is an error (s).
    settle_speed : float
        Every joint speed (rad/s), the part's turn rate (rad/s) and its speed divided by the
        hand's size (1/s) must stay below this ...
    settle_time : float
        ... for this long (s).
    check_every : int
        Steps between settle / escape checks.
    limit_eps : float
        A joint within this of its upper limit (rad) is at the limit (torque flag false).
    escape_factor : float
        The part has escaped when its origin is farther than this many hand sizes from the
        palm's centre.
    """

    timestep: float = 1e-3
    solref: tuple[float, float] = (2e-3, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.9999, 0.9999, 1e-3, 0.5, 2.0)
    impratio: float = 100.0
    noslip_iterations: int = 10
    closing_speed: float = 2.0
    servo_gain: float = 5.0
    part_mass: float = 0.05
    link_mass: float = 0.01
    armature: float = 1e-4
    joint_damping: float = 1e-3
    table_damping: float = 2.0
    thickness: float = 0.02
    time_limit: float = 5.0
    settle_speed: float = 1e-4
    settle_time: float = 0.05
    check_every: int = 10
    limit_eps: float = 1e-6
    escape_factor: float = 2.0


@dataclass(frozen=True)
class PhysicsContact:
    """One contact of the engine's final state, interpreted in graspose's vocabulary.

    Attributes
    ----------
    finger, link : int or None
        The hand body (both ``None`` for the palm).
    contact : Contact or None
        ``vertex_on_link`` / ``vertex_on_palm`` when the contact point is at an object vertex
        (``face`` the body edge it lies on), ``link_point_on_edge`` / ``palm_point_on_edge``
        when it is at a body corner (``edge`` the object edge); ``None`` when it is near
        neither (the engine's point lies inside a flush edge-on-face contact).
    point : tuple of float
        The engine's contact point (palm frame, m).
    normal : tuple of float
        Unit contact normal, from the hand body into the part.
    depth : float
        Penetration (m, positive when the bodies overlap).
    force : float
        Normal force (N).
    """

    finger: int | None
    link: int | None
    contact: Contact | None
    point: tuple[float, float]
    normal: tuple[float, float]
    depth: float
    force: float

    @property
    def body(self) -> str:
        return "palm" if self.finger is None else f"finger {self.finger} link {self.link}"

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"body": self.body}
        if self.contact is not None:
            out.update(contact_to_dict(self.contact))
        else:
            out["kind"] = "surface"
            if self.finger is not None:
                out.update(finger=self.finger, link=self.link)
        out.update(
            point=list(self.point), normal=list(self.normal), depth=self.depth, force=self.force
        )
        return out


@dataclass(frozen=True)
class PhysicsGrasp:
    """A grasp closed by the engine.

    Attributes
    ----------
    request : dict
        A ``POST /v1/poses`` body: ``hand``, ``objects``, ``joint_angles`` (with the noise, if
        any), ``torque_flags`` and ``options {joint_noise, closing: "simultaneous"}``.
    joint_angles : tuple of tuple of float
        The engine's final joint angles, clamped into the joint limits (an encoder reads the
        hard stop; the soft limit lets the engine pass it, by under 1e-6 rad in nine grasps of
        ten and up to ~3e-4 rad under toggle-lock forces), without noise.
    raw_joint_angles : tuple of tuple of float
        The same, unclamped.
    torque_flags : tuple of tuple of bool
        ``True``: the joint stalled short of its upper limit; ``False``: at the limit.
    start_pose, final_pose : Pose
        The part's pose before and after closing (palm frame, docs/conventions.md).
    slide : float
        How far the part's origin moved (m).
    turn : float
        How far it turned (rad, absolute).
    contacts : tuple of PhysicsContact
        The engine's hand-part contacts in the final state.
    finger_touches : tuple of (finger, link, finger, link)
        Links of two fingers that touch each other in the final state (a joint stalled
        against another finger is not explained by the part's pose).
    max_penetration : float
        Deepest penetration seen at the checks of the whole run (m).
    final_penetration : float
        Deepest penetration in the final state (m).
    sim_time, wall_time : float
        Simulated and real seconds.
    friction : float
        The hand-part friction coefficient.
    torque : tuple of tuple of float
        Each joint's torque limit (N m).
    """

    request: dict[str, Any]
    joint_angles: tuple[tuple[float, ...], ...]
    raw_joint_angles: tuple[tuple[float, ...], ...]
    torque_flags: tuple[tuple[bool, ...], ...]
    start_pose: Pose
    final_pose: Pose
    slide: float
    turn: float
    contacts: tuple[PhysicsContact, ...]
    finger_touches: tuple[tuple[int, int, int, int], ...]
    max_penetration: float
    final_penetration: float
    sim_time: float
    wall_time: float
    friction: float
    torque: tuple[tuple[float, ...], ...]

    def fingers_in_contact(self) -> set[int]:
        """Fingers with at least one contact."""
        return {c.finger for c in self.contacts if c.finger is not None}

    def contact_flags(self) -> tuple[list[list[bool]], bool]:
        """Binary contact sensing: ``link_contacts[f][j]`` and ``palm_contact``."""
        links = [[False] * len(row) for row in self.joint_angles]
        palm = False
        for c in self.contacts:
            if c.finger is None or c.link is None:
                palm = True
            else:
                links[c.finger][c.link] = True
        return links, palm

    def truth_dict(self) -> dict[str, Any]:
        """The final pose, start pose, slide and contacts (for ``--truth`` files)."""
        obj = self.request["objects"][0]
        return {
            "object_id": obj["id"],
            "pose": _pose_dict(self.final_pose),
            "start_pose": _pose_dict(self.start_pose),
            "slide": self.slide,
            "turn": self.turn,
            "joint_angles": [list(r) for r in self.joint_angles],
            "contacts": [c.to_dict() for c in self.contacts],
            "finger_touches": [list(t) for t in self.finger_touches],
            "max_penetration": self.max_penetration,
            "final_penetration": self.final_penetration,
            "friction": self.friction,
            "torque": [list(r) for r in self.torque],
            "sim_time": self.sim_time,
            "wall_time": self.wall_time,
            "engine": "mujoco",
        }


def _pose_dict(p: Pose) -> dict[str, float]:
    return {"x": p.x, "y": p.y, "theta": p.theta}


TorqueSpec = float | Sequence[float] | Sequence[Sequence[float]]


def torque_table(hand: Hand, torque: TorqueSpec) -> tuple[tuple[float, ...], ...]:
    """Per-joint torque limits (N m) from one value, a flat list or one list per finger."""
    rows: list[list[float]]
    if isinstance(torque, (int, float)):
        rows = [[float(torque)] * f.n_joints for f in hand.fingers]
    else:
        items: list[Any] = list(torque)
        if items and all(isinstance(t, (int, float)) for t in items):
            flat = [float(t) for t in items]
            if len(flat) == 1:
                rows = [[flat[0]] * f.n_joints for f in hand.fingers]
            elif len(flat) == hand.n_joints:
                rows, k = [], 0
                for f in hand.fingers:
                    rows.append(flat[k : k + f.n_joints])
                    k += f.n_joints
            else:
                raise InvalidInputError(
                    "torque", f"give one value, or one per joint ({hand.n_joints})", len(flat)
                )
        else:
            rows = [[float(t) for t in row] for row in items]
            if len(rows) != len(hand.fingers) or any(
                len(r) != f.n_joints for r, f in zip(rows, hand.fingers, strict=False)
            ):
                raise InvalidInputError("torque", "needs one list per finger, one value a joint")
    for row in rows:
        for t in row:
            if not math.isfinite(t) or t <= 0:
                raise InvalidInputError("torque", "every limit must be positive and finite", t)
    return tuple(tuple(r) for r in rows)


# --------------------------------------------------------------------------- convex pieces


def _cross(o: FloatArray, a: FloatArray, b: FloatArray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _convex(poly: FloatArray, eps: float = 1e-12) -> bool:
    n = poly.shape[0]
    return all(_cross(poly[i], poly[(i + 1) % n], poly[(i + 2) % n]) > -eps for i in range(n))


def convex_pieces(vertices: FloatArray) -> list[list[int]]:
    """Convex pieces (vertex index lists, CCW) whose union is the simple CCW polygon.

    A convex polygon is one piece.  Otherwise ear clipping triangulates it and neighbouring
    pieces are merged across their shared diagonal while the union stays convex
    (Hertel-Mehlhorn: at most four times the optimal number of pieces).
    """
    v = np.asarray(vertices, dtype=float)
    n = v.shape[0]
    scale = float(np.max(np.ptp(v, axis=0)))
    eps = 1e-12 * scale * scale
    if _convex(v, eps):
        return [list(range(n))]
    idx = list(range(n))
    tris: list[list[int]] = []
    guard = 0
    while len(idx) > 3 and guard < 10 * n * n:
        guard += 1
        m = len(idx)
        for k in range(m):
            a, b, c = idx[(k - 1) % m], idx[k], idx[(k + 1) % m]
            if _cross(v[a], v[b], v[c]) <= eps:
                continue  # reflex or flat corner: no ear
            inside = False
            for o in idx:
                if o in (a, b, c):
                    continue
                p = v[o]
                if (
                    _cross(v[a], v[b], p) >= -eps
                    and _cross(v[b], v[c], p) >= -eps
                    and _cross(v[c], v[a], p) >= -eps
                ):
                    inside = True
                    break
            if not inside:
                tris.append([a, b, c])
                idx.pop(k)
                break
        else:  # pragma: no cover - a simple polygon always has an ear
            raise GraspSimulationError("could not cut the part into convex pieces")
    tris.append(idx)
    pieces = [list(t) for t in tris]
    merged = True
    while merged:
        merged = False
        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                union = _merge(pieces[i], pieces[j])
                if union is not None and _convex(v[union], eps):
                    pieces[i] = union
                    pieces.pop(j)
                    merged = True
                    break
            if merged:
                break
    return pieces


def _merge(p: list[int], q: list[int]) -> list[int] | None:
    """The union of two CCW pieces sharing exactly one edge (``a -> b`` in p, ``b -> a`` in q)."""
    for i in range(len(p)):
        a, b = p[i], p[(i + 1) % len(p)]
        for j in range(len(q)):
            if q[j] == b and q[(j + 1) % len(q)] == a:
                # p from b around to a, then q's vertices strictly between a and b
                out = [p[(i + 1 + k) % len(p)] for k in range(len(p))]  # b ... a
                rest = [q[(j + 2 + k) % len(q)] for k in range(len(q) - 2)]  # after a ... before b
                return out + rest
    return None


# --------------------------------------------------------------------------- the model


def _quat_z(angle: float) -> str:
    return f"{math.cos(angle / 2):.17g} 0 0 {math.sin(angle / 2):.17g}"


def _vec(*values: float) -> str:
    return " ".join(f"{x:.17g}" for x in values)


def finger_groups(hand: Hand) -> list[int]:
    """A collision group per finger: fingers that share a base point share a group.

    Fingers of one group are taken to sit side by side out of the plane (as the two fingers
    on one side of a three-finger gripper do) and never collide with each other; fingers of
    different groups share the plane and do.
    """
    bases: list[tuple[float, float]] = []
    out = []
    tol = 1e-9 * hand.scale
    for finger in hand.fingers:
        for g, b in enumerate(bases):
            if math.dist(b, finger.base) <= tol:
                out.append(g)
                break
        else:
            bases.append(finger.base)
            out.append(len(bases) - 1)
    return out


@dataclass(frozen=True)
class _Model:
    xml: str
    hand_geoms: dict[str, tuple[int | None, int | None]]
    part_geoms: tuple[str, ...]
    joint_names: tuple[tuple[str, ...], ...]
    radius: float


def build_mjcf(
    hand: Hand,
    obj: ObjectModel,
    friction: float,
    torque: tuple[tuple[float, ...], ...],
    settings: PhysicsSettings,
) -> _Model:
    """The MJCF text of the hand, the part (at the origin) and the servos."""
    s = settings
    hz = s.thickness / 2
    solref = _vec(*s.solref)
    solimp = _vec(*s.solimp)
    fr = f"{friction:.17g} 0.005 0.0001"
    lines = [
        '<mujoco model="graspose">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{s.timestep:.17g}" gravity="0 0 0" cone="elliptic"'
        f' impratio="{s.impratio:.17g}" solver="Newton" iterations="100" tolerance="1e-12"'
        f' noslip_iterations="{s.noslip_iterations}" integrator="implicitfast">',
        # multi-point contacts between flat faces (the default from MuJoCo 3.2 on)
        '    <flag multiccd="enable"/>',
        "  </option>",
        "  <default>",
        f'    <geom condim="3" friction="{fr}" solref="{solref}" solimp="{solimp}"/>',
        f'    <joint solreflimit="{solref}" solimplimit="{solimp}"/>',
        "  </default>",
        "  <asset>",
    ]
    verts = obj.vertex_array
    pieces = convex_pieces(verts)
    areas = []
    for k, piece in enumerate(pieces):
        pv = verts[piece]
        x, y = pv[:, 0], pv[:, 1]
        areas.append(0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))
        pts = [(px, py, z) for z in (-hz / 2, hz / 2) for px, py in pv.tolist()]
        lines.append(f'    <mesh name="piece{k}" vertex="{_vec(*[c for p in pts for c in p])}"/>')
    lines += ["  </asset>", "  <worldbody>"]
    # palm: a fixed box behind the face start -> end
    p0 = np.asarray(hand.palm.start, dtype=float)
    p1 = np.asarray(hand.palm.end, dtype=float)
    d = p1 - p0
    length = float(np.linalg.norm(d))
    u = d / length
    n = np.array([-u[1], u[0]])
    centre = (p0 + p1) / 2 - n * hand.palm.width / 2
    hand_geoms: dict[str, tuple[int | None, int | None]] = {"palm": (None, None)}
    lines.append(
        f'    <geom name="palm" type="box" pos="{_vec(centre[0], centre[1], 0.0)}"'
        f' quat="{_quat_z(math.atan2(u[1], u[0]))}"'
        f' size="{_vec(length / 2, hand.palm.width / 2, hz)}" contype="0" conaffinity="1"/>'
    )
    group = finger_groups(hand)
    all_groups = sum(1 << (g + 1) for g in set(group))
    joint_names: list[tuple[str, ...]] = []
    for f, finger in enumerate(hand.fingers):
        names = []
        indent = "    "
        for i, (link, (lo, hi)) in enumerate(zip(finger.links, finger.joint_limits, strict=True)):
            if i == 0:
                pos = _vec(finger.base[0], finger.base[1], 0.0)
                lines.append(
                    f'{indent}<body name="f{f}l{i}" pos="{pos}"'
                    f' quat="{_quat_z(finger.base_angle)}">'
                )
            else:
                prev = finger.links[i - 1].length
                lines.append(f'{indent}<body name="f{f}l{i}" pos="{_vec(prev, 0.0, 0.0)}">')
            jname = f"f{f}j{i}"
            names.append(jname)
            lines.append(
                f'{indent}  <joint name="{jname}" type="hinge" axis="0 0 {finger.flex}"'
                f' range="{_vec(lo, hi)}" limited="true" damping="{s.joint_damping:.17g}"'
                f' armature="{s.armature:.17g}"/>'
            )
            gname = f"f{f}g{i}"
            hand_geoms[gname] = (f, i)
            lines.append(
                f'{indent}  <geom name="{gname}" type="box"'
                f' pos="{_vec(link.length / 2, -finger.flex * link.width / 2, 0.0)}"'
                f' size="{_vec(link.length / 2, link.width / 2, hz)}"'
                f' mass="{s.link_mass:.17g}" contype="{1 << (group[f] + 1)}"'
                f' conaffinity="{1 | (all_groups & ~(1 << (group[f] + 1)))}"/>'
            )
            indent += "  "
        for _ in finger.links:
            indent = indent[:-2]
            lines.append(f"{indent}</body>")
        joint_names.append(tuple(names))
    # the part: its body frame is the object frame (at the origin; qpos places it)
    radius = float(np.max(np.linalg.norm(verts, axis=1)))
    total = sum(areas)
    rot_damp = s.table_damping * radius * radius
    lines.append('    <body name="part">')
    lines.append(
        f'      <joint name="part_x" type="slide" axis="1 0 0" damping="{s.table_damping}"/>'
    )
    lines.append(
        f'      <joint name="part_y" type="slide" axis="0 1 0" damping="{s.table_damping}"/>'
    )
    lines.append(
        f'      <joint name="part_t" type="hinge" axis="0 0 1" damping="{rot_damp:.17g}"/>'
    )
    part_geoms = []
    for k, area in enumerate(areas):
        mass = s.part_mass * area / total
        part_geoms.append(f"part{k}")
        lines.append(
            f'      <geom name="part{k}" type="mesh" mesh="piece{k}" mass="{mass:.17g}"'
            ' contype="1" conaffinity="0"/>'
        )
    lines += ["    </body>", "  </worldbody>", "  <actuator>"]
    for f, jnames in enumerate(joint_names):
        for i, jname in enumerate(jnames):
            tau = torque[f][i]
            kv = s.servo_gain * tau / s.closing_speed
            lines.append(
                f'    <velocity name="m{jname}" joint="{jname}" kv="{kv:.17g}"'
                f' forcerange="{_vec(-tau, tau)}" forcelimited="true"/>'
            )
    lines += ["  </actuator>", "</mujoco>"]
    return _Model(
        xml="\n".join(lines),
        hand_geoms=hand_geoms,
        part_geoms=tuple(part_geoms),
        joint_names=tuple(joint_names),
        radius=radius,
    )


# --------------------------------------------------------------------------- simulation


def _open_overlap(hand: Hand, obj: ObjectModel, pose: Pose) -> str | None:
    polygon = world_from_object(obj.vertex_array, pose.as_array())
    geo = hand_geometry(hand, open_angles(hand))
    hit = bodies_overlap(polygon, geo.corners, inset=1e-8 * hand.scale)
    if not np.any(hit):
        return None
    body = int(np.argmax(hit))
    if body == 0:
        return "palm"
    return f"finger {int(geo.body_finger[body])} link {int(geo.body_link[body])}"


def simulate_physics_grasp(
    hand: Hand,
    obj: ObjectModel,
    pose: Pose,
    *,
    friction: float = 0.5,
    torque: TorqueSpec = 0.2,
    joint_noise: float = 0.0,
    seed: int | np.random.Generator | None = 0,
    settings: PhysicsSettings | None = None,
) -> PhysicsGrasp:
    """Close ``hand`` (all joints at once, torque-limited) on ``obj`` starting at ``pose``.

    Parameters
    ----------
    hand, obj : Hand, ObjectModel
    pose : Pose
        The part's start pose (palm frame) in the open hand (every joint at its lower limit).
    friction : float
        Coulomb friction coefficient between the hand and the part.
    torque : float, list of float, or list of list of float
        Torque limit (N m): one for every joint, one per joint (fingers in order), or one
        list per finger.
    joint_noise : float
        Standard deviation (rad) of Gaussian noise added to the reported angles (and declared
        in ``options.joint_noise``); noisy angles stay within 3 sigma of the limits.
    seed : int, Generator or None
        The noise's random source.
    settings : PhysicsSettings, optional

    Raises
    ------
    GraspSimulationError
        When the open hand already overlaps the part, the grasp does not settle within the time
        limit, the engine diverges, or the part escapes the hand (flies off, or ends touching
        nothing).
    PhysicsUnavailableError
        When MuJoCo is not installed.
    """
    mj = _mujoco()
    s = settings or PhysicsSettings()
    t_wall = time.perf_counter()
    if not (math.isfinite(friction) and friction > 0):
        raise InvalidInputError("friction", "must be positive and finite", friction)
    if not (math.isfinite(joint_noise) and joint_noise >= 0):
        raise InvalidInputError("joint_noise", "must be >= 0 and finite", joint_noise)
    taus = torque_table(hand, torque)
    where = _open_overlap(hand, obj, pose)
    if where is not None:
        raise PhysicsSimulationError(
            "overlap",
            f"the open hand already overlaps the part ({where}): start the part clear of the hand",
        )
    built = build_mjcf(hand, obj, friction, taus, s)
    try:
        model = mj.MjModel.from_xml_string(built.xml)
    except ValueError as exc:  # pragma: no cover - our own XML
        raise GraspSimulationError(f"MuJoCo refused the model: {exc}") from exc
    data = mj.MjData(model)

    def jid(name: str) -> int:
        return int(mj.mj_name2id(model, mj.mjtObj.mjOBJ_JOINT, name))

    hinge_q = [[int(model.jnt_qposadr[jid(n)]) for n in names] for names in built.joint_names]
    part_q = [int(model.jnt_qposadr[jid(n)]) for n in ("part_x", "part_y", "part_t")]
    part_v = [int(model.jnt_dofadr[jid(n)]) for n in ("part_x", "part_y", "part_t")]
    for f, finger in enumerate(hand.fingers):
        for i, (lo, _hi) in enumerate(finger.joint_limits):
            data.qpos[hinge_q[f][i]] = lo
    data.qpos[part_q] = [pose.x, pose.y, pose.theta]
    data.ctrl[:] = s.closing_speed
    mj.mj_forward(model, data)
    part_body = int(mj.mj_name2id(model, mj.mjtObj.mjOBJ_BODY, "part"))
    geom_of: dict[int, tuple[int | None, int | None]] = {
        int(mj.mj_name2id(model, mj.mjtObj.mjOBJ_GEOM, g)): fl for g, fl in built.hand_geoms.items()
    }
    part_ids = {int(mj.mj_name2id(model, mj.mjtObj.mjOBJ_GEOM, g)) for g in built.part_geoms}
    scale = hand.scale
    if data.ncon and float(np.min(data.contact.dist[: data.ncon])) < -1e-6 * scale:
        raise PhysicsSimulationError(
            "overlap", "the open hand already overlaps the part (engine contact)"
        )

    # weights turning qvel into comparable speeds (rad/s, and m/s over the hand's size)
    weight = np.ones(model.nv)
    weight[part_v[0]] = weight[part_v[1]] = 1.0 / scale
    palm_mid = (np.asarray(hand.palm.start) + np.asarray(hand.palm.end)) / 2
    escape = s.escape_factor * scale + built.radius
    need_quiet = max(1, math.ceil(s.settle_time / (s.check_every * s.timestep)))
    quiet = 0
    max_pen = 0.0
    speed = math.inf
    settled = False
    while data.time < s.time_limit:
        mj.mj_step(model, data, nstep=s.check_every)
        if not np.all(np.isfinite(data.qpos)) or data.warning[mj.mjtWarning.mjWARN_BADQACC].number:
            raise PhysicsSimulationError(
                "diverged", f"the engine diverged at t = {data.time:.3f} s"
            )
        if data.ncon:
            max_pen = max(max_pen, -float(np.min(data.contact.dist[: data.ncon])))
        xy = data.qpos[part_q[:2]]
        if float(np.hypot(*(xy - palm_mid))) > escape:
            raise PhysicsSimulationError(
                "escaped",
                f"the part escaped the hand at t = {data.time:.3f} s "
                f"(its origin is {float(np.hypot(*(xy - palm_mid))):.3f} m from the palm)",
            )
        speed = float(np.max(np.abs(data.qvel) * weight))
        quiet = quiet + 1 if speed < s.settle_speed else 0
        if quiet >= need_quiet:
            settled = True
            break
    if not settled:
        raise PhysicsSimulationError(
            "unsettled",
            f"the grasp did not settle within {s.time_limit:g} s of simulated time "
            f"(speed {speed:.2e} > {s.settle_speed:g})",
        )

    raw = tuple(tuple(float(data.qpos[a]) for a in row) for row in hinge_q)
    clamped = tuple(
        tuple(min(max(q, lo), hi) for q, (lo, hi) in zip(row, f.joint_limits, strict=True))
        for row, f in zip(raw, hand.fingers, strict=True)
    )
    flags = tuple(
        tuple(bool(q < hi - s.limit_eps) for q, (_lo, hi) in zip(row, f.joint_limits, strict=True))
        for row, f in zip(raw, hand.fingers, strict=True)
    )
    # The part's pose: its body frame is the object frame, so the body's position is the
    # pose's translation and its orientation (a quaternion about z) the pose's angle, taken
    # on the branch of the hinge's travel from the start (unwrapped, not folded to (-pi, pi]).
    xpos = data.xpos[part_body]
    w, _, _, qz = (float(c) for c in data.xquat[part_body])
    theta_body = 2.0 * math.atan2(qz, w)
    turn = float(data.qpos[part_q[2]]) - pose.theta
    theta = theta_body + 2 * math.pi * round((pose.theta + turn - theta_body) / (2 * math.pi))
    final = Pose(float(xpos[0]), float(xpos[1]), theta)
    contacts, touches = _read_contacts(mj, model, data, hand, obj, final, raw, geom_of, part_ids)
    if not contacts:
        raise PhysicsSimulationError(
            "escaped",
            "the part escaped the hand: it ends touching nothing (the hand closed past it)",
        )
    final_pen = max(0.0, max(c.depth for c in contacts))
    angles_out = [list(r) for r in clamped]
    if joint_noise > 0:
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        angles_out = []
        for finger, row in zip(hand.fingers, clamped, strict=True):
            noisy = []
            for (lo, hi), q in zip(finger.joint_limits, row, strict=True):
                value = q + float(rng.normal(0.0, joint_noise))
                noisy.append(min(max(value, lo - 3 * joint_noise), hi + 3 * joint_noise))
            angles_out.append(noisy)
    request: dict[str, Any] = {
        "hand": hand_to_dict(hand),
        "objects": [object_to_dict(obj)],
        "joint_angles": angles_out,
        "torque_flags": [list(r) for r in flags],
        "options": {"joint_noise": joint_noise, "closing": "simultaneous"},
    }
    return PhysicsGrasp(
        request=request,
        joint_angles=clamped,
        raw_joint_angles=raw,
        torque_flags=flags,
        start_pose=pose,
        final_pose=final,
        slide=math.hypot(final.x - pose.x, final.y - pose.y),
        turn=abs(turn),
        contacts=tuple(contacts),
        finger_touches=tuple(touches),
        max_penetration=max(max_pen, final_pen),
        final_penetration=final_pen,
        sim_time=float(data.time),
        wall_time=time.perf_counter() - t_wall,
        friction=friction,
        torque=taus,
    )


def _read_contacts(
    mj: ModuleType,
    model: Any,
    data: Any,
    hand: Hand,
    obj: ObjectModel,
    pose: Pose,
    angles: Sequence[Sequence[float]],
    geom_of: dict[int, tuple[int | None, int | None]],
    part_ids: set[int],
) -> tuple[list[PhysicsContact], list[tuple[int, int, int, int]]]:
    """The engine's hand-part contacts, each matched to an object vertex or a body corner,
    and the (finger, link, finger, link) pairs of fingers touching each other.

    The engine may report one point twice (multi-point convex collision); such duplicates
    (same hand body, points within 1e-9 of the hand's size) are merged, their forces added.
    """
    geo = hand_geometry(hand, angles)
    polygon = world_from_object(obj.vertex_array, pose.as_array())
    tol = 1e-3 * hand.scale
    same = 1e-9 * hand.scale
    out: list[PhysicsContact] = []
    touches: set[tuple[int, int, int, int]] = set()
    wrench = np.zeros(6)
    for k in range(data.ncon):
        con = data.contact[k]
        g1, g2 = int(con.geom[0]), int(con.geom[1])
        if g1 in part_ids and g2 in geom_of:
            hand_geom, sign = g2, -1.0
        elif g2 in part_ids and g1 in geom_of:
            hand_geom, sign = g1, 1.0
        else:  # two fingers
            (f1, l1), (f2, l2) = geom_of[g1], geom_of[g2]
            if f1 is not None and l1 is not None and f2 is not None and l2 is not None:
                touches.add((f1, l1, f2, l2) if f1 < f2 else (f2, l2, f1, l1))
            continue
        finger, link = geom_of[hand_geom]
        frame = np.asarray(con.frame)
        normal = sign * frame[:2]
        nn = float(np.linalg.norm(normal))
        normal = normal / nn if nn > 0 else normal
        mj.mj_contactForce(model, data, k, wrench)
        p = np.asarray(con.pos[:2], dtype=float)
        dup = next(
            (
                i
                for i, c in enumerate(out)
                if c.finger == finger
                and c.link == link
                and math.hypot(c.point[0] - p[0], c.point[1] - p[1]) <= same
            ),
            None,
        )
        if dup is not None:
            c = out[dup]
            out[dup] = replace(c, force=c.force + float(wrench[0]), depth=max(c.depth, -con.dist))
            continue
        body = 0 if finger is None else int(geo.finger_bodies[finger][link])
        out.append(
            PhysicsContact(
                finger=finger,
                link=link,
                contact=classify_contact(geo, body, polygon, p, tol),
                point=(float(p[0]), float(p[1])),
                normal=(float(normal[0]), float(normal[1])),
                depth=-float(con.dist),
                force=float(wrench[0]),
            )
        )
    return out, sorted(touches)


def classify_contact(
    geo: HandGeometry, body: int, polygon: FloatArray, point: FloatArray, tol: float
) -> Contact | None:
    """The graspose contact an engine contact point stands for, or ``None``.

    At an object vertex (within ``tol``): the vertex on the nearest edge of the body.  Else at
    a body corner: the corner on the nearest object edge.
    """
    corners = geo.corners[body]
    dv = np.linalg.norm(polygon - point, axis=1)
    dc = np.linalg.norm(corners - point, axis=1)
    v, c = int(np.argmin(dv)), int(np.argmin(dc))
    if dv[v] <= tol and dv[v] <= dc[c]:
        ends = np.roll(corners, -1, axis=0)
        dist = point_segment_distance(np.broadcast_to(polygon[v], (4, 2)), corners, ends)
        return body_contact(geo, body, v, int(np.argmin(dist)), None, None)
    if dc[c] <= tol:
        nxt = np.roll(polygon, -1, axis=0)
        n_e = polygon.shape[0]
        dist = point_segment_distance(np.broadcast_to(corners[c], (n_e, 2)), polygon, nxt)
        return body_contact(geo, body, None, None, c, int(np.argmin(dist)))
    return None


def contact_jacobian(grasp: PhysicsGrasp, scale: float) -> FloatArray:
    """Rows (C, 3) ``[n_x, n_y, (r x n) / scale]`` of the engine's final contacts.

    ``n`` is the contact normal (hand into part) and ``r`` the contact point relative to the
    part's origin: a part motion ``(dx, dy, dtheta)`` changes the contact's gap by
    ``n . (dx, dy) + (r x n) dtheta``.  The rotation column is divided by ``scale`` (the
    hand's size) so that the columns compare.
    """
    t = np.array([grasp.final_pose.x, grasp.final_pose.y])
    rows = []
    for c in grasp.contacts:
        n = np.asarray(c.normal)
        r = np.asarray(c.point) - t
        rows.append([n[0], n[1], (r[0] * n[1] - r[1] * n[0]) / scale])
    return np.asarray(rows, dtype=float).reshape(-1, 3)


def conditioning(jac: FloatArray) -> float:
    """Smallest over largest singular value (0 with fewer than three rows)."""
    if jac.shape[0] < 3:
        return 0.0
    sv = np.linalg.svd(jac, compute_uv=False)
    return float(sv[2] / sv[0]) if sv[0] > 0 else 0.0


def is_determinate(grasp: PhysicsGrasp, hand: Hand) -> bool:
    """Whether the engine's contacts give three independent constraints on the part's pose."""
    return conditioning(contact_jacobian(grasp, hand.scale)) > DETERMINATE_COND
