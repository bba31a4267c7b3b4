"""An independent reference move-until-contact grasp simulator for the tests.

This module shares no code with :mod:`graspose`: it re-implements the conventions of the
technical brief (DESIGN.md §2) from their text, with shapely for the geometry and a
Lipschitz-certified scan plus bisection for the first touch (no closed-form sweep). The
solver's tests use it to produce evidence the solver did not generate itself.

First touch
-----------
A joint's range is scanned in :data:`SCAN_STEPS` steps with shapely distances from its moving
link bodies to the object. No point of those bodies moves farther than ``R * dq`` (``R`` the
largest distance from the joint to a body corner), so a step whose end distances sum to more
than ``R * dq`` cannot hold a touch; any other step is cut into :data:`REFINE_STEPS` and looked
at again, down to :data:`CERTIFY_MIN_WIDTH` (a touch-and-release inside a narrower step would
need a feature thinner than ~0.1 µm). The first step that ends inside the object is then cut
the same way (a 16-way bisection) until it is at most :data:`BISECT_TOL` wide, and the joint
stops on its free side: ~1e-12 m short of the touch, never inside.

Conventions (palm frame, SI units, radians)
-------------------------------------------
* Palm ``{start, end, width}``: contact face start→end, inner normal = left normal of
  (end − start), body = the rectangle behind the face, ``width`` deep.
* Finger ``{name, base, base_angle, flex, links: [{length, width}], joint_limits}``: link ``i``
  points along ``base_angle + flex * (q_1 + … + q_i)``, starts where link ``i − 1`` ends (link 1
  at ``base``); its contact face is the joint-to-joint segment, its inner normal the link's left
  normal times ``flex``, its body the rectangle on the outer side of the face, ``width`` deep.
* Object: counter-clockwise simple polygon; pose ``(x, y, theta)`` maps ``p`` to
  ``R(theta) p + (x, y)``.
* Sequential move-until-contact: from the open hand (all joints at their lower limits) each
  finger closes joint by joint, proximal to distal; joint ``j`` turns toward its upper limit
  carrying links ``j..n`` and stops at the first touch between one of those bodies and the object
  (flag ``True``) or at its upper limit (flag ``False``). The object does not move; fingers do not
  collide with one another or with the palm.

Body features are numbered the same way for every body. Corners: 0 = proximal inner (a
knuckle; the palm's ``start``), 1 = distal inner (a fingertip's inner corner; the palm's
``end``), 2 = distal outer, 3 = proximal outer. Edges: ``k`` runs from corner ``k`` to corner
``k + 1``: 0 = the contact face, 1 = the distal end cap, 2 = the outer side, 3 = the proximal
end cap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.polygon import orient

FloatArray = NDArray[np.float64]

#: Final angular resolution of the first-touch bisection (rad).
BISECT_TOL = 1e-11
#: Steps of the first scan over a joint's range.
SCAN_STEPS = 256
#: Sub-steps when an interval of the scan is refined.
REFINE_STEPS = 16
#: Below this width (rad) an interval is no longer refined to rule out a touch-and-release.
CERTIFY_MIN_WIDTH = 1e-6
#: A hand body and the object closer than this (m) touch (a bisected stop leaves ~1e-12 m).
CONTACT_TOL = 1e-9
#: The open hand may not overlap the object deeper than this (m).
OVERLAP_TOL = 1e-9

BodyId = Literal["palm"] | tuple[int, int]


class RefSimError(ValueError):
    """The reference simulator cannot close this hand on this placement."""


@dataclass(frozen=True)
class RefContact:
    """One touching pair at the final configuration.

    Attributes
    ----------
    body : "palm" or (finger, link)
        The hand body (0-based finger and link indices).
    kind : {"VE", "EV"}
        ``"VE"``: object vertex ``vertex`` on body edge ``body_feature``; ``"EV"``: body corner
        ``body_feature`` on object edge ``edge`` (from vertex ``edge`` to ``edge + 1``).
    vertex, edge : int or None
        The object feature (the other one is None).
    body_feature : int
        Body edge (VE) or body corner (EV) index, numbered as in the module docstring.
    point : tuple of float
        The contact point in the palm frame.
    normal : tuple of float
        Unit contact normal in the palm frame (the body edge's outward normal for VE, the
        object edge's outward normal for EV).
    gap : float
        Distance between the two features (m), ``<= CONTACT_TOL``.
    """

    body: BodyId
    kind: Literal["VE", "EV"]
    vertex: int | None
    edge: int | None
    body_feature: int
    point: tuple[float, float]
    normal: tuple[float, float]
    gap: float

    @property
    def on_inner_feature(self) -> bool:
        """Whether the hand side is a contact face (VE) or one of its end points (EV)."""
        return self.body_feature == 0 if self.kind == "VE" else self.body_feature in (0, 1)


@dataclass(frozen=True)
class RefGrasp:
    """The reading of a simulated grasp and what touches at the end.

    Attributes
    ----------
    joint_angles : list of list of float
        ``joint_angles[f][j]`` (rad).
    torque_flags : list of list of bool
        ``True``: the joint stopped at a touch; ``False``: it reached its upper limit.
    contacts : list of RefContact
        Every touching feature pair at the final configuration.
    palm_contact : bool
        Whether the palm body touches the object at the end.
    link_contacts : list of list of bool
        Whether each link body touches the object at the end.
    blockers : list of list of list of (int, int)
        For each joint, the (finger, link) bodies touching when it stopped (empty for a joint
        that reached its limit). A blocker may have been carried off the object by a later
        joint, so it need not appear in ``contacts``.
    stop_margins : list of list of float
        For a ``True`` joint, ``hi − q``; for a ``False`` joint, the distance (m) from its moving
        bodies to the object when it reached its limit. Small values mark a fragile reading.
    """

    joint_angles: list[list[float]]
    torque_flags: list[list[bool]]
    contacts: list[RefContact]
    palm_contact: bool
    link_contacts: list[list[bool]]
    blockers: list[list[list[tuple[int, int]]]] = field(default_factory=list)
    stop_margins: list[list[float]] = field(default_factory=list)

    @property
    def kinds(self) -> set[str]:
        """The contact kinds present (``"VE"``, ``"EV"``)."""
        return {c.kind for c in self.contacts}


@dataclass(frozen=True)
class RefCase:
    """A random determinate grasp and its ready request.

    Attributes
    ----------
    hand, obj : dict
        Wire-format hand and object (the object has an ``"id"``).
    pose : tuple of float
        The true pose ``(x, y, theta)``.
    grasp : RefGrasp
        The simulated reading.
    request : dict
        A ``POST /v1/poses`` body for this reading.
    resting : bool
        Whether the object was placed resting on the palm face.
    shape : str
        The object family (``"convex"``, ``"L"``, ``"notched"``, ``"star"``).
    rank : int
        :func:`contact_rank` at the final configuration (3).
    """

    hand: dict[str, Any]
    obj: dict[str, Any]
    pose: tuple[float, float, float]
    grasp: RefGrasp
    request: dict[str, Any]
    resting: bool
    shape: str
    rank: int


class RefCaseList(list[RefCase]):
    """The cases of :func:`random_grasps`, with the count of rejected tries by reason."""

    def __init__(self) -> None:
        super().__init__()
        self.tries = 0
        self.rejected: dict[str, int] = {}

    def reject(self, reason: str) -> None:
        """Count one rejected try."""
        self.rejected[reason] = self.rejected.get(reason, 0) + 1


# ----------------------------------------------------------------------------- kinematics


def _unit(phi: FloatArray | float) -> FloatArray:
    return np.stack([np.cos(phi), np.sin(phi)], axis=-1)


def _left(u: FloatArray) -> FloatArray:
    return np.stack([-u[..., 1], u[..., 0]], axis=-1)


@dataclass(frozen=True)
class _Finger:
    base: FloatArray
    base_angle: float
    flex: float
    length: FloatArray
    width: FloatArray
    lo: FloatArray
    hi: FloatArray

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> _Finger:
        flex = float(d["flex"])
        if flex not in (1.0, -1.0):
            raise RefSimError(f"flex must be +1 or -1, got {d['flex']!r}")
        limits = np.asarray(d["joint_limits"], dtype=float).reshape(-1, 2)
        links = d["links"]
        if len(links) != len(limits) or not links:
            raise RefSimError("a finger needs one [lo, hi] per link and at least one link")
        return cls(
            base=np.asarray(d["base"], dtype=float),
            base_angle=float(d["base_angle"]),
            flex=flex,
            length=np.array([float(k["length"]) for k in links]),
            width=np.array([float(k["width"]) for k in links]),
            lo=limits[:, 0].copy(),
            hi=limits[:, 1].copy(),
        )

    @property
    def n(self) -> int:
        return len(self.length)

    def joints(self, q: FloatArray) -> FloatArray:
        """Joint positions ``(n + 1, 2)``: joint ``j`` at row ``j``, the tip at row ``n``."""
        phi = self.base_angle + self.flex * np.cumsum(q)
        steps = _unit(phi) * self.length[:, None]
        return np.vstack([self.base, self.base + np.cumsum(steps, axis=0)])

    def corners(self, q: FloatArray) -> FloatArray:
        """Link body corners ``(n, 4, 2)`` for joint angles ``q``."""
        out: FloatArray = self.moving_corners(0, np.zeros(0), np.array([q[0]]), q[1:])[0]
        return out

    def moving_corners(
        self, j: int, prefix: FloatArray, qs: FloatArray, suffix: FloatArray | None = None
    ) -> FloatArray:
        """Corners ``(K, n − j, 4, 2)`` of links ``j..n−1`` for ``K`` values of joint ``j``.

        ``prefix`` holds joints ``0..j−1``; ``suffix`` joints ``j+1..`` (default: lower limits).
        """
        if suffix is None:
            suffix = self.lo[j + 1 :]
        origin = self.joints(np.concatenate([prefix, np.zeros(self.n - j)]))[j]
        offs = np.concatenate([[0.0], np.cumsum(suffix)])
        phi = self.base_angle + self.flex * (
            float(np.sum(prefix)) + qs[:, None] + offs[None, :]
        )  # (K, m)
        u = _unit(phi)  # (K, m, 2)
        seg = u * self.length[j:, None]
        ends = origin + np.cumsum(seg, axis=1)
        starts = ends - seg
        back = -self.flex * _left(u) * self.width[j:, None]
        return np.stack([starts, ends, ends + back, starts + back], axis=2)


@dataclass(frozen=True)
class _Hand:
    palm: FloatArray  # (4, 2) palm body corners
    fingers: list[_Finger]

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> _Hand:
        p = d["palm"]
        s = np.asarray(p["start"], dtype=float)
        e = np.asarray(p["end"], dtype=float)
        length = float(np.linalg.norm(e - s))
        if length <= 0:
            raise RefSimError("palm face has zero length")
        n_in = _left((e - s) / length)
        back = -n_in * float(p["width"])
        return cls(
            palm=np.array([s, e, e + back, s + back]),
            fingers=[_Finger.from_dict(f) for f in d["fingers"]],
        )

    def bodies(self, angles: list[list[float]]) -> list[tuple[BodyId, FloatArray]]:
        out: list[tuple[BodyId, FloatArray]] = [("palm", self.palm)]
        for f, (finger, q) in enumerate(zip(self.fingers, angles, strict=True)):
            for i, c in enumerate(finger.corners(np.asarray(q, dtype=float))):
                out.append(((f, i), c))
        return out


def _world_vertices(obj: dict[str, Any], pose: tuple[float, float, float]) -> FloatArray:
    v = np.asarray(obj["vertices"], dtype=float)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out: FloatArray = v @ np.array([[c, s], [-s, c]]) + np.array([pose[0], pose[1]])
    return out


def _object_polygon(world: FloatArray) -> shapely.Polygon:
    poly = shapely.Polygon(world)
    if not poly.is_valid:
        raise RefSimError("object polygon is not simple")
    if not poly.exterior.is_ccw:
        raise RefSimError("object polygon is not counter-clockwise")
    return poly


# ----------------------------------------------------------------------------- first touch


class _Sweep:
    """Distance from the moving links of one joint to the object, and its first touch."""

    def __init__(self, finger: _Finger, j: int, prefix: FloatArray, poly: shapely.Polygon) -> None:
        self.poly = poly
        self.lo = float(finger.lo[j])
        self.flex = finger.flex
        self.origin = finger.joints(np.concatenate([prefix, finger.lo[j:]]))[j]
        # links j.. at the joint's lower limit, relative to the joint; turning the joint by dq
        # turns them rigidly by flex * dq about it
        self.rel = finger.moving_corners(j, prefix, np.array([self.lo]))[0] - self.origin
        # every point of the moving bodies travels at most R * dq when joint j turns by dq
        self.R = float(np.max(np.linalg.norm(self.rel, axis=-1))) * (1 + 1e-9) + 1e-15
        self.evaluations = 0

    def corners(self, qs: FloatArray) -> FloatArray:
        """Corners ``(K, m, 4, 2)`` of the moving links for joint values ``qs``."""
        a = self.flex * (np.asarray(qs, dtype=float) - self.lo)
        c, s = np.cos(a)[:, None, None], np.sin(a)[:, None, None]
        x, y = self.rel[..., 0], self.rel[..., 1]
        out: FloatArray = self.origin + np.stack([c * x - s * y, s * x + c * y], axis=-1)
        return out

    def distance(self, qs: FloatArray) -> FloatArray:
        corners = self.corners(qs)
        k, m = corners.shape[:2]
        polys = shapely.polygons(corners.reshape(k * m, 4, 2))
        self.evaluations += k * m
        d = np.asarray(shapely.distance(polys, self.poly), dtype=float)
        out: FloatArray = d.reshape(k, m).min(axis=1)
        return out

    def first_touch(self, lo: float, hi: float) -> tuple[float, bool]:
        """``(q, blocked)``: the joint's stop in ``[lo, hi]`` and whether a touch stopped it."""
        qs = np.linspace(lo, hi, SCAN_STEPS + 1)
        ds = self.distance(qs)
        if ds[0] == 0.0:
            return lo, True
        bracket = self._scan(qs, ds)
        if bracket is None:
            return hi, False
        return bracket[0], True

    def _scan(self, qs: FloatArray, ds: FloatArray) -> tuple[float, float] | None:
        for k in range(len(qs) - 1):
            a, b, da, db = qs[k], qs[k + 1], ds[k], ds[k + 1]
            if db == 0.0:
                if b - a <= BISECT_TOL:
                    return float(a), float(b)
                found = self._refine(a, b, da, db)
                assert found is not None  # b touches, so (a, b] holds a first touch
                return found
            if b - a <= CERTIFY_MIN_WIDTH or da + db > self.R * (b - a):
                continue  # no point of the bodies can reach the object inside (a, b)
            found = self._refine(a, b, da, db)
            if found is not None:
                return found
        return None

    def _refine(self, a: float, b: float, da: float, db: float) -> tuple[float, float] | None:
        qs = np.linspace(a, b, REFINE_STEPS + 1)
        ds = np.empty_like(qs)
        ds[0], ds[-1] = da, db
        ds[1:-1] = self.distance(qs[1:-1])
        return self._scan(qs, ds)


# ----------------------------------------------------------------------------- simulation


def _check_open_hand(hand: _Hand, poly: shapely.Polygon) -> None:
    open_angles = [list(f.lo) for f in hand.fingers]
    for body, corners in hand.bodies(open_angles):
        inner = shapely.Polygon(corners).buffer(-OVERLAP_TOL, join_style="mitre")
        if not inner.is_empty and inner.intersects(poly):
            raise RefSimError(f"the open hand's body {body} already overlaps the object")


def _point_segment_distances(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distances ``(P, S)`` from points ``p (P, 2)`` to segments ``a→b (S, 2)``."""
    ab = b - a  # (S, 2)
    ap = p[:, None, :] - a[None, :, :]  # (P, S, 2)
    t = np.clip(np.einsum("psk,sk->ps", ap, ab) / np.einsum("sk,sk->s", ab, ab), 0.0, 1.0)
    return np.asarray(np.linalg.norm(ap - t[..., None] * ab, axis=-1))


def _right_normals(ring: FloatArray) -> FloatArray:
    """Unit right normals of a ring's edges (outward for a counter-clockwise ring)."""
    d = np.roll(ring, -1, axis=0) - ring
    out: FloatArray = np.stack([d[:, 1], -d[:, 0]], axis=1) / np.linalg.norm(d, axis=1)[:, None]
    return out


def _outward_normals(corners: FloatArray) -> FloatArray:
    """Outward unit normals of the edges of a convex body, whatever its orientation."""
    nrm = _right_normals(corners)
    mid = 0.5 * (corners + np.roll(corners, -1, axis=0))
    centre = corners.mean(axis=0)
    flip = np.einsum("ij,ij->i", nrm, mid - centre) < 0
    nrm[flip] *= -1
    return nrm


def _feature_distances(corners: FloatArray, world: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Object-vertex × body-edge ``(V, 4)`` and body-corner × object-edge ``(4, E)`` distances."""
    ve = _point_segment_distances(world, corners, np.roll(corners, -1, axis=0))
    ev = _point_segment_distances(corners, world, np.roll(world, -1, axis=0))
    return ve, ev


def _contacts(
    bodies: list[tuple[BodyId, FloatArray]], world: FloatArray, poly: shapely.Polygon
) -> list[RefContact]:
    obj_normals = _right_normals(world)
    out: list[RefContact] = []
    for body, corners in bodies:
        if shapely.distance(shapely.Polygon(corners), poly) > CONTACT_TOL:
            continue
        body_normals = _outward_normals(corners)
        ve, ev = _feature_distances(corners, world)
        for v, k in zip(*np.nonzero(ve <= CONTACT_TOL), strict=True):
            p = world[v]
            out.append(
                RefContact(
                    body,
                    "VE",
                    int(v),
                    None,
                    int(k),
                    (float(p[0]), float(p[1])),
                    (float(body_normals[k, 0]), float(body_normals[k, 1])),
                    float(ve[v, k]),
                )
            )
        for c, e in zip(*np.nonzero(ev <= CONTACT_TOL), strict=True):
            p = corners[c]
            out.append(
                RefContact(
                    body,
                    "EV",
                    None,
                    int(e),
                    int(c),
                    (float(p[0]), float(p[1])),
                    (float(obj_normals[e, 0]), float(obj_normals[e, 1])),
                    float(ev[c, e]),
                )
            )
    return out


def simulate(
    hand: dict[str, Any], obj: dict[str, Any], pose: tuple[float, float, float]
) -> RefGrasp:
    """Close ``hand`` on ``obj`` placed at ``pose`` by sequential move-until-contact.

    Parameters
    ----------
    hand : dict
        Wire-format hand (``palm``, ``fingers``).
    obj : dict
        Wire-format object (``vertices``, counter-clockwise, object frame).
    pose : tuple of float
        ``(x, y, theta)`` of the object in the palm frame.

    Returns
    -------
    RefGrasp
        Joint angles (each stop bisected to :data:`BISECT_TOL` rad, on the free side of the
        touch), flags, and every touching pair at the end.

    Raises
    ------
    RefSimError
        If the open hand already overlaps the object, or the models are malformed.
    """
    h = _Hand.from_dict(hand)
    world = _world_vertices(obj, pose)
    poly = _object_polygon(world)
    shapely.prepare(poly)
    _check_open_hand(h, poly)
    angles: list[list[float]] = []
    flags: list[list[bool]] = []
    blockers: list[list[list[tuple[int, int]]]] = []
    margins: list[list[float]] = []
    for f, finger in enumerate(h.fingers):
        q = finger.lo.copy()
        f_flags: list[bool] = []
        f_block: list[list[tuple[int, int]]] = []
        f_marg: list[float] = []
        for j in range(finger.n):
            sweep = _Sweep(finger, j, q[:j].copy(), poly)
            q[j], blocked = sweep.first_touch(float(finger.lo[j]), float(finger.hi[j]))
            f_flags.append(blocked)
            corners = sweep.corners(np.array([q[j]]))[0]
            d_links = np.asarray(shapely.distance(shapely.polygons(corners), poly))
            if blocked:
                f_block.append([(f, j + i) for i, d in enumerate(d_links) if d <= CONTACT_TOL])
                f_marg.append(float(finger.hi[j] - q[j]))
            else:
                f_block.append([])
                f_marg.append(float(d_links.min()))
        angles.append([float(a) for a in q])
        flags.append(f_flags)
        blockers.append(f_block)
        margins.append(f_marg)
    contacts = _contacts(h.bodies(angles), world, poly)
    touched = {c.body for c in contacts}
    return RefGrasp(
        joint_angles=angles,
        torque_flags=flags,
        contacts=contacts,
        palm_contact="palm" in touched,
        link_contacts=[
            [(f, i) in touched for i in range(finger.n)] for f, finger in enumerate(h.fingers)
        ],
        blockers=blockers,
        stop_margins=margins,
    )


def contacts_at(
    hand: dict[str, Any],
    obj: dict[str, Any],
    pose: tuple[float, float, float],
    angles: list[list[float]],
) -> list[RefContact]:
    """Every touching feature pair with the hand at ``angles`` and the object at ``pose``."""
    world = _world_vertices(obj, pose)
    return _contacts(_Hand.from_dict(hand).bodies(angles), world, _object_polygon(world))


def max_penetration(
    hand: dict[str, Any],
    obj: dict[str, Any],
    pose: tuple[float, float, float],
    angles: list[list[float]],
) -> float:
    """How deep (m) the object enters any hand body at ``angles`` (0 when it does not).

    Every vertex of an overlap region lies on the boundary of the body or of the object (or
    both); its depth is its distance to the other boundary, and the result is the largest
    such depth (exact for a vertex or a corner pushed into an edge, the penetrations met
    here).
    """
    world = _world_vertices(obj, pose)
    poly = _object_polygon(world)
    depth = 0.0
    for _, corners in _Hand.from_dict(hand).bodies(angles):
        body = shapely.Polygon(corners)
        inter = body.intersection(poly)
        if inter.is_empty or inter.area == 0.0:
            continue
        pts = shapely.get_coordinates(inter)
        for p in pts:
            pt = shapely.Point(p)
            d = max(body.exterior.distance(pt), poly.exterior.distance(pt))
            depth = max(depth, d)
    return depth


def contact_rank(
    hand: dict[str, Any],
    obj: dict[str, Any],
    pose: tuple[float, float, float],
    angles: list[list[float]],
    rel_tol: float = 1e-6,
) -> int:
    """Number of independent contact constraints on the object's (x, y, theta).

    Each touching pair (see :func:`contacts_at`) contributes the row
    ``[n_x, n_y, (r × n) / L]`` with ``n`` its unit normal, ``r`` the contact point relative to
    the pose's origin and ``L`` the largest such ``|r|`` (a length scale, so the rank does not
    depend on units).

    Parameters
    ----------
    hand, obj : dict
        Wire-format models.
    pose : tuple of float
        The object's pose.
    angles : list of list of float
        The hand's joint angles.
    rel_tol : float
        Singular values below ``rel_tol`` times the largest count as zero.

    Returns
    -------
    int
        0 to 3; 3 means the contacts fix the pose ("determinate").
    """
    sv = contact_singular_values(hand, obj, pose, angles)
    if sv.size == 0 or sv[0] == 0.0:
        return 0
    return int(np.sum(sv > rel_tol * sv[0]))


def contact_singular_values(
    hand: dict[str, Any],
    obj: dict[str, Any],
    pose: tuple[float, float, float],
    angles: list[list[float]],
) -> FloatArray:
    """Singular values (descending) of the contact Jacobian of :func:`contact_rank`."""
    contacts = contacts_at(hand, obj, pose, angles)
    if not contacts:
        return np.zeros(0)
    return _jacobian_sv(contacts, pose)


def _jacobian_sv(contacts: list[RefContact], pose: tuple[float, float, float]) -> FloatArray:
    p = np.array([c.point for c in contacts]) - np.array([pose[0], pose[1]])
    n = np.array([c.normal for c in contacts])
    scale = max(float(np.max(np.linalg.norm(p, axis=1))), 1e-9)
    J = np.column_stack([n[:, 0], n[:, 1], (p[:, 0] * n[:, 1] - p[:, 1] * n[:, 0]) / scale])
    return np.asarray(np.linalg.svd(J, compute_uv=False), dtype=float)


def consistent(
    hand: dict[str, Any],
    obj: dict[str, Any],
    pose: tuple[float, float, float],
    reading_angles: list[list[float]],
    reading_flags: list[list[bool | None]],
    tol_angle: float = 1e-6,
) -> bool:
    """Whether the object at ``pose`` reproduces a reading under re-simulation.

    Parameters
    ----------
    hand, obj : dict
        Wire-format models.
    pose : tuple of float
        Candidate pose ``(x, y, theta)``.
    reading_angles : list of list of float
        The reading's joint angles.
    reading_flags : list of list of bool or None
        The reading's torque flags (``None`` = unknown, matches either).
    tol_angle : float
        Largest accepted difference per joint (rad).

    Returns
    -------
    bool
        ``True`` when every re-simulated angle is within ``tol_angle`` and every known flag is
        equal; ``False`` otherwise, also when the open hand overlaps the object at ``pose``.
        A joint that reaches its upper limit (within ``tol_angle``) just as it touches may
        report either flag, so its flag is not compared.
    """
    try:
        g = simulate(hand, obj, pose)
    except RefSimError:
        return False
    if len(g.joint_angles) != len(reading_angles):
        return False
    for finger, qs, rs, fs, rf in zip(
        hand["fingers"], g.joint_angles, reading_angles, g.torque_flags, reading_flags, strict=True
    ):
        if len(qs) != len(rs) or len(fs) != len(rf):
            return False
        if any(abs(a - b) > tol_angle for a, b in zip(qs, rs, strict=True)):
            return False
        for q, (_, hi), s, r in zip(qs, finger["joint_limits"], fs, rf, strict=True):
            if r is not None and r != s and abs(q - hi) > tol_angle:
                return False
    return True


# ----------------------------------------------------------------------------- random cases


def random_hand(rng: np.random.Generator, n_fingers: int, n_links: list[int]) -> dict[str, Any]:
    """A sane random hand: palm 6–12 cm, a left (flex −1) and a right (flex +1) finger.

    A third finger stands beside the left or the right one, a little toward the middle, and
    curls the same way. Links are 2–6 cm long and 0.8–1.5 cm wide; proximal limits are
    ``[−0.3..0, 1.6..2.0]``, the others ``[0, 1.6..2.0]``.
    """
    half = 0.5 * rng.uniform(0.06, 0.12)
    palm = {"start": [-half, 0.0], "end": [half, 0.0], "width": float(rng.uniform(0.01, 0.02))}
    sides = [-1.0, 1.0]
    if n_fingers == 3:
        sides.append(float(rng.choice([-1.0, 1.0])))
    fingers = []
    for i, (side, nl) in enumerate(zip(sides, n_links, strict=True)):
        widths = rng.uniform(0.008, 0.015, nl)
        lengths = rng.uniform(0.02, 0.06, nl)
        if i == 2:
            lengths *= 0.7
            x = side * (half - float(widths[0]) - rng.uniform(0.016, 0.024))
        else:
            x = side * (half - float(widths[0]))
        limits = [[float(rng.uniform(-0.3, 0.0)), float(rng.uniform(1.6, 2.0))]]
        limits += [[0.0, float(rng.uniform(1.6, 2.0))] for _ in range(nl - 1)]
        fingers.append(
            {
                "name": f"f{i}",
                "base": [float(x), 0.0],
                "base_angle": float(math.pi / 2 + rng.uniform(-0.05, 0.05)),
                "flex": int(side),
                "links": [
                    {"length": float(a), "width": float(b)}
                    for a, b in zip(lengths, widths, strict=True)
                ],
                "joint_limits": limits,
            }
        )
    return {"palm": palm, "fingers": fingers}


def _clean_ring(pts: FloatArray) -> FloatArray | None:
    """A CCW simple ring without near-collinear vertices or short edges, or None."""
    poly = shapely.Polygon(pts)
    if not poly.is_valid or poly.area <= 0:
        return None
    ring = np.asarray(orient(poly, 1.0).exterior.coords)[:-1]
    size = float(np.max(np.ptp(ring, axis=0)))
    changed = True
    while changed and len(ring) > 3:
        changed = False
        for i in range(len(ring)):
            a, b, c = ring[i - 1], ring[i], ring[(i + 1) % len(ring)]
            u, v = b - a, c - b
            cross = u[0] * v[1] - u[1] * v[0]
            sin_turn = abs(cross) / (np.linalg.norm(u) * np.linalg.norm(v))
            if sin_turn < math.sin(math.radians(8)) and np.dot(u, v) > 0:
                ring = np.delete(ring, i, axis=0)
                changed = True
                break
    edges = np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)
    if len(ring) < 3 or edges.min() < 0.12 * size or not shapely.Polygon(ring).is_valid:
        return None
    return ring


def random_object(rng: np.random.Generator, size: float, shape: str) -> FloatArray | None:
    """Vertices (CCW, object frame) of a random part about ``size`` across, or None.

    ``shape`` is ``"convex"`` (3–8 vertices), ``"L"``, ``"notched"`` (a rectangle with a
    rectangular notch) or ``"star"`` (a random star-shaped polygon). The object frame's
    origin is offset from the centroid and its axes are turned.
    """
    if shape == "convex":
        k = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        aspect = rng.uniform(0.6, 1.0)
        pts = np.column_stack([np.cos(ang), aspect * np.sin(ang)]) * rng.uniform(0.85, 1.0, (k, 1))
        pts = np.asarray(shapely.MultiPoint(pts).convex_hull.exterior.coords)[:-1]
    elif shape == "L":
        a, b = 1.0, rng.uniform(0.6, 1.0)
        c, d = rng.uniform(0.35, 0.65) * a, rng.uniform(0.35, 0.65) * b
        pts = np.array([[0, 0], [a, 0], [a, d], [c, d], [c, b], [0, b]])
    elif shape == "notched":
        a, b = 1.0, rng.uniform(0.5, 0.9)
        w, depth = rng.uniform(0.25, 0.45), rng.uniform(0.25, 0.5) * b
        x0 = rng.uniform(0.2, 0.8 - w)
        pts = np.array(
            [[0, 0], [x0, 0], [x0, depth], [x0 + w, depth], [x0 + w, 0], [a, 0], [a, b], [0, b]]
        )
    elif shape == "star":
        k = int(rng.integers(5, 10))
        ang = (np.arange(k) + rng.uniform(-0.3, 0.3, k)) * (2 * np.pi / k)
        radius = rng.uniform(0.5, 1.0, (k, 1))
        radius[::2] = rng.uniform(0.85, 1.0, ((k + 1) // 2, 1))  # spikes and valleys
        pts = np.column_stack([np.cos(ang), np.sin(ang)]) * radius
    else:
        raise ValueError(f"unknown shape {shape!r}")
    ring = _clean_ring(np.asarray(pts, dtype=float))
    if ring is None:
        return None
    ring = ring - ring.mean(axis=0)
    ring *= size / float(np.max(np.linalg.norm(ring[:, None] - ring[None], axis=-1)))
    phi = rng.uniform(-np.pi, np.pi)
    c, s = math.cos(phi), math.sin(phi)
    ring = ring @ np.array([[c, s], [-s, c]]) + rng.uniform(-0.2, 0.2, 2) * size
    out: FloatArray = ring
    return out


def _clearance_ok(
    hand: dict[str, Any],
    obj: dict[str, Any],
    pose: tuple[float, float, float],
    angles: list[list[float]],
    gap_min: float,
) -> bool:
    """Every feature pair either touches (<= CONTACT_TOL) or is at least ``gap_min`` apart."""
    world = _world_vertices(obj, pose)
    poly = _object_polygon(world)
    for _, corners in _Hand.from_dict(hand).bodies(angles):
        if shapely.distance(shapely.Polygon(corners), poly) > gap_min:
            continue
        ve, ev = _feature_distances(corners, world)
        both = np.concatenate([ve.ravel(), ev.ravel()])
        if np.any((both > CONTACT_TOL) & (both < gap_min)):
            return False
    return True


def two_contact_grasp(
    rng: np.random.Generator, hand: dict[str, Any], obj: dict[str, Any]
) -> tuple[tuple[float, float, float], RefGrasp] | None:
    """One random placement of ``obj`` in ``hand`` (x within 10 mm of the palm's middle, y
    20-50 mm above it, any turn) and its grasp, if the grasp leaves exactly two independent
    contact constraints (a family of poses); None otherwise."""
    pose = (
        float(rng.uniform(-0.01, 0.01)),
        float(rng.uniform(0.02, 0.05)),
        float(rng.uniform(-np.pi, np.pi)),
    )
    try:
        grasp = simulate(hand, obj, pose)
    except RefSimError:
        return None
    if contact_rank(hand, obj, pose, grasp.joint_angles) != 2:
        return None
    return pose, grasp


def random_grasps(
    rng: np.random.Generator,
    n: int,
    *,
    ve_only: bool = False,
    require_ev: bool = False,
    inner_only: bool = False,
    resting_share: float = 0.5,
    fingers: tuple[int, int] = (2, 3),
    links: tuple[int, int] = (2, 4),
    shapes: tuple[str, ...] = ("convex", "convex", "L", "notched", "star"),
    min_sv: float = 1e-3,
    gap_min: float = 1e-5,
    max_tries: int | None = None,
) -> RefCaseList:
    """Random determinate move-until-contact grasps.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness (the cases are a function of its state).
    n : int
        Number of cases.
    ve_only : bool
        Keep only grasps whose contacts are all object vertices on contact faces (the
        paper's case). Otherwise EV contacts (a knuckle, a fingertip or a palm end on an
        object edge) and contacts on a body's other edges are allowed.
    require_ev : bool
        Keep only grasps with at least one EV contact (about one grasp in six has one with
        the default hands and parts).
    inner_only : bool
        Keep only grasps whose contacts are all on contact faces or their end points.
    resting_share : float
        Share of cases placed resting on the palm face (the object's lowest point on the palm
        face, exactly); the others float above it. Cases alternate so the share is exact.
    fingers, links : tuple of int
        Inclusive ranges for the number of fingers and of links per finger.
    shapes : tuple of str
        Object families to draw from (see :func:`random_object`), uniformly.
    min_sv : float
        Keep only grasps whose contact Jacobian's smallest singular value is at least
        ``min_sv`` times its largest (rank 3 and not nearly degenerate).
    gap_min : float
        Feature pairs that do not touch must be at least this far apart (m), so the contact
        set is unambiguous; a blocked joint must stop at least 1e-6 rad short of its limit and
        a joint at its limit must clear the object by ``gap_min``.
    max_tries : int, optional
        Give up (RuntimeError) after this many tries (default ``200 * n + 1000``).

    Returns
    -------
    RefCaseList
        ``n`` cases; ``.tries`` and ``.rejected`` (reason → count) tell what was thrown away.
    """
    if ve_only and require_ev:
        raise ValueError("ve_only and require_ev exclude each other")
    out = RefCaseList()
    limit = 200 * n + 1000 if max_tries is None else max_tries
    while len(out) < n:
        if out.tries >= limit:
            raise RuntimeError(f"random_grasps: {out.tries} tries for {len(out)} of {n} cases")
        out.tries += 1
        resting = sum(c.resting for c in out) < round(resting_share * (len(out) + 1))
        case = _try_case(
            rng,
            len(out),
            resting,
            out,
            ve_only,
            require_ev,
            inner_only,
            fingers,
            links,
            shapes,
            min_sv,
            gap_min,
        )
        if case is not None:
            out.append(case)
    return out


def _try_case(
    rng: np.random.Generator,
    index: int,
    resting: bool,
    stats: RefCaseList,
    ve_only: bool,
    require_ev: bool,
    inner_only: bool,
    fingers: tuple[int, int],
    links: tuple[int, int],
    shapes: tuple[str, ...],
    min_sv: float,
    gap_min: float,
) -> RefCase | None:
    nf = int(rng.integers(fingers[0], fingers[1] + 1))
    nl = [int(rng.integers(links[0], links[1] + 1)) for _ in range(nf)]
    hand = random_hand(rng, nf, nl)
    # the free gap between the innermost open-finger faces (at q = 0 the faces stand upright)
    xs_left = [f["base"][0] for f in hand["fingers"] if f["flex"] < 0]
    xs_right = [f["base"][0] for f in hand["fingers"] if f["flex"] > 0]
    gap_lo, gap_hi = max(xs_left), min(xs_right)
    gap = gap_hi - gap_lo
    shape = str(rng.choice(shapes))
    verts = random_object(rng, float(rng.uniform(0.35, 0.8)) * gap, shape)
    if verts is None:
        stats.reject("object")
        return None
    theta = float(rng.uniform(-np.pi, np.pi))
    c, s = math.cos(theta), math.sin(theta)
    rotated = verts @ np.array([[c, s], [-s, c]])
    margin = 0.001
    x_lo = gap_lo + margin - rotated[:, 0].min()
    x_hi = gap_hi - margin - rotated[:, 0].max()
    if x_hi <= x_lo:
        stats.reject("too wide")
        return None
    x = float(rng.uniform(x_lo, x_hi))
    y = -float(rotated[:, 1].min())
    if not resting:
        y += float(rng.uniform(0.003, 0.03))
    pose = (x, y, theta)
    obj = {"id": f"part-{index}", "vertices": [[float(a), float(b)] for a, b in verts]}
    try:
        grasp = simulate(hand, obj, pose)
    except RefSimError:
        stats.reject("open hand overlaps")
        return None
    if resting and not grasp.palm_contact:
        stats.reject("resting object misses the palm face")
        return None
    for f_flags, f_marg in zip(grasp.torque_flags, grasp.stop_margins, strict=True):
        for flag, m in zip(f_flags, f_marg, strict=True):
            if (flag and m < 1e-6) or (not flag and m < gap_min):
                stats.reject("stop near a limit or near a touch")
                return None
    if not _clearance_ok(hand, obj, pose, grasp.joint_angles, gap_min):
        stats.reject("near-contact")
        return None
    if not grasp.contacts:
        stats.reject("rank < 3")
        return None
    sv = _jacobian_sv(grasp.contacts, pose)
    if len(sv) < 3 or sv[2] < min_sv * sv[0]:
        stats.reject("rank < 3")
        return None
    if ve_only and any(c.kind != "VE" or c.body_feature != 0 for c in grasp.contacts):
        stats.reject("not VE-only")
        return None
    if require_ev and "EV" not in grasp.kinds:
        stats.reject("no EV contact")
        return None
    if inner_only and not all(c.on_inner_feature for c in grasp.contacts):
        stats.reject("not inner-only")
        return None
    request = {
        "hand": hand,
        "objects": [obj],
        "joint_angles": grasp.joint_angles,
        "torque_flags": grasp.torque_flags,
        "options": {"joint_noise": 0.0},
    }
    return RefCase(hand, obj, pose, grasp, request, resting, shape, 3)
