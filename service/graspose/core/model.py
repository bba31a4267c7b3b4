"""Domain types for hands, objects, grasp readings and solver options.

The rules and limits of the domain live here, once: the bounds (``MAX_FINGERS``,
``OPTION_BOUNDS``, ``RESOURCE_ID``, ...) and the ``check_*`` validators, which coerce a
value or raise :class:`InvalidInputError` naming the failing field.  No wire code: the JSON
contract (:mod:`graspose.wire_json`) builds these types from request bodies with them, and
the gRPC converter goes through the same parsers.

Conventions (see ``docs/conventions.md``): SI units, radians, the palm frame
(x right, y out of the palm toward the fingers, z out of the plane).
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import InvalidInputError

FloatArray = NDArray[np.float64]

#: Objects with more vertices than this are refused (the search grows with it).
MAX_OBJECT_VERTICES = 64
#: Hands with more fingers / links per finger than this are refused.
MAX_FINGERS = 8
MAX_LINKS_PER_FINGER = 8
#: A joint angle may lie outside its limits by this many declared sigmas.
LIMIT_SIGMAS = 4.0
#: The joint-noise floor (rad, one sigma).  Every tolerance is derived from
#: ``max(joint_noise, JOINT_NOISE_FLOOR)``, so ``joint_noise: 0`` still accepts
#: data that another program computed to 1e-9 rad (an independent simulator that
#: bisects, a controller that converts units), while staying far below any joint
#: encoder's resolution (a 24-bit encoder resolves 3.7e-7 rad).
JOINT_NOISE_FLOOR = 1e-8
#: Longest finger name, and the form of a resource id (object ids; the REST schema's rule too).
MAX_NAME_LENGTH = 64
RESOURCE_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._:-]{0,127}")
#: Smallest length of a body (link length and width, palm face and width), in metres: below a
#: micrometre a body is no physical part, and the solver's tolerances cannot resolve it.
MIN_DIMENSION = 1e-6


def effective_noise(joint_noise: float) -> float:
    """The joint noise (rad) that tolerances are derived from: the declared one, floored."""
    return max(joint_noise, JOINT_NOISE_FLOOR)


@dataclass(frozen=True)
class Link:
    """One finger link: a revolute joint at its proximal end, then ``length`` metres of face."""

    length: float
    width: float


@dataclass(frozen=True)
class Finger:
    """A planar serial finger.

    Link ``i`` points along ``base_angle + flex * (q_1 + ... + q_i)``.
    """

    name: str
    base: tuple[float, float]
    base_angle: float
    flex: int
    links: tuple[Link, ...]
    joint_limits: tuple[tuple[float, float], ...]

    @property
    def n_joints(self) -> int:
        return len(self.links)

    @property
    def reach(self) -> float:
        """Total length of the finger's links (m)."""
        return float(sum(link.length for link in self.links))


@dataclass(frozen=True)
class Palm:
    """The palm's contact face ``start -> end`` and the body ``width`` deep behind it."""

    start: tuple[float, float]
    end: tuple[float, float]
    width: float


ClosingStrategy = Literal["sequential", "simultaneous"]
#: The hand closing strategies (``docs/conventions.md``): ``sequential`` is the paper's
#: move-until-contact, joint by joint with the part standing still; ``simultaneous``
#: drives every joint at once under a torque limit until the hand stalls, and the part
#: may slide, so only the final configuration is evidence.
CLOSING_STRATEGIES: tuple[ClosingStrategy, ...] = ("sequential", "simultaneous")


@dataclass(frozen=True)
class Hand:
    """A planar hand: a palm, a list of fingers and the way its controller closes them."""

    palm: Palm
    fingers: tuple[Finger, ...]
    closing: ClosingStrategy = "sequential"
    #: How high above the table the hand's plane grasps a 3-D part (m); None: not said.
    grasp_height: float | None = None

    @property
    def n_joints(self) -> int:
        return sum(f.n_joints for f in self.fingers)

    @property
    def scale(self) -> float:
        """A characteristic length of the hand (m), for relative tolerances."""
        palm_len = math.dist(self.palm.start, self.palm.end)
        return max([palm_len] + [f.reach for f in self.fingers])


@dataclass(frozen=True)
class FaceSection:
    """Where a planar part comes from when it is the slice of a 3-D part (a mesh).

    Attributes
    ----------
    part_id : str
        The mesh part's id.
    mesh_hash : str
        SHA-256 of its mesh file.
    face : int
        The stable face the part rests on (its index in the registry's list).
    probability : float
        That face's prior probability.
    height : float
        Of the grasp plane above the table (m).
    rest_from_mesh : tuple of 4 tuples of 4 floats
        Takes a mesh point to the face's rest frame (z up from the table).
    images : tuple of int
        The slice's symmetric images (0: itself; ``k``: the pose that puts vertex ``i + k s``
        where it put vertex ``i``, ``s`` the slice's symmetry shift) that place the whole
        part on different points: a slice more symmetric than its part answers one
        candidate per image kept.
    """

    part_id: str
    mesh_hash: str
    face: int
    probability: float
    height: float
    rest_from_mesh: tuple[tuple[float, ...], ...]
    images: tuple[int, ...] = (0,)


def section_id(part_id: str, face: int) -> str:
    """The planar part id of a 3-D part's stable face in a request (``bracket:face2``)."""
    return f"{part_id}:face{face}"


@dataclass(frozen=True)
class ObjectModel:
    """A simple, counter-clockwise polygon in the object's own frame.

    ``section`` is set when the polygon is a 3-D part's slice on one of its stable faces.
    """

    id: str
    vertices: tuple[tuple[float, float], ...]
    section: FaceSection | None = None

    @property
    def vertex_array(self) -> FloatArray:
        """Vertices, shape (V, 2)."""
        return np.asarray(self.vertices, dtype=float)

    @property
    def symmetry_shift(self) -> int:
        """The smallest ``k`` such that a rotation takes vertex ``i`` onto vertex ``i + k``
        for every ``i`` (the number of vertices when the part has no rotational symmetry):
        poses ``k`` vertices apart put the part on the same points."""
        return _symmetry_shift(self.vertices)


@lru_cache(maxsize=1024)
def _symmetry_shift(vertices: tuple[tuple[float, float], ...]) -> int:
    v = np.asarray(vertices, dtype=float)
    n = int(v.shape[0])
    edges = np.roll(v, -1, axis=0) - v  # edge i: vertex i to vertex i + 1
    after = np.roll(edges, -1, axis=0)
    length = np.hypot(edges[:, 0], edges[:, 1])
    cross = edges[:, 0] * after[:, 1] - edges[:, 1] * after[:, 0]
    turn = np.arctan2(cross, np.sum(edges * after, axis=1))  # at vertex i + 1
    tol = 1e-6 * float(np.max(length))
    for k in range(1, n):
        same_lengths = np.allclose(np.roll(length, -k), length, rtol=0.0, atol=tol)
        if n % k == 0 and same_lengths and np.allclose(np.roll(turn, -k), turn, atol=1e-6):
            return k
    return n


def canonical_contacts(
    contacts: frozenset[Contact], n_vertices: int, shift: int
) -> frozenset[Contact]:
    """``contacts`` with the part's vertex and edge indices turned by a multiple of ``shift``
    (:attr:`ObjectModel.symmetry_shift`) to the one form every symmetric image shares."""
    if shift >= n_vertices:
        return contacts
    best: tuple[tuple[Any, ...], ...] | None = None
    out = contacts
    for m in range(0, n_vertices, shift):
        turned = frozenset(
            replace(
                c,
                vertex=None if c.vertex is None else (c.vertex + m) % n_vertices,
                edge=None if c.edge is None else (c.edge + m) % n_vertices,
            )
            for c in contacts
        )
        key = tuple(sorted(contact_key(c) for c in turned))
        if best is None or key < best:
            best, out = key, turned
    return out


def contact_key(c: Contact) -> tuple[Any, ...]:
    """A sort key of contacts (``None`` fields first)."""
    return (
        c.kind,
        -1 if c.vertex is None else c.vertex,
        -1 if c.edge is None else c.edge,
        -1 if c.finger is None else c.finger,
        -1 if c.link is None else c.link,
        c.face or "",
        c.end or "",
    )


@dataclass(frozen=True)
class Pose:
    """A planar pose: object point ``p`` lands at ``R(theta) p + (x, y)`` in the palm frame."""

    x: float
    y: float
    theta: float

    def as_array(self) -> FloatArray:
        return np.array([self.x, self.y, self.theta], dtype=float)


@dataclass(frozen=True)
class Pose3D:
    """A 3-D part's full pose in the palm frame (the grasp plane is z = 0, z up from the
    table).

    Attributes
    ----------
    position : (x, y, z)
        Where the mesh's origin lands (m).
    quaternion : (x, y, z, w)
        The mesh frame's orientation, a unit quaternion, scalar last (ROS order), w >= 0.
    """

    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]


TorqueFlag = bool | None


@dataclass(frozen=True)
class GraspReading:
    """What the hand reports after closing: joint angles and per-joint flags."""

    joint_angles: tuple[tuple[float, ...], ...]
    torque_flags: tuple[tuple[TorqueFlag, ...], ...]
    link_contacts: tuple[tuple[TorqueFlag, ...], ...] | None = None
    palm_contact: bool | None = None


SolveMode = Literal["exact", "memory", "precomputed", "interpolate"]
FaceSet = Literal["auto", "all", "inner"]
Disambiguation = Literal["auto", "sensing", "regrasp", "none"]


@dataclass(frozen=True)
class GaussianPrior:
    """A Gaussian belief about the part's pose before the grasp (palm frame).

    Attributes
    ----------
    mean : Pose
    covariance : tuple of 3 tuples of 3 floats
        Of (x, y, theta), in m^2, m rad and rad^2; symmetric positive definite.
    """

    mean: Pose
    covariance: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class BoxPrior:
    """A uniform belief about the pre-grasp pose: ``low <= (x, y, theta) <= high``.

    ``theta`` is compared modulo 2 pi, so a box may straddle pi.
    """

    low: Pose
    high: Pose


Prior = GaussianPrior | BoxPrior


@dataclass(frozen=True)
class SolveOptions:
    """Solver options.

    Attributes
    ----------
    joint_noise : float
        Declared standard deviation of the joint-angle noise (rad).  All
        tolerances derive from it.
    mode : str
        ``memory`` (the default: the answer of this exact reading if it was given before,
        else the search's, kept), ``exact`` (always search, keep nothing), ``precomputed`` or
        ``interpolate``.
    max_candidates : int
        At most this many candidates are returned (best first).
    deadline_ms : float
        Wall-clock budget of the search; when it runs out the answer says
        ``complete: false``.
    max_nodes : int
        Budget of interpretation-tree nodes.
    faces : str
        ``inner`` considers the inner contact faces and their end points, and
        each fingertip's end cap and distal outer corner (the common case,
        fast); ``all`` every edge and corner of every hand
        body (fingertip end caps, outer sides, outer corners); ``auto`` (the
        default) searches ``inner`` first and ``all`` only when ``inner``
        verifies no pose.
    closing : str or None
        ``sequential`` or ``simultaneous``: how the hand closed, which decides
        what verification may assume.  None takes the hand's own
        :attr:`Hand.closing`; :func:`options_for_hand` makes it concrete.
    prior : GaussianPrior or BoxPrior or None
        What the caller knows of the pre-grasp pose; it weighs the candidates'
        probabilities (``docs/solver.md``, "Ranking"), not which poses are consistent.
    family_samples : int
        Poses to sample along each family of consistent poses (0: none).
    disambiguation : str
        What an ambiguous answer's advice considers: ``sensing`` (contact sensors and
        closing a joint further, geometry only), ``regrasp`` (also re-grasps after turning
        the part, each simulated: tens of ms), ``auto`` (the default: the re-grasps only
        when no sensing is more likely than not to leave fewer candidates) or ``none``.
    """

    joint_noise: float = 0.0
    mode: SolveMode = "memory"
    max_candidates: int = 100
    deadline_ms: float = 1000.0
    max_nodes: int = 2_000_000
    faces: FaceSet = "auto"
    closing: ClosingStrategy | None = None
    prior: Prior | None = None
    family_samples: int = 0
    disambiguation: Disambiguation = "auto"

    def closing_for(self, hand: Hand) -> ClosingStrategy:
        """The closing strategy in force for ``hand``: this option's, else the hand's."""
        return self.closing if self.closing is not None else hand.closing

    def fingerprint_fields(self) -> dict[str, Any]:
        """The options that change which poses the solver finds (deadline excluded; the
        prior and the family samples only rank and describe them, and a memory hit
        ranks its re-solved poses with the query's own)."""
        return {
            "joint_noise": self.joint_noise,
            "max_candidates": self.max_candidates,
            "max_nodes": self.max_nodes,
            "faces": self.faces,
            "closing": self.closing,
        }


@dataclass(frozen=True)
class PoseRequest:
    """A validated pose request: the hand, the candidate objects, the reading and the options
    (``hand_id`` when the hand came from the registry)."""

    hand: Hand
    objects: tuple[ObjectModel, ...]
    reading: GraspReading
    options: SolveOptions
    hand_id: str | None = None
    #: Stable faces of 3-D parts whose slice could not be made (a slice in several pieces or
    #: with holes the part's options refuse), as warnings: those faces are not searched.
    skipped_faces: tuple[str, ...] = ()
    #: Stable faces the grasp plane misses (it passes above a part resting on them): no pose
    #: on them can give a grasp, so the answer stays complete without them.
    missed_faces: tuple[str, ...] = ()


@dataclass(frozen=True)
class SimulateRequest:
    """A validated simulation request: close ``hand`` on ``obj`` placed at ``pose``."""

    hand: Hand
    obj: ObjectModel
    pose: Pose


def options_for_hand(options: SolveOptions, hand: Hand) -> SolveOptions:
    """``options`` with its closing strategy made concrete for ``hand`` (so that memory
    keys, which hold the options, differ whenever the strategy in force differs)."""
    if options.closing is not None:
        return options
    return replace(options, closing=hand.closing)


@dataclass(frozen=True)
class Contact:
    """One contact of a candidate (or simulated) grasp, in the wire's vocabulary.

    ``kind`` is ``vertex_on_link``, ``vertex_on_palm``, ``link_point_on_edge`` or
    ``palm_point_on_edge``.  ``face`` names which edge of a hand body holds the
    vertex (``inner`` is the contact face); ``end`` names which corner of a hand
    body lies on the object ``edge``.
    """

    kind: str
    vertex: int | None = None
    edge: int | None = None
    finger: int | None = None
    link: int | None = None
    face: str | None = None
    end: str | None = None


@dataclass(frozen=True)
class FamilyBranch:
    """One curve of poses leaving a candidate that the reading cannot tell from it.

    Attributes
    ----------
    direction : (dx, dy, dtheta)
        Unit tangent at the candidate's pose, theta scaled by the hand's size (a unit step
        turns a point at that radius by 1 m).
    length : float
        How far (m, in the same measure) the curve reaches, following its curvature, up
        to where a body would overlap the part or a flag would go unexplained.
    end : Pose
        The pose at that bound.
    """

    direction: tuple[float, float, float]
    length: float
    end: Pose


@dataclass(frozen=True)
class PoseFamily:
    """The poses around a candidate that the reading cannot tell apart from it.

    A grasp with fewer than three independent contact constraints leaves the part free
    to move without changing the reading: every pose along the free curves, up to where
    a body would overlap the part or a flag would no longer be explained, is as
    consistent as the candidate's own.  Each branch keeps all the candidate's contacts
    but one (or all, when they are dependent); a candidate in the middle of a curve has
    two branches, one at a corner of two curves has two of different contacts.

    Attributes
    ----------
    branches : tuple of FamilyBranch
    samples : tuple of Pose
        Poses spread along the branches, when ``options.family_samples`` asks for them.
    """

    branches: tuple[FamilyBranch, ...]
    samples: tuple[Pose, ...] = ()


@dataclass(frozen=True)
class Candidate:
    """A verified pose with its contact interpretation."""

    object_id: str
    pose: Pose
    score: float
    contacts: tuple[Contact, ...]
    #: The three contacts whose hypotheses generated this pose, as wire descriptors that do
    #: not depend on the solver's internal tables, so a memory hit can re-solve it exactly.
    triple: tuple[Contact, Contact, Contact] | None = None
    #: Covariance (3 x 3, row-major) of (x, y, theta) at the declared joint noise, in
    #: m^2, m rad and rad^2; None when the contacts do not fix the pose.
    covariance: tuple[tuple[float, float, float], ...] | None = None
    #: Every contact triple whose placement verified onto this pose (``triple`` among them):
    #: the one pose seen through other interpretations of the same touch. Not on the wire; the
    #: memory stores them all, since at a neighbouring reading another member may be the one
    #: that still verifies.
    members: tuple[tuple[Contact, Contact, Contact], ...] = ()
    #: Independent contact constraints on the pose (3: the pose is fixed; fewer: ``family``
    #: holds the poses the grasp cannot tell apart).
    constraints: int = 3
    family: PoseFamily | None = None
    #: For a 3-D part: the stable face, its prior probability and the full pose.
    face: int | None = None
    face_probability: float | None = None
    pose3d: Pose3D | None = None


@dataclass
class SolveStats:
    """The paper's interpretation-tree statistics (its tables 3.1-3.8)."""

    expanded_nodes: int = 0
    expanded_paths: int = 0
    generated_poses: int = 0
    verified_poses: int = 0
    full_tree_paths: float = 0.0
    solve_ms: float = 0.0
    hypotheses: int = 0


Triple = tuple[Contact, Contact, Contact]


@dataclass(frozen=True)
class Interpretation:
    """One verified pose as a contact configuration: what touches, and every triple placing it.

    ``contacts`` is in :func:`canonical_contacts` form: a symmetric part's images (the same
    points through other vertices) are one configuration.
    """

    object_id: str
    contacts: frozenset[Contact]
    triples: tuple[Triple, ...]


@dataclass(frozen=True)
class AnswerBasis:
    """What an answer rests on: every verified pose as a configuration and its triples.

    A memory entry keeps it for one exact reading; a hit re-solves these triples for that
    reading and is served only when exactly these configurations verify again
    (``docs/memory.md``).

    Attributes
    ----------
    verified : tuple of Interpretation
        One per verified pose, before the ``max_candidates`` cut.
    """

    verified: tuple[Interpretation, ...]

    def configurations(self) -> Counter[tuple[str, frozenset[Contact]]]:
        """The multiset of (object id, contact set) of the verified poses."""
        return Counter((i.object_id, i.contacts) for i in self.verified)

    def triples(self) -> list[tuple[str, Triple]]:
        """Every (object id, triple), each once, in the order of the configurations."""
        return list(dict.fromkeys((i.object_id, t) for i in self.verified for t in i.triples))


def basis_of(candidates: Sequence[Candidate], objects: Sequence[ObjectModel]) -> AnswerBasis:
    """The basis of ``candidates``, every verified pose of ``objects``."""
    by_id = {o.id: o for o in objects}

    def configuration(c: Candidate) -> frozenset[Contact]:
        obj = by_id[c.object_id]
        return canonical_contacts(frozenset(c.contacts), len(obj.vertices), obj.symmetry_shift)

    verified = tuple(
        Interpretation(
            c.object_id,
            configuration(c),
            c.members or ((c.triple,) if c.triple is not None else ()),
        )
        for c in candidates
    )
    return AnswerBasis(verified)


@dataclass(frozen=True)
class Advice:
    """One thing the hand could sense or do, and how well it would split the candidates.

    Attributes
    ----------
    action : str
        ``sense_link_contact``, ``sense_palm_contact``, ``close_joint_further`` or
        ``regrasp_rotated``.
    params : dict
        What exactly: ``finger`` and ``link``; ``finger`` and ``joint`` and ``by`` (rad);
        ``angle`` (rad) and ``about`` ([x, y], palm frame).
    outcomes : tuple of (label, probability, candidate indices)
        Each outcome the candidates predict, how likely it is and which candidates
        (indices into the answer's candidates) predict it.
    expected_candidates : float
        The expected number of candidates left after the outcome is known.
    expected_entropy : float
        The expected entropy (bits) of the candidates' probabilities after it.
    """

    action: str
    params: dict[str, Any]
    outcomes: tuple[tuple[str, float, tuple[int, ...]], ...]
    expected_candidates: float
    expected_entropy: float


@dataclass
class SolveResult:
    """The solver's answer, in the shape of the wire contract."""

    candidates: list[Candidate]
    complete: bool
    stats: SolveStats
    source: str = "solver"
    warnings: list[str] = field(default_factory=list)
    #: What the answer rests on (solver and memory answers; ``None`` from the object-space
    #: memories). Not on the wire.
    basis: AnswerBasis | None = None
    #: Whether the grasp fixes the pose: some candidate, and every candidate isolated (three
    #: independent contact constraints). False when any consistent pose lies in a family.
    determinate: bool = False
    #: When ambiguous: what the hand could sense or do next, best first.
    disambiguation: list[Advice] = field(default_factory=list)

    @property
    def ambiguous(self) -> bool:
        return len(self.candidates) > 1


def with_skipped_faces(result: SolveResult, req: PoseRequest) -> SolveResult:
    """``result`` as the answer to ``req``: it names the stable faces left out, and is not
    complete when a face's slice was refused (:attr:`PoseRequest.skipped_faces`), since a
    pose there was not searched (a copy: the memory's kept answer is shared)."""
    if not req.skipped_faces and not req.missed_faces:
        return result
    return replace(
        result,
        complete=result.complete and not req.skipped_faces,
        warnings=[*result.warnings, *req.skipped_faces, *req.missed_faces],
    )


# --------------------------------------------------------------------------- validation


def check_finite(value: Any, field_name: str) -> float:
    """Coerce ``value`` to a finite float or raise naming ``field_name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InvalidInputError(field_name, "must be a number", value)
    out = float(value)
    if not math.isfinite(out):
        raise InvalidInputError(field_name, "must be finite", value)
    return out


def check_point(value: Any, field_name: str) -> tuple[float, float]:
    """Coerce ``value`` to a finite 2-vector ``(x, y)``."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise InvalidInputError(field_name, "must be a pair [x, y]", value)
    return (check_finite(value[0], f"{field_name}[0]"), check_finite(value[1], f"{field_name}[1]"))


def check_positive(value: Any, field_name: str) -> float:
    out = check_finite(value, field_name)
    if out <= 0.0:
        raise InvalidInputError(field_name, "must be positive", value)
    return out


def check_resource_id(value: Any, field_name: str) -> str:
    """A resource id: 1-128 letters, digits and ``. _ : -``, starting with a letter or digit."""
    if not isinstance(value, str) or RESOURCE_ID.fullmatch(value) is None:
        shown = value[:40] + "..." if isinstance(value, str) and len(value) > 40 else value
        raise InvalidInputError(
            field_name, "must be 1-128 letters, digits and . _ : - (a letter or digit first)", shown
        )
    return value


def check_dimension(value: Any, field_name: str) -> float:
    """A body dimension (m): finite and at least :data:`MIN_DIMENSION`."""
    out = check_positive(value, field_name)
    if out < MIN_DIMENSION:
        raise InvalidInputError(field_name, f"must be at least {MIN_DIMENSION:g} m", value)
    return out


def check_closing(value: Any, field_name: str) -> ClosingStrategy:
    """A closing strategy: ``sequential`` or ``simultaneous``."""
    for strategy in CLOSING_STRATEGIES:
        if value == strategy:
            return strategy
    raise InvalidInputError(field_name, "must be sequential or simultaneous", value)


def check_simple_ccw_polygon(vertices: Any, field_name: str) -> FloatArray:
    """Check that ``vertices`` (V, 2) is a simple counter-clockwise polygon.

    The tests run on the polygon centred on its bounding box and divided by its extent, so
    tolerances are relative to the polygon's own size (not to its distance from the origin)
    and no product overflows, however large the coordinates.  Every pair of edges is tested at
    once (vectorised): the check costs microseconds, not a Python loop over V^2 / 2 pairs.

    Raises
    ------
    InvalidInputError
        On a wrong shape, repeated vertices, zero area, clockwise order or a
        self-intersection (naming the two edges that cross).
    """
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise InvalidInputError(field_name, "must have shape (V>=3, 2)", list(v.shape))
    if not np.all(np.isfinite(v)):
        raise InvalidInputError(field_name, "must be finite")
    n = v.shape[0]
    lo, hi = v.min(axis=0), v.max(axis=0)
    half = float(np.max(hi / 2 - lo / 2))  # halves first: finite even near the float limit
    if half <= 0.0:
        raise InvalidInputError(field_name, "polygon has zero area")
    u = (v - (lo / 2 + hi / 2)) / half / 2  # within [-0.5, 0.5]^2
    nxt = np.roll(u, -1, axis=0)
    eps = 1e-12
    edge_len = np.linalg.norm(nxt - u, axis=1)
    if np.any(edge_len <= eps):
        i = int(np.argmax(edge_len <= eps))
        raise InvalidInputError(f"{field_name}[{i}]", "repeats the next vertex", v[i].tolist())
    # Non-adjacent edge pairs must not touch or cross.
    i_idx, j_idx = np.triu_indices(n, k=2)
    keep = ~((i_idx == 0) & (j_idx == n - 1))
    i_idx, j_idx = i_idx[keep], j_idx[keep]
    hits = _segments_touch(u[i_idx], nxt[i_idx], u[j_idx], nxt[j_idx], eps)
    if np.any(hits):
        k = int(np.argmax(hits))
        raise InvalidInputError(
            field_name,
            f"polygon is self-intersecting (edges {int(i_idx[k])} and {int(j_idx[k])} meet)",
        )
    area = 0.5 * float(np.sum(u[:, 0] * nxt[:, 1] - nxt[:, 0] * u[:, 1]))
    if abs(area) <= eps:
        raise InvalidInputError(field_name, "polygon has zero area")
    if area < 0:
        raise InvalidInputError(field_name, "vertices must be counter-clockwise (area < 0)")
    return v


def _segments_touch(
    p1: FloatArray, p2: FloatArray, q1: FloatArray, q2: FloatArray, eps: float
) -> NDArray[np.bool_]:
    """Whether segments ``p1 p2`` and ``q1 q2`` (arrays of shape (K, 2)) cross or touch."""

    def orient(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
        out: FloatArray = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (
            c[:, 0] - a[:, 0]
        )
        return out

    def on_seg(a: FloatArray, b: FloatArray, c: FloatArray) -> NDArray[np.bool_]:
        lo, hi = np.minimum(a, b) - eps, np.maximum(a, b) + eps
        inside: NDArray[np.bool_] = np.all((lo <= c) & (c <= hi), axis=1)
        return inside

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    proper = (((d1 > eps) & (d2 < -eps)) | ((d1 < -eps) & (d2 > eps))) & (
        ((d3 > eps) & (d4 < -eps)) | ((d3 < -eps) & (d4 > eps))
    )
    touching: NDArray[np.bool_] = (
        proper
        | ((np.abs(d1) <= eps) & on_seg(q1, q2, p1))
        | ((np.abs(d2) <= eps) & on_seg(q1, q2, p2))
        | ((np.abs(d3) <= eps) & on_seg(p1, p2, q1))
        | ((np.abs(d4) <= eps) & on_seg(p1, p2, q2))
    )
    return touching


#: The request options' names, as the wire spells them (REST, gRPC and the CLI).
OPTION_NAMES = (
    "joint_noise",
    "mode",
    "max_candidates",
    "deadline_ms",
    "max_nodes",
    "faces",
    "closing",
    "prior",
    "family_samples",
    "disambiguation",
)


#: The numeric options' inclusive bounds and units, as every interface states and checks
#: them (the REST schemas and ``openapi.yaml`` read them from here).
OPTION_BOUNDS: dict[str, tuple[float, float, str]] = {
    "joint_noise": (0.0, 0.2, "rad"),
    "max_candidates": (1, 1000, ""),
    "deadline_ms": (1.0, 60_000.0, "ms"),
    "max_nodes": (1, 100_000_000, ""),
    "family_samples": (0, 100, ""),
}
#: The options that name one of a few choices, and the choices (from the domain's types).
OPTION_CHOICES: dict[str, tuple[str, ...]] = {
    "mode": get_args(SolveMode),
    "faces": get_args(FaceSet),
    "closing": CLOSING_STRATEGIES,
    "disambiguation": get_args(Disambiguation),
}


def check_covariance3(value: Any, field_name: str) -> tuple[tuple[float, float, float], ...]:
    """Coerce a 3 x 3 list of lists to a symmetric positive definite covariance, or raise."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 3:
        raise InvalidInputError(field_name, "must be 3 rows of 3 numbers", value)
    rows = []
    for r, row in enumerate(value):
        if not isinstance(row, Sequence) or isinstance(row, str) or len(row) != 3:
            raise InvalidInputError(f"{field_name}[{r}]", "must be a row of 3 numbers", row)
        rows.append(tuple(check_finite(x, f"{field_name}[{r}][{c}]") for c, x in enumerate(row)))
    m = np.array(rows, dtype=float)
    if not np.allclose(m, m.T, rtol=1e-9, atol=1e-12 * float(np.max(np.abs(m)) or 1.0)):
        raise InvalidInputError(field_name, "must be symmetric", value)
    try:
        np.linalg.cholesky(m)
    except np.linalg.LinAlgError:
        raise InvalidInputError(field_name, "must be positive definite", value) from None
    return tuple((float(a), float(b), float(c)) for a, b, c in rows)
