"""Forward kinematics and the hand's bodies, faces and points.

Every hand body (the palm and each link) is a rectangle built on its contact
face ``p0 -> p1`` with inner normal ``n`` and depth ``w``.  Its corners are
always listed in the same order,

    0: p0 (proximal inner)   1: p1 (distal inner)
    2: p1 - w n (distal outer)  3: p0 - w n (proximal outer)

and its edges ``k -> k+1`` are, in order, the inner face, the distal cap, the
outer side and the proximal cap, with outward normals ``n, u, -n, -u``
(``u`` the unit face direction).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from graspose.core.memo import IdentityMemo
from graspose.core.model import Contact, Finger, Hand

FloatArray = NDArray[np.float64]

EDGE_NAMES = ("inner", "distal_cap", "outer", "proximal_cap")
CORNER_NAMES = ("proximal", "distal", "distal_outer", "proximal_outer")
PALM_CORNER_NAMES = ("start", "end", "end_outer", "start_outer")


def finger_joint_points(finger: Finger, q: FloatArray) -> FloatArray:
    """Joint positions of one finger, shape (n + 1, 2): link ``i`` runs from row i to row i+1."""
    q = np.asarray(q, dtype=float)
    lengths = np.array([link.length for link in finger.links])
    angles = finger.base_angle + finger.flex * np.cumsum(q)
    steps = lengths[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    pts = np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return np.asarray(pts + np.asarray(finger.base, dtype=float))


def body_corners(
    p0: FloatArray, p1: FloatArray, inner_normal: FloatArray, width: float
) -> FloatArray:
    """Corners (4, 2) of the rectangle behind face ``p0 -> p1`` (see module docstring)."""
    back = width * inner_normal
    return np.array([p0, p1, p1 - back, p0 - back])


def body_edge_normals(corners: FloatArray) -> FloatArray:
    """Outward unit normals (..., 4, 2) of body edges: inner, distal cap, outer, proximal cap."""
    u = corners[..., 1, :] - corners[..., 0, :]
    n = corners[..., 0, :] - corners[..., 3, :]
    out = np.empty(corners.shape)
    # the norms as np.linalg.norm(axis=-1) computes them, without its overhead
    np.divide(u, norm2(u)[..., None], out=out[..., 1, :])
    np.divide(n, norm2(n)[..., None], out=out[..., 0, :])
    np.negative(out[..., 0, :], out=out[..., 2, :])
    np.negative(out[..., 1, :], out=out[..., 3, :])
    return out


def norm2(v: FloatArray) -> FloatArray:
    """Lengths (...) of 2-vectors (..., 2), bit for bit ``np.linalg.norm(v, axis=-1)``."""
    x, y = v[..., 0], v[..., 1]
    return np.sqrt(x * x + y * y)


@dataclass(frozen=True)
class HandGeometry:
    """The hand's bodies at one set of joint angles.

    Attributes
    ----------
    corners : ndarray, shape (B, 4, 2)
        Body corners; body 0 is the palm, then each finger's links in order.
    normals : ndarray, shape (B, 4, 2)
        Outward unit normals of each body's four edges.
    body_finger : ndarray, shape (B,)
        Finger index of each body (-1 for the palm).
    body_link : ndarray, shape (B,)
        Link index of each body within its finger (-1 for the palm).
    finger_bodies : list of ndarray
        For each finger, the body indices of its links, proximal first.
    joints : list of ndarray
        For each finger, its joint points (n + 1, 2).
    """

    corners: FloatArray
    normals: FloatArray
    body_finger: NDArray[np.int64]
    body_link: NDArray[np.int64]
    finger_bodies: tuple[NDArray[np.int64], ...]
    joints: tuple[FloatArray, ...]

    @property
    def n_bodies(self) -> int:
        return int(self.corners.shape[0])


def palm_corners(hand: Hand) -> FloatArray:
    p0 = np.asarray(hand.palm.start, dtype=float)
    p1 = np.asarray(hand.palm.end, dtype=float)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    n = np.array([-d[1], d[0]])
    return body_corners(p0, p1, n, hand.palm.width)


def finger_link_corners(finger: Finger, q: FloatArray) -> FloatArray:
    """Corners (n, 4, 2) of one finger's link bodies at joint angles ``q``."""
    pts = finger_joint_points(finger, q)
    out = np.empty((finger.n_joints, 4, 2))
    for i, link in enumerate(finger.links):
        d = pts[i + 1] - pts[i]
        d = d / np.linalg.norm(d)
        n = finger.flex * np.array([-d[1], d[0]])
        out[i] = body_corners(pts[i], pts[i + 1], n, link.width)
    return out


@dataclass(frozen=True)
class HandArrays:
    """A hand model's constant data as arrays, fingers padded to the longest (F, K).

    Padded links have length and width 1 and joint angle 0; they sit after a
    finger's real links, so no cumulative sum over a real link sees them.

    Attributes
    ----------
    n_links : tuple of int
        Links of each finger (F,).
    lengths, widths : ndarray, shape (F, K)
    lower, upper : ndarray, shape (F, K)
        Joint limits (padding 0).
    base : ndarray, shape (F, 2)
    base_angle, flex : ndarray, shape (F,)
    palm : ndarray, shape (4, 2)
        Palm corners.
    body_finger, body_link : ndarray, shape (B,)
    finger_bodies : tuple of ndarray
    real : ndarray, shape (R,)
        Flat ``f * K + i`` index of every real link, in body order (R = B - 1).
    scale : float
        ``hand.scale``.
    memo : dict
        Other values derived from the hand alone (e.g. tolerances per noise level).
    """

    n_links: tuple[int, ...]
    lengths: FloatArray
    widths: FloatArray
    lower: FloatArray
    upper: FloatArray
    base: FloatArray
    base_angle: FloatArray
    flex: FloatArray
    palm: FloatArray
    body_finger: NDArray[np.int64]
    body_link: NDArray[np.int64]
    finger_bodies: tuple[NDArray[np.int64], ...]
    real: NDArray[np.int64]
    scale: float
    memo: dict[object, object] = field(default_factory=dict, compare=False, repr=False)

    @property
    def k_max(self) -> int:
        return int(self.lengths.shape[1])


#: Hand arrays of recently seen hand objects (hands are immutable).
_ARRAYS: IdentityMemo[HandArrays] = IdentityMemo(32)


def hand_arrays(hand: Hand) -> HandArrays:
    """The constant arrays of ``hand``, memoised per hand object (:class:`IdentityMemo`)."""
    hit = _ARRAYS.get((hand,))
    if hit is not None:
        return hit
    arrays = _build_hand_arrays(hand)
    if frozen_hand(hand):
        _ARRAYS.put((hand,), None, arrays)
    return arrays


def frozen_hand(hand: Hand) -> bool:
    """Whether a hand is built of tuples all the way down (so it cannot change)."""
    return isinstance(hand.fingers, tuple) and all(
        isinstance(f.links, tuple) and isinstance(f.joint_limits, tuple) for f in hand.fingers
    )


def _build_hand_arrays(hand: Hand) -> HandArrays:
    n_links = tuple(f.n_joints for f in hand.fingers)
    k = max(n_links)

    def padded(rows: list[list[float]], fill: float) -> FloatArray:
        return np.array([r + [fill] * (k - len(r)) for r in rows], dtype=float)

    fingers = hand.fingers
    body_finger = [-1]
    body_link = [-1]
    finger_bodies: list[NDArray[np.int64]] = []
    real: list[int] = []
    nxt = 1
    for f, n in enumerate(n_links):
        body_finger.extend([f] * n)
        body_link.extend(range(n))
        finger_bodies.append(np.arange(nxt, nxt + n))
        real.extend(f * k + i for i in range(n))
        nxt += n
    return HandArrays(
        n_links=n_links,
        lengths=padded([[lk.length for lk in f.links] for f in fingers], 1.0),
        widths=padded([[lk.width for lk in f.links] for f in fingers], 1.0),
        lower=padded([[lo for lo, _ in f.joint_limits] for f in fingers], 0.0),
        upper=padded([[hi for _, hi in f.joint_limits] for f in fingers], 0.0),
        base=np.array([f.base for f in fingers], dtype=float).reshape(-1, 2),
        base_angle=np.array([f.base_angle for f in fingers], dtype=float),
        flex=np.array([f.flex for f in fingers], dtype=float),
        palm=palm_corners(hand),
        body_finger=np.array(body_finger),
        body_link=np.array(body_link),
        finger_bodies=tuple(finger_bodies),
        real=np.array(real, dtype=np.int64),
        scale=hand.scale,
    )


def padded_angles(arrays: HandArrays, joint_angles: Sequence[Sequence[float]]) -> FloatArray:
    """Joint angles (F, K), padding 0."""
    k = arrays.k_max
    return np.array(
        [list(q) + [0.0] * (k - len(q)) for q in joint_angles[: len(arrays.n_links)]],
        dtype=float,
    )


def hand_geometry(
    hand: Hand, joint_angles: Sequence[Sequence[float]], arrays: HandArrays | None = None
) -> HandGeometry:
    """Forward kinematics of the whole hand: every body's rectangle at ``joint_angles``.

    All fingers at once (padded); the arithmetic is that of
    :func:`finger_joint_points` and :func:`finger_link_corners`, element by element.
    """
    ha = arrays if arrays is not None else hand_arrays(hand)
    q = padded_angles(ha, joint_angles)
    angles = ha.base_angle[:, None] + ha.flex[:, None] * np.cumsum(q, axis=1)  # (F, K)
    n_f, k = q.shape
    steps = np.empty((n_f, k, 2))
    np.multiply(ha.lengths, np.cos(angles), out=steps[..., 0])
    np.multiply(ha.lengths, np.sin(angles), out=steps[..., 1])
    pts = np.empty((n_f, k + 1, 2))
    pts[:, 0] = 0.0
    np.cumsum(steps, axis=1, out=pts[:, 1:])
    pts += ha.base[:, None, :]  # (F, K + 1, 2) joint points
    p0 = pts[:, :-1].reshape(-1, 2)[ha.real]
    p1 = pts[:, 1:].reshape(-1, 2)[ha.real]
    d = p1 - p0
    # the norm of each 2-vector as np.linalg.norm computes it (a dot product)
    d = d / np.sqrt(np.vecdot(d, d))[:, None]
    flex = ha.flex[ha.body_finger[1:]]
    width = ha.widths.reshape(-1)[ha.real]
    back = np.empty_like(d)
    np.multiply(width, flex * -d[:, 1], out=back[:, 0])
    np.multiply(width, flex * d[:, 0], out=back[:, 1])
    corners = np.empty((ha.real.size + 1, 4, 2))
    corners[0] = ha.palm
    links = corners[1:]
    links[:, 0] = p0
    links[:, 1] = p1
    np.subtract(p1, back, out=links[:, 2])
    np.subtract(p0, back, out=links[:, 3])
    return HandGeometry(
        corners=corners,
        normals=body_edge_normals(corners),
        body_finger=ha.body_finger,
        body_link=ha.body_link,
        finger_bodies=ha.finger_bodies,
        joints=tuple(pts[f, : n + 1] for f, n in enumerate(ha.n_links)),
    )


def link_corners_rows(arrays: HandArrays, q: FloatArray) -> FloatArray:
    """Link corners of every finger at once for rows of joint angles (as
    :func:`finger_link_corners`, one finger at one angle set).

    Parameters
    ----------
    arrays : HandArrays
    q : ndarray, shape (F, R, K)
        R rows of (padded) joint angles per finger.

    Returns
    -------
    ndarray, shape (F, R, K, 4, 2)
        Padded links hold meaningless corners.
    """
    angles = arrays.base_angle[:, None, None] + arrays.flex[:, None, None] * np.cumsum(q, axis=-1)
    c, s = np.cos(angles), np.sin(angles)  # (F, R, K)
    length = arrays.lengths[:, None, :]
    out = np.empty((*angles.shape, 4, 2))
    p1, p0 = out[..., 1, :], out[..., 0, :]
    steps = np.empty((*angles.shape, 2))
    np.multiply(length, c, out=steps[..., 0])
    np.multiply(length, s, out=steps[..., 1])
    np.cumsum(steps, axis=-2, out=p1)
    p1 += arrays.base[:, None, None, :]
    np.subtract(p1, steps, out=p0)
    flex = arrays.flex[:, None, None]
    width = arrays.widths[:, None, :]
    back = np.empty_like(steps)
    np.multiply(width, flex * -s, out=back[..., 0])
    np.multiply(width, flex * c, out=back[..., 1])
    np.subtract(p1, back, out=out[..., 2, :])
    np.subtract(p0, back, out=out[..., 3, :])
    return out


def open_angles(hand: Hand) -> list[list[float]]:
    """The open hand: every joint at its lower limit."""
    return [[lo for lo, _ in f.joint_limits] for f in hand.fingers]


#: Contacts are frozen values: one instance per distinct description is shared.
_CONTACTS: dict[tuple[object, ...], Contact] = {}
_CONTACTS_MAX = 8192


def body_contact(
    geo: HandGeometry,
    body: int,
    vertex: int | None,
    face: int | None,
    corner: int | None,
    edge: int | None,
) -> Contact:
    """The wire description of a vertex on a body edge (``vertex``, ``face``) or of a
    body corner on an object edge (``corner``, ``edge``), body 0 being the palm."""
    finger = link = -1
    if body:
        finger, link = int(geo.body_finger[body]), int(geo.body_link[body])
    key = (body == 0, vertex, face, corner, edge, finger, link)
    hit = _CONTACTS.get(key)
    if hit is not None:
        return hit
    if vertex is not None:
        assert face is not None
        if body == 0:
            made = Contact(kind="vertex_on_palm", vertex=vertex, face=EDGE_NAMES[face])
        else:
            made = Contact(
                kind="vertex_on_link",
                vertex=vertex,
                finger=finger,
                link=link,
                face=EDGE_NAMES[face],
            )
    else:
        assert corner is not None
        if body == 0:
            made = Contact(kind="palm_point_on_edge", end=PALM_CORNER_NAMES[corner], edge=edge)
        else:
            made = Contact(
                kind="link_point_on_edge",
                finger=finger,
                link=link,
                end=CORNER_NAMES[corner],
                edge=edge,
            )
    if len(_CONTACTS) >= _CONTACTS_MAX:
        _CONTACTS.clear()
    _CONTACTS[key] = made
    return made
