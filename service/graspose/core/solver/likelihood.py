"""Candidate probabilities, determinacy and families of poses (``docs/solver.md`` 6a-6b).

The measurement model: the part lies at a pose ``p`` drawn from a prior (uniform over
placements unless ``options.prior`` says more), the hand closes, and each joint that stopped
on the part strictly inside its limits reads ``q = F(p) + e`` with independent noise
``e ~ N(0, sigma^2)`` (``sigma`` the declared joint noise, floored).  Joints at a limit read
the limit whatever ``p`` is and carry no evidence.  A candidate's *mass* is the prior
probability of the poses near it that produce the observed reading,

    mass = integral prior(p) N(q_obs; F(p), sigma^2 I) dp,

computed to first order from its contact constraints (``g_c(p, q) = 0`` for each contact
``c``; :mod:`graspose.core.solver.covariance` has the same rows):

* An **isolated** candidate (the readings observe all three pose directions) has
  ``mass = prior(p) (2 pi)^(3/2) sqrt(det Sigma) exp(-chi^2 / 2) prod_e s_e``, ``Sigma``
  the covariance of the pose given the readings and ``chi^2`` the misfit of redundant
  readings at the pose that fits them best (to first order; not at the candidate's own
  pose, which three of its contacts placed).  ``sqrt(det Sigma)`` is
  ``sigma^3 |det dpose/dq|``: a pose whose reading changes slowly with the pose takes more
  of pose space.  A contact ``e`` that no informative joint carries (a palm contact, a
  second contact on a stopped link, a vertex at a knuckle) is a coincidence: ``s_e`` is the
  share of the Gaussian around the fitted pose in which its gap stays within the
  tolerance (``_coincidences``).
* A **family** (moving along some directions keeps every needed contact, so the reading
  stays the same and verification still passes) has
  ``mass = integral over the family of prior x (2 pi)^(m/2) sqrt(det Sigma_perp)``, the
  transverse covariance over the ``m`` observed directions: its length counts, so a family
  outweighs an isolated pose whenever the noise is small next to the family's extent.

Each informative joint is matched to the one contact that sets its reading (an assignment:
the contacts needing the smallest joint changes, one per joint; for ``simultaneous`` closing
one distal contact may stop several joints), so a touch listed as several contacts (a vertex
at a knuckle) or a near-contact within the tolerance adds no constraint.  Probabilities
are the masses normalised over every candidate of every object in the request (a uniform
prior over the objects).  The pose metric is ``(x, y, L theta)`` with ``L`` the hand's
size, so lengths and volumes compare across directions and objects.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment
from scipy.special import erf

from graspose.core.geometry.kinematics import (
    CORNER_NAMES,
    EDGE_NAMES,
    PALM_CORNER_NAMES,
    HandGeometry,
    hand_geometry,
)
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import (
    BoxPrior,
    Candidate,
    ClosingStrategy,
    Contact,
    FamilyBranch,
    GaussianPrior,
    GraspReading,
    Hand,
    ObjectModel,
    Pose,
    PoseFamily,
    Prior,
    canonical_contacts,
    contact_key,
)
from graspose.core.solver.verify import (
    Tolerances,
    VerifyContext,
    make_context,
    tolerances_for,
    verify_polygons,
)

FloatArray = NDArray[np.float64]

#: The mean and covariance of how far a part moves while every joint closes at once
#: (final minus pre-grasp pose: x, y in m, theta in rad), measured on 200 MuJoCo grasps by
#: ``python bench/physics_slide.py`` (``bench/results/physics_slide.json``).  For
#: ``simultaneous`` closing a prior on the pre-grasp pose is shifted and widened by them.
SLIDE_MEAN = np.array([-0.00384, -0.0174, -0.0201])
SLIDE_COVARIANCE = np.array(
    [
        [2.351e-04, 1.295e-05, -1.420e-04],
        [1.295e-05, 8.212e-05, 2.792e-04],
        [-1.420e-04, 2.792e-04, 2.104e-01],
    ]
)
#: The prior odds of each point where the part touches the hand.  A uniform prior over
#: placements makes a contact beyond those that set the readings a coincidence; real parts
#: rest on the palm, and parts squeezed by fingers closing at once settle where more
#: contacts hold.  Measured by ``python bench/contact_odds.py`` (top-1, exact ties shared, on
#: 100 grasps per set; ``bench/results/contact_odds.json``): odds 1 gives 76 / 78 / 49 / 43 %
#: (VE, EV, noisy, MuJoCo), 4 gives 78 / 80 / 50 / 48 %, 16 and more 78 / 81 / 48 / 49 %.
CONTACT_ODDS = 4.0
#: Singular values below this share of the largest are dependent directions.
_RANK_RTOL = 1e-7
#: Family tracing: points along the family, and how far it may reach (hand sizes).
_TRACE_REACH = 1.5
_REFINE = 3
_REFINE_POINTS = 17
#: Two candidates closer than this (hand sizes) along a family are its two ends: the traced
#: bounds are found to (1.5 / 24) / 16^3 = 1.5e-5 of the hand's size.
_MERGE_TOL = 5e-5

_VERTEX_KINDS = ("vertex_on_palm", "vertex_on_link")


@dataclass(frozen=True)
class _Features:
    """A candidate's contacts resolved to array indices, for vectorised gaps.

    Row ``k`` is either object vertex ``part[k]`` on body ``body[k]``'s edge ``index[k]``
    (``on_body``) or body ``body[k]``'s corner ``index[k]`` on the part's edge ``part[k]``.
    """

    on_body: NDArray[np.bool_]
    body: NDArray[np.int64]
    index: NDArray[np.int64]
    part: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.body.shape[0])

    def subset(self, rows: Sequence[int]) -> _Features:
        r = np.asarray(rows, dtype=np.int64)
        return _Features(self.on_body[r], self.body[r], self.index[r], self.part[r])


def _resolve(c: Contact, geo: HandGeometry, n_vertices: int) -> tuple[bool, int, int, int] | None:
    if c.kind in _VERTEX_KINDS:
        if c.vertex is None or not 0 <= c.vertex < n_vertices:
            return None
        if c.kind == "vertex_on_palm":
            body = 0
        elif c.finger is None or c.link is None:
            return None
        else:
            body = int(geo.finger_bodies[c.finger][c.link])
        face = c.face or "inner"
        if face not in EDGE_NAMES:
            return None
        return True, body, EDGE_NAMES.index(face), c.vertex
    if c.edge is None or not 0 <= c.edge < n_vertices:
        return None
    if c.kind == "palm_point_on_edge" and c.end in PALM_CORNER_NAMES:
        return False, 0, PALM_CORNER_NAMES.index(c.end), c.edge
    named = c.finger is not None and c.link is not None and c.end in CORNER_NAMES
    if c.kind == "link_point_on_edge" and named:
        assert c.finger is not None and c.link is not None and c.end is not None
        body = int(geo.finger_bodies[c.finger][c.link])
        return False, body, CORNER_NAMES.index(c.end), c.edge
    return None


def resolve_contacts(contacts: Sequence[Contact], geo: HandGeometry, n_vertices: int) -> _Features:
    """The contacts that name real features, as :class:`_Features`."""
    rows = [r for r in (_resolve(c, geo, n_vertices) for c in contacts) if r is not None]
    if not rows:
        empty = np.zeros(0, dtype=np.int64)
        return _Features(np.zeros(0, dtype=bool), empty, empty, empty)
    on, body, index, part = zip(*rows, strict=True)
    return _Features(
        np.array(on, dtype=bool),
        np.array(body, dtype=np.int64),
        np.array(index, dtype=np.int64),
        np.array(part, dtype=np.int64),
    )


def contact_gaps(geo: HandGeometry, polygons: FloatArray, features: _Features) -> FloatArray:
    """Signed gaps (P, C) of each contact for parts placed at ``polygons`` (P, V, 2).

    A vertex's gap is its distance outside the body edge's line; a body corner's gap is
    its distance outside the part edge's line (both positive when apart).
    """
    n_v = polygons.shape[1]
    out = np.empty((polygons.shape[0], len(features)))
    v = features.on_body
    if v.any():
        n = geo.normals[features.body[v], features.index[v]]  # (Cv, 2)
        a = geo.corners[features.body[v], features.index[v]]
        p = polygons[:, features.part[v]]  # (P, Cv, 2)
        out[:, v] = np.sum((p - a[None]) * n[None], axis=2)
    e = ~v
    if e.any():
        a = polygons[:, features.part[e]]
        b = polygons[:, (features.part[e] + 1) % n_v]
        d = b - a
        length = np.hypot(d[..., 0], d[..., 1])
        m = np.stack([d[..., 1], -d[..., 0]], axis=-1) / length[..., None]  # outward (CCW)
        corner = geo.corners[features.body[e], features.index[e]]
        out[:, e] = np.sum((corner[None] - a) * m, axis=2)
    return out


@dataclass(frozen=True)
class RankingContext:
    """What ranking needs of one request, computed once for all its candidates."""

    hand: Hand
    reading: GraspReading
    tol: Tolerances
    geo: HandGeometry
    ctx: VerifyContext
    closing: ClosingStrategy
    prior: Prior | None
    family_samples: int
    #: Verification at the noise floor's tolerances: a family's poses keep their contacts
    #: exactly, so they must pass it (under noise, the declared tolerances would let a
    #: determinate pose slide along contacts that hold only within them).
    exact_tol: Tolerances
    exact_ctx: VerifyContext
    #: Hand geometries with each informative joint turned by -h and +h.
    turned: tuple[tuple[HandGeometry, HandGeometry], ...]
    turn_step: float
    scale: float


def informative_joints(hand: Hand, reading: GraspReading, tol: Tolerances) -> list[tuple[int, int]]:
    """The joints (finger, joint) that stopped on the part strictly inside their limits."""
    out = []
    for f, finger in enumerate(hand.fingers):
        for j, (lo, hi) in enumerate(finger.joint_limits):
            q = reading.joint_angles[f][j]
            if reading.torque_flags[f][j] is True and lo + tol.angle < q < hi - tol.angle:
                out.append((f, j))
    return out


def ranking_context(
    hand: Hand,
    reading: GraspReading,
    tol: Tolerances,
    geo: HandGeometry,
    ctx: VerifyContext,
    closing: ClosingStrategy,
    prior: Prior | None = None,
    family_samples: int = 0,
    exact: tuple[Tolerances, VerifyContext] | None = None,
) -> RankingContext:
    """The :class:`RankingContext` of a request (``geo``, ``ctx``: at its reading)."""
    h = 1e-6
    turned = []
    for f, j in informative_joints(hand, reading, tol):
        pair = []
        for sign in (-1.0, 1.0):
            q = [list(row) for row in reading.joint_angles]
            q[f][j] += sign * h
            pair.append(hand_geometry(hand, q))
        turned.append((pair[0], pair[1]))
    if exact is not None:  # the caller's memoised context at the noise floor
        exact_tol, exact_ctx = exact
    else:
        exact_tol = tolerances_for(hand, 0.0)
        same = tol == exact_tol
        exact_ctx = ctx if same else make_context(hand, reading, exact_tol, geo, closing)
    return RankingContext(
        hand,
        reading,
        tol,
        geo,
        ctx,
        closing,
        prior,
        family_samples,
        exact_tol,
        exact_ctx,
        tuple(turned),
        h,
        hand.scale,
    )


@dataclass
class _Rows:
    """The linearised contacts of one candidate, in the metric ``w = (x, y, L theta)``."""

    gaps: FloatArray  # (C,)
    pose: FloatArray  # (C, 3) d gap / d w
    joint: FloatArray  # (C, k) d gap / d q over the informative joints


_STEPS = np.zeros((7, 3))
for _k in range(3):
    _STEPS[1 + 2 * _k, _k] = -1.0
    _STEPS[2 + 2 * _k, _k] = 1.0


def _pose_rows(
    rc: RankingContext, verts: FloatArray, w: FloatArray, features: _Features
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Gaps (C,), their derivatives by ``w`` (C, 3) and the placed polygon (V, 2)."""
    L = rc.scale
    h = 1e-7 * L
    ws = w[None] + h * _STEPS
    ws[:, 2] /= L
    polys = world_from_object(verts, ws)
    g = contact_gaps(rc.geo, polys, features)  # (7, C)
    jp = (g[2::2] - g[1::2]).T / (2 * h)
    return g[0], jp, polys[0]


def _rows(rc: RankingContext, verts: FloatArray, w: FloatArray, features: _Features) -> _Rows:
    gaps, jp, poly = _pose_rows(rc, verts, w, features)
    jq = np.zeros((len(features), len(rc.turned)))
    for k, (lo, hi) in enumerate(rc.turned):
        up = contact_gaps(hi, poly[None], features)[0]
        down = contact_gaps(lo, poly[None], features)[0]
        jq[:, k] = (up - down) / (2 * rc.turn_step)
    return _Rows(gaps, jp, jq)


def _distinct(rows: _Rows) -> list[int]:
    """One row per touch: rows that repeat an earlier one (up to sign) are dropped."""
    stacked = np.concatenate([rows.pose, rows.joint], axis=1)
    if stacked.shape[0] <= 1:
        return list(range(stacked.shape[0]))
    scale = 1e-6 * np.maximum(np.max(np.abs(stacked), axis=1), 1e-300)  # (C,)
    same = np.max(np.abs(stacked[:, None] - stacked[None]), axis=2) <= scale[:, None]
    flipped = np.max(np.abs(stacked[:, None] + stacked[None]), axis=2) <= scale[:, None]
    repeat = same | flipped  # repeat[i, k]: row i repeats row k
    keep: list[int] = []
    for i in range(stacked.shape[0]):
        if not any(repeat[i, k] for k in keep):
            keep.append(i)
    return keep


def _null_space(m: FloatArray) -> FloatArray:
    """An orthonormal basis (3, n) of the directions ``m`` (R, 3) does not see."""
    if m.shape[0] == 0:
        return np.eye(3)
    _, s, vt = np.linalg.svd(m)
    rank = int(np.count_nonzero(s > _RANK_RTOL * s[0])) if s.size and s[0] > 0 else 0
    return np.asarray(vt[rank:].T)


def _rank(m: FloatArray) -> int:
    return 3 - int(_null_space(m).shape[1])


@dataclass
class _Branch:
    direction: FloatArray  # (3,) in w
    needed: list[int]
    path: FloatArray  # (N, 3) in w, from the candidate to the bound
    curve: _PairCurve  # the poses the branch follows
    along: FloatArray  # (N,) the curve parameter of each point of ``path``


@dataclass
class _Analysis:
    candidate: Candidate
    features: _Features
    rows: _Rows
    keep: list[int]
    branches: list[_Branch]
    log_mass: float = -math.inf
    constraints: int = 3
    family: PoseFamily | None = None
    #: Poses (N, 3) the candidate stands for and the share of its mass each holds (N,).
    path: FloatArray | None = None
    weights: FloatArray | None = None
    #: The candidate's contacts, up to the part's symmetry (:func:`_configuration_key`).
    configuration: tuple[Any, ...] = ()
    #: An isolated candidate's pose fitted to its readings (3,) and that pose's covariance
    #: (3, 3; metric ``w``): where its posterior peaks, and how wide the peak is.
    fitted: FloatArray | None = None
    fitted_covariance: FloatArray | None = None


def rank_candidates(
    rc: RankingContext, objects: Sequence[ObjectModel], candidates: Sequence[Candidate]
) -> tuple[list[Candidate], bool, list[str]]:
    """The candidates with probabilities as scores, best first; determinacy; warnings.

    A candidate on another's family (the same poses reached from its other end) is
    dropped: the family is one answer.
    """
    by_id = {o.id: o for o in objects}
    analyses: list[_Analysis] = []
    warnings: list[str] = []
    for object_id in dict.fromkeys(c.object_id for c in candidates):
        obj = by_id[object_id]
        # in the order of their contact configurations, so that which end of a family
        # speaks for it does not depend on the order the search (or a memory hit) found them
        keyed = sorted(
            ((_configuration_key(obj, c), c) for c in candidates if c.object_id == object_id),
            key=lambda kc: kc[0],
        )
        mine = [c for _, c in keyed]
        try:
            with np.errstate(all="ignore"):
                analyses.extend(_analyse_object(rc, obj, mine, [k[0] for k, _ in keyed]))
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            # numbers beyond any physical hand (the input rules let them through): the
            # candidates stand, unranked, and the answer says so
            warnings.append(f"ranking: the candidates of {object_id} could not be weighed")
            analyses.extend(_unweighed(c) for c in mine)
    if not analyses:
        return [], False, warnings
    # a part with n-fold symmetry lies on the same points under n poses: under a uniform
    # prior over poses its every placement is n times as likely (a prior sums its images)
    # a 3-D part's slice on one of its stable faces: that face's prior probability
    faces = np.array([_log_face(by_id[a.candidate.object_id]) for a in analyses])
    bare = np.array([a.log_mass for a in analyses]) + faces
    logs = bare + np.array([math.log(_n_images(by_id[a.candidate.object_id])) for a in analyses])
    if rc.prior is not None:
        priors = [_log_prior(rc, by_id[a.candidate.object_id], a) for a in analyses]
        with_prior = bare + np.array(priors)
        if np.isfinite(with_prior).any():
            logs = with_prior
        else:
            warnings.append("prior: every candidate lies outside the prior; ranked without it")
    top = float(np.max(logs))
    if not math.isfinite(top):
        probs = np.full(len(analyses), 1.0 / len(analyses))
    else:
        w = np.exp(logs - top)
        probs = w / w.sum()
    order = sorted(range(len(analyses)), key=lambda i: (-probs[i], i))
    out = [
        replace(
            analyses[i].candidate,
            score=round(float(probs[i]), 6),
            constraints=analyses[i].constraints,
            family=analyses[i].family,
        )
        for i in order
    ]
    determinate = all(a.family is None and a.constraints == 3 for a in analyses)
    return out, determinate, warnings


def _log_face(obj: ObjectModel) -> float:
    """The log prior probability of the stable face ``obj`` is the slice of (0 for a
    planar part)."""
    if obj.section is None:
        return 0.0
    return math.log(max(obj.section.probability, 1e-300))


def _analyse_object(
    rc: RankingContext,
    obj: ObjectModel,
    candidates: list[Candidate],
    configurations: list[tuple[Any, ...]],
) -> list[_Analysis]:
    """The analyses of one object's ``candidates``; ``configurations``: each one's contacts
    (:func:`_configuration_key` without the pose)."""
    verts = obj.vertex_array
    L = rc.scale
    exact = rc.exact_tol.distance
    analyses: list[_Analysis] = []
    features_of: list[_Features] = []
    duties = _duties(rc)
    trials: list[tuple[int, _Move]] = []
    trial_poses: list[FloatArray] = []
    for ci, c in enumerate(candidates):
        features = resolve_contacts(c.contacts, rc.geo, len(verts))
        features_of.append(features)
        w0 = _w(c.pose.as_array(), L)
        rows = _rows(rc, verts, w0, features)
        keep = _distinct(rows)
        analyses.append(_Analysis(c, features, rows, keep, [], configuration=configurations[ci]))
        # moves that keep two independent contacts and leave or keep the others; each
        # that verifies a small step away starts a branch of a family at the candidate
        for move in _pair_moves(rows, keep, _covers(rc, features), duties):
            curve = _PairCurve(rc.geo, verts, features.subset(move.pair), c.pose.as_array(), move)
            # far enough that every contact it leaves is clearly apart (3 tolerances)
            step = curve.poses(np.array([min(move.step_for(3.0 * exact + 1e-6 * L), 0.05 * L)]), L)
            if step is not None and np.all(np.isfinite(step)):
                trials.append((ci, move))
                trial_poses.append(step[0])
    if trials:
        ok = verify_polygons(rc.exact_ctx, world_from_object(verts, np.array(trial_poses)))
        started = [(ci, move) for (ci, move), good in zip(trials, ok.tolist(), strict=True) if good]
        curves = [
            _PairCurve(
                rc.geo,
                verts,
                features_of[ci].subset(move.pair),
                analyses[ci].candidate.pose.as_array(),
                move,
            )
            for ci, move in started
        ]
        traced = _trace_all(rc, verts, curves)
        for (ci, move), curve, (path, along) in zip(started, curves, traced, strict=True):
            if _length(path) >= 3.0 * exact + 1e-6 * L:  # else: within tolerance
                branch = _Branch(move.direction, move.needed, path, curve, along)
                analyses[ci].branches.append(branch)
    # A branch that runs along another candidate's branch (the same curve seen from its
    # other end) is dropped; a family candidate left with no branch of its own and lying
    # on another's family is the same answer.
    # within the fit of the other end's own contacts, and the precision of a traced bound
    tol = max(rc.tol.distance, _MERGE_TOL * L)
    period = 2 * math.pi * L

    def on_path(pose: FloatArray, path: FloatArray) -> bool:
        return any(_near_path(_w(p, L), path, tol, period) for p in symmetric_images(obj, pose))

    dropped: set[int] = set()
    for i, a in enumerate(analyses):
        if i in dropped or not a.branches:
            continue
        joined = _union(a.branches)
        for j in range(i + 1, len(analyses)):
            b = analyses[j]
            if j in dropped or not b.branches:
                continue
            if not on_path(b.candidate.pose.as_array(), joined):
                continue
            b.branches = [
                br
                for br in b.branches
                if not (
                    on_path(_native(br.path[-1], L), joined)
                    or on_path(a.candidate.pose.as_array(), br.path)
                )
            ]
            if not b.branches:
                dropped.add(j)
    out = []
    for i, a in enumerate(analyses):
        if i in dropped:
            continue
        if a.branches:
            _family_mass(rc, a)
        else:
            _isolated_mass(rc, a)
        a.log_mass += math.log(CONTACT_ODDS) * touch_points(rc, verts, a.candidate)
        out.append(a)
    _weigh_each_peak_once(obj, out, rc.scale)
    return out


def _weigh_each_peak_once(obj: ObjectModel, analyses: list[_Analysis], L: float) -> None:
    """Isolated candidates of one configuration (the same contacts, up to the part's
    symmetry) whose fitted poses lie within one standard deviation of each other are one
    peak of the posterior, placed twice through different triples (under noise each
    triple's placement lands elsewhere).  The heaviest carries the peak's mass; the others
    stay listed (one of them may be nearer the truth) with none of their own.  Dropping
    them cost recall within 2 mm in 1-2 of 300 noisy grasps (``docs/benchmarks.md``)."""
    order = sorted(range(len(analyses)), key=lambda i: (-analyses[i].log_mass, i))
    carriers: list[_Analysis] = []
    for i in order:
        a = analyses[i]
        if a.branches or a.fitted is None or not math.isfinite(a.log_mass):
            continue
        # the contacts first: comparing two peaks costs more
        if any(b.configuration == a.configuration and _same_peak(obj, a, b, L) for b in carriers):
            a.log_mass = -math.inf
        else:
            carriers.append(a)


def _same_peak(obj: ObjectModel, a: _Analysis, b: _Analysis, L: float) -> bool:
    """Whether ``a``'s fitted pose, or a symmetric image of it, is within one standard
    deviation of ``b``'s under ``b``'s fitted covariance."""
    assert a.fitted is not None and b.fitted is not None and b.fitted_covariance is not None
    for image in symmetric_images(obj, a.fitted):
        d = _w(_wrapped(image - b.fitted), L)
        try:
            m2 = float(d @ np.linalg.solve(b.fitted_covariance, d))
        except np.linalg.LinAlgError:
            continue
        if m2 <= 1.0:
            return True
    return False


def touch_points(rc: RankingContext, verts: FloatArray, c: Candidate) -> int:
    """How many distinct points the part touches the hand at (one touch listed as several
    contacts, a vertex at a knuckle seen by two faces and two corners, is one point)."""
    features = resolve_contacts(c.contacts, rc.geo, len(verts))
    if len(features) == 0:
        return 0
    world = world_from_object(verts, c.pose.as_array())
    on = features.on_body
    pts = np.where(on[:, None], world[features.part], rc.geo.corners[features.body, features.index])
    tol = max(10.0 * rc.tol.distance, 1e-6 * rc.scale)
    distinct: list[FloatArray] = []
    for p in pts:
        if not any(float(np.hypot(*(p - q))) <= tol for q in distinct):
            distinct.append(p)
    return len(distinct)


@dataclass(frozen=True)
class _Move:
    """A way out of a candidate: keep ``pair`` (two independent contacts), move along
    ``direction`` (w metric); ``needed``: the pair and the contacts that stay with it."""

    pair: list[int]
    needed: list[int]
    direction: FloatArray
    #: How fast (m per m along ``direction``) the slowest contact it leaves parts.
    parting: float

    def step_for(self, gap: float) -> float:
        """The step along the move that opens every contact it leaves by ``gap``."""
        return gap / self.parting if self.parting > 0 else gap


#: Duties are finger indices, and body indices offset by this (a sensed body's contact).
_BODY_DUTY = 1000


def _covers(rc: RankingContext, features: _Features) -> list[frozenset[int]]:
    """For each contact, which of the reading's *duties* it can carry on its own.

    A duty is a finger whose joints stopped on the part (it needs a contact on the link of
    its last stopped joint or beyond: without one, turning that joint would be free) or a
    body that binary contact sensing flags.  A contact carries the duty of its finger's
    stopped joints when it lies distal enough, and of its own body's flag.
    """
    geo, reading = rc.geo, rc.reading
    out = []
    for k in range(len(features)):
        body = int(features.body[k])
        duties: set[int] = set()
        finger, link = int(geo.body_finger[body]), int(geo.body_link[body])
        if finger >= 0:
            flags = reading.torque_flags[finger]
            last = max((j for j, f in enumerate(flags) if f is True), default=-1)
            if last >= 0 and link >= last:
                duties.add(finger)
        out.append(frozenset(duties | {_BODY_DUTY + body}))
    return out


def _duties(rc: RankingContext) -> frozenset[int]:
    """The duties (see :func:`_covers`) a branch's contacts must carry between them."""
    reading, geo = rc.reading, rc.geo
    need = {f for f, flags in enumerate(reading.torque_flags) if any(x is True for x in flags)}
    if reading.palm_contact is True:
        need.add(_BODY_DUTY)
    if reading.link_contacts is not None:
        for f, row in enumerate(reading.link_contacts):
            for j, flag in enumerate(row):
                if flag is True:
                    need.add(_BODY_DUTY + int(geo.finger_bodies[f][j]))
    return frozenset(need)


def _pair_moves(
    rows: _Rows, keep: list[int], covers: list[frozenset[int]], duties: frozenset[int]
) -> list[_Move]:
    """Moves that keep two independent contacts and part from (or keep) every other.

    A branch of a family keeps some contacts and leaves the rest: dropping one at a time
    would miss an edge lying flat on a straight finger (two contacts on one line leave
    together), so every pair of kept contacts is tried, each way along its free direction
    (the cross product of their rows).  The contacts a move keeps must carry every duty
    of the reading (:func:`_covers`): a stopped finger left with no contact of its own
    would be explained only by a contact within the tolerance, which under noise would
    let a determinate pose slide.
    """
    out: list[_Move] = []
    r = rows.pose[keep]
    if r.shape[0] < 2:
        return out
    scale = 1e-9 * float(np.max(np.abs(r)))
    all_covers = frozenset().union(*(covers[k] for k in keep))
    if not duties <= all_covers:
        return out
    k = r.shape[0]
    norms = np.linalg.norm(r, axis=1)
    crosses = np.cross(r[:, None, :], r[None, :, :])  # (K, K, 3): each pair's free direction
    sizes = np.linalg.norm(crosses, axis=2)
    independent = sizes > 1e-6 * norms[:, None] * norms[None, :]
    units = crosses / np.where(independent, sizes, 1.0)[..., None]
    changes = np.einsum("abj,ij->abi", units, r)  # (K, K, K): how each contact's gap moves
    cov = [covers[i] for i in keep]
    for a in range(k):
        for b in range(a + 1, k):
            if not independent[a, b]:
                continue  # the same constraint twice
            base = cov[a] | cov[b]
            if not duties <= base:  # only contacts that stay with the pair can make it up
                still = np.flatnonzero(np.abs(changes[a, b]) <= scale)
                if not duties <= base.union(*(cov[i] for i in still.tolist())):
                    continue
            for sign in (1.0, -1.0):
                change = sign * changes[a, b]
                change[a] = change[b] = 0.0
                # a contact whose line it would cross may end first (a vertex at a body's
                # corner): verification decides
                staying = [i for i in range(k) if i not in (a, b) and abs(change[i]) <= scale]
                carried = base.union(*(cov[i] for i in staying)) if staying else base
                if not duties <= carried:
                    continue  # a stopped finger or a sensed body would lose its contact
                d = sign * units[a, b]
                if any(float(d @ m.direction) > 0.999 for m in out):
                    continue  # the same way out through another pair
                leaving = change[change > scale]
                parting = float(np.min(leaving)) if leaving.size else 0.0
                kept = [a, b, *staying]
                out.append(_Move([keep[a], keep[b]], [keep[i] for i in kept], d, parting))
    return out


class _PairCurve:
    """The poses that keep two contacts at the reading: for each theta the translation
    solves two linear equations (a vertex on a body edge's line, or a body corner on a
    part edge's line), so the curve is a graph over theta; when both equations keep
    fixed parallel normals it is a translation along them at fixed theta.
    """

    def __init__(
        self,
        geo: HandGeometry,
        verts: FloatArray,
        pair: _Features,
        pose: FloatArray,
        move: _Move,
    ) -> None:
        self.verts = verts
        self.pose = pose
        self.rows: list[tuple[bool, FloatArray, FloatArray]] = []
        for k in range(2):
            body, index, part = int(pair.body[k]), int(pair.index[k]), int(pair.part[k])
            if pair.on_body[k]:
                n = geo.normals[body, index]
                self.rows.append((True, n, np.array([float(n @ geo.corners[body, index])])))
            else:
                a, b = verts[part], verts[(part + 1) % verts.shape[0]]
                d = b - a
                m0 = np.array([d[1], -d[0]]) / math.hypot(float(d[0]), float(d[1]))
                corner = geo.corners[body, index]
                self.rows.append((False, m0, np.array([corner[0], corner[1], float(m0 @ a)])))
            self.part = part
        self.parts = [int(pair.part[0]), int(pair.part[1])]
        d = move.direction
        # two contacts with parallel normals (two faces, or two edges at a fixed turn) keep
        # the turn: the curve is a slide along them
        self.translation = abs(float(d[2])) <= 1e-9 * float(np.linalg.norm(d))
        if self.translation:
            self.sense = d[:2] / float(np.linalg.norm(d[:2]))
        else:
            self.sense = np.array([1.0 if d[2] >= 0 else -1.0])

    def poses(self, s: FloatArray, L: float) -> FloatArray | None:
        """Poses (N, 3) at distances ``s`` (N,) along the curve (translation: metres;
        else ``L`` times the turn), None where the equations are singular (all of them)."""
        if self.translation:
            t = self.pose[:2][None] + s[:, None] * self.sense[None]
            return np.concatenate([t, np.full((s.size, 1), self.pose[2])], axis=1)
        theta = self.pose[2] + self.sense[0] * s / L
        c, sn = np.cos(theta), np.sin(theta)
        rows = np.empty((s.size, 2, 2))
        rhs = np.empty((s.size, 2))
        for k, (on_body, normal, data) in enumerate(self.rows):
            v = self.verts[self.parts[k]]
            if on_body:  # n . (R v + t) = n . a
                rows[:, k] = normal[None]
                rv = np.stack([c * v[0] - sn * v[1], sn * v[0] + c * v[1]], axis=1)
                rhs[:, k] = data[0] - rv @ normal
            else:  # m . (K - R a - t) = 0 with m = R m0: m . t = m . K - m0 . a
                m = np.stack([c * normal[0] - sn * normal[1], sn * normal[0] + c * normal[1]], 1)
                rows[:, k] = m
                rhs[:, k] = m @ data[:2] - data[2]
        det = rows[:, 0, 0] * rows[:, 1, 1] - rows[:, 0, 1] * rows[:, 1, 0]
        if np.all(np.abs(det) < 1e-12):
            return None
        safe = np.where(np.abs(det) < 1e-12, np.nan, det)
        tx = (rhs[:, 0] * rows[:, 1, 1] - rows[:, 0, 1] * rhs[:, 1]) / safe
        ty = (rows[:, 0, 0] * rhs[:, 1] - rhs[:, 0] * rows[:, 1, 0]) / safe
        return np.stack([tx, ty, theta], axis=1)


def _configuration_key(obj: ObjectModel, c: Candidate) -> tuple[Any, ...]:
    contacts = canonical_contacts(frozenset(c.contacts), len(obj.vertices), obj.symmetry_shift)
    return (tuple(sorted(contact_key(x) for x in contacts)), c.pose.x, c.pose.y, c.pose.theta)


def _unweighed(c: Candidate) -> _Analysis:
    """A candidate that could not be weighed: no mass, no known constraints."""
    empty = np.zeros(0, dtype=np.int64)
    features = _Features(np.zeros(0, dtype=bool), empty, empty, empty)
    rows = _Rows(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 0)))
    a = _Analysis(c, features, rows, [], [], constraints=0)
    a.path = c.pose.as_array()[None]
    a.weights = np.ones(1)
    return a


def _union(branches: list[_Branch]) -> FloatArray:
    """The branches' paths joined through the candidate, for nearness tests (N, 3)."""
    parts = [branches[0].path[::-1]] + [b.path[1:] for b in branches[1:]]
    joined = []
    for k, p in enumerate(parts):
        joined.append(p)
        if k + 1 < len(parts):
            joined.append(branches[0].path[:1])
    return np.concatenate(joined, axis=0)


def _w(pose: FloatArray, L: float) -> FloatArray:
    return np.array([pose[0], pose[1], pose[2] * L])


def _native(w: FloatArray, L: float) -> FloatArray:
    return np.array([w[0], w[1], w[2] / L])


def _near_path(w: FloatArray, path: FloatArray, tol: float, period: float) -> bool:
    """Whether ``w`` lies within ``tol`` of the polyline ``path`` (N, 3) (the third
    coordinate modulo ``period``)."""
    a = path[:-1] if path.shape[0] > 1 else path
    d = path[1:] - path[:-1] if path.shape[0] > 1 else np.zeros_like(path)
    rel = w[None] - a
    rel[:, 2] = (rel[:, 2] + 0.5 * period) % period - 0.5 * period
    t = np.sum(rel * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-300)
    gap = rel - np.clip(t, 0.0, 1.0)[:, None] * d
    return bool(np.min(np.linalg.norm(gap, axis=1)) <= tol)


@dataclass(frozen=True)
class _Explained:
    """Which contacts set the informative joints' readings, and how well they fit them."""

    #: The contacts (indices into the candidate's rows) that set the readings.
    chosen: list[int]
    #: The misfit of the readings at the pose near the candidate that fits them best.
    chi2: float
    #: That pose's offset from the candidate's (3,), in the metric ``w``.
    step: FloatArray


def _explaining(rc: RankingContext, rows: _Rows, keep: list[int]) -> _Explained:
    """Which contact sets each informative joint's reading, and the readings' misfit.

    Each informative joint stopped when one contact on the bodies it turns closed; the
    contact that needs the smallest change of the joint to close exactly is taken, one
    distinct contact per joint (an assignment), so a touch listed several times, or a
    near-contact within the tolerance, is not counted twice.

    ``chi^2`` is the misfit of the readings at the pose near the candidate that fits them
    best: to first order, joint ``j`` closes its contact ``r`` after turning by
    ``(gap_r + d gap_r/dw . dw) / (d gap_r / d q_j)`` when the part is moved by ``dw``, and
    ``chi^2 = min_dw sum_j (that / sigma)^2 + |dw / tol|^2``: the candidate stands for the
    poses within its distance tolerance, so the offset has a Gaussian prior of that width
    and the fit cannot carry it to another placement.  The candidate's own pose was placed
    from three of its contacts; its misfit at that pose alone would charge the truth for
    where the noise put those three.  Noise-free the tolerance is a few float widths and
    this is the misfit at the pose.  A joint no contact turns adds ``(angle tolerance /
    sigma)^2``.
    """
    k = rows.joint.shape[1]
    if k == 0 or not keep:
        return _Explained([], 0.0, np.zeros(3))
    moving = np.abs(rows.joint[keep]) > 1e-9  # (R, k)
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(moving, rows.gaps[keep][:, None] / rows.joint[keep], np.inf)
    cost = np.where(np.isfinite(delta), delta * delta, 1e6)
    if rc.closing == "simultaneous":
        # every joint closes at once: one contact on a distal link can stop them all
        r_idx = np.argmin(cost, axis=0)
        k_idx = np.arange(k)
    else:
        r_idx, k_idx = linear_sum_assignment(cost)
    sigma = rc.tol.sigma
    chosen: list[int] = []
    chi2 = (k - len(k_idx)) * (rc.tol.angle / sigma) ** 2  # joints left without a contact
    fit_rows: list[FloatArray] = []  # d(joint change) / dw of each joint's contact
    fit_turns: list[float] = []  # the joint change that closes it at the candidate's pose
    for r, j in zip(r_idx.tolist(), k_idx.tolist(), strict=True):
        if np.isfinite(delta[r, j]):
            if keep[r] not in chosen:
                chosen.append(keep[r])
            fit_rows.append(rows.pose[keep[r]] / rows.joint[keep[r], j])
            fit_turns.append(float(delta[r, j]))
        else:
            chi2 += (rc.tol.angle / sigma) ** 2
    step = np.zeros(3)
    if fit_rows:
        # the candidate stands for the poses within its tolerance: the offset has a
        # Gaussian prior of that width, so the fit cannot carry it to another placement
        reach = max(rc.tol.distance, 1e-300)
        a, turns = np.array(fit_rows), np.array(fit_turns)
        with np.errstate(all="ignore"):
            damped = np.concatenate([a / sigma, np.eye(3) / reach])
            target = np.concatenate([-turns / sigma, np.zeros(3)])
            step = np.linalg.lstsq(damped, target, rcond=_RANK_RTOL)[0]
            misfit = turns + a @ step
        if not np.all(np.isfinite(misfit)):
            raise ArithmeticError("the readings' fit is not finite")
        chi2 += float(misfit @ misfit) / sigma**2 + float(step @ step) / reach**2
    return _Explained(chosen, chi2, np.asarray(step))


def _sensed(rc: RankingContext, features: _Features, keep: list[int]) -> list[int]:
    """The kept contacts on bodies that binary contact sensing reports touching."""
    reading, geo = rc.reading, rc.geo
    bodies: set[int] = set()
    if reading.palm_contact is True:
        bodies.add(0)
    if reading.link_contacts is not None:
        for f, row in enumerate(reading.link_contacts):
            bodies.update(int(geo.finger_bodies[f][j]) for j, x in enumerate(row) if x is True)
    return [i for i in keep if int(features.body[i]) in bodies]


def _pose_covariance(
    rc: RankingContext, rows: _Rows, basis: FloatArray, chosen: list[int]
) -> FloatArray:
    """The covariance (m, m) over the ``m`` directions of ``basis`` (3, m) of the pose the
    readings of the ``chosen`` contacts give, floored (metric ``w``)."""
    sigma = rc.tol.sigma
    m = basis.shape[1]
    floor = np.float64(sigma * sigma * rc.scale) ** 2
    if not chosen:
        return np.asarray(floor * np.eye(m))
    a = np.linalg.pinv(rows.pose[chosen] @ basis, rcond=_RANK_RTOL) @ rows.joint[chosen]
    return np.asarray(sigma * sigma * (a @ a.T) + floor * np.eye(m))


def _covariance_volume(
    rc: RankingContext, rows: _Rows, basis: FloatArray, chosen: list[int]
) -> float:
    """``log((2 pi)^(m/2) sqrt(det Sigma))`` over the ``m`` directions of ``basis`` (3, m):
    ``Sigma`` the pose covariance the readings of the ``chosen`` contacts give, floored."""
    if basis.shape[1] == 0:
        return 0.0
    with np.errstate(all="ignore"):
        return _log_volume(_pose_covariance(rc, rows, basis, chosen))


def _log_volume(cov: FloatArray) -> float:
    """``log((2 pi)^(m/2) sqrt(det cov))``; -inf for a covariance that is not finite (a hand
    far outside any physical size) or not positive."""
    with np.errstate(all="ignore"):
        if not np.all(np.isfinite(cov)):
            return -math.inf
        sign, logdet = np.linalg.slogdet(2 * math.pi * cov)
    return 0.5 * float(logdet) if sign > 0 and math.isfinite(logdet) else -math.inf


def _coincidences(
    rc: RankingContext, a: _Analysis, explained: _Explained, cov: FloatArray
) -> float:
    """The log share of the candidate's poses at which its other contacts hold too.

    A contact that no reading explains and no sensing reports (a second contact on a link
    whose joint another contact stopped, a vertex at a knuckle, a palm contact) is listed
    because it is within the tolerance at the candidate's pose.  The readings put the part
    in a Gaussian around the pose that fits them (``explained.step`` from the candidate's),
    and only the share of it in which that contact's gap is within the tolerance is this
    configuration.  The gap is Gaussian there: its mean at the fitted pose, its variance
    from the pose covariance and the noise of the joints that move its body.  A contact
    that holds exactly where the readings fit keeps nearly all (0.997 when the tolerance is
    three of its standard deviations); one that the fit opens or presses past the tolerance
    keeps little, so a fit that only works by leaving the candidate's other contacts is not
    taken at its word.  The shares multiply.  ``cov``: the pose covariance (3, 3) the
    readings of ``explained.chosen`` give.
    """
    sensed = set(_sensed(rc, a.features, a.keep))
    extra = [i for i in a.keep if i not in explained.chosen and i not in sensed]
    if not extra or not explained.chosen:
        return 0.0
    rows, sigma, tol = a.rows, rc.tol.sigma, rc.tol.distance
    with np.errstate(all="ignore"):
        mean = rows.gaps[extra] + rows.pose[extra] @ explained.step
        var = np.einsum("ci,ij,cj->c", rows.pose[extra], cov, rows.pose[extra])
        var = var + sigma * sigma * np.sum(rows.joint[extra] ** 2, axis=1)
        width = np.sqrt(2.0 * np.maximum(var, 1e-300))  # sqrt(2) standard deviations
        share = 0.5 * (erf((tol - mean) / width) - erf((-tol - mean) / width))
    if not np.all(np.isfinite(share)):
        raise ArithmeticError("a contact's share is not finite")
    return float(np.sum(np.log(np.maximum(share, 1e-300))))


def _isolated_mass(rc: RankingContext, a: _Analysis) -> None:
    explained = _explaining(rc, a.rows, a.keep)
    chosen = explained.chosen
    with np.errstate(all="ignore"):
        cov = _pose_covariance(rc, a.rows, np.eye(3), chosen)
    a.log_mass = _log_volume(cov) - 0.5 * explained.chi2 + _coincidences(rc, a, explained, cov)
    # what fixes the pose: the contacts that set the readings, and any the hand sensed
    fixing = sorted(set(chosen) | set(_sensed(rc, a.features, a.keep)))
    a.constraints = _rank(a.rows.pose[fixing]) if fixing else 0
    a.path = a.candidate.pose.as_array()[None]
    a.weights = np.ones(1)
    a.fitted = _native(_w(a.candidate.pose.as_array(), rc.scale) + explained.step, rc.scale)
    a.fitted_covariance = cov


def _family_mass(rc: RankingContext, a: _Analysis) -> None:
    """Each branch: its length times the transverse volume; the family: their sum."""
    L = rc.scale
    logs = []
    points: list[FloatArray] = []
    weights: list[FloatArray] = []
    for br in a.branches:
        length = _length(br.path)
        transverse = _null_space(br.direction[None])
        explained = _explaining(rc, a.rows, br.needed)
        log_v = _covariance_volume(rc, a.rows, transverse, explained.chosen)
        logs.append(math.log(max(length, 1e-300)) + log_v - 0.5 * explained.chi2)
        seg = np.linalg.norm(np.diff(br.path, axis=0), axis=1)
        wts = np.zeros(br.path.shape[0])
        wts[:-1] += 0.5 * seg
        wts[1:] += 0.5 * seg
        points.append(br.path)
        weights.append(wts * math.exp(logs[-1] - math.log(max(length, 1e-300))))
    top = max(logs)
    a.log_mass = top + math.log(sum(math.exp(v - top) for v in logs))
    a.constraints = min(_rank(a.rows.pose[br.needed]) for br in a.branches)
    path_w = np.concatenate(points, axis=0)
    wts_all = np.concatenate(weights)
    a.path = np.array([_native(w, L) for w in path_w])
    a.weights = wts_all / max(float(wts_all.sum()), 1e-300)
    samples: tuple[Pose, ...] = ()
    if rc.family_samples > 0:
        spread = _spread(a.branches, rc.family_samples, L)
        samples = tuple(Pose(*(float(x) for x in p)) for p in spread)
    a.family = PoseFamily(
        branches=tuple(
            FamilyBranch(
                direction=(float(br.direction[0]), float(br.direction[1]), float(br.direction[2])),
                length=_length(br.path),
                end=Pose(*(float(x) for x in _native(br.path[-1], L))),
            )
            for br in a.branches
        ),
        samples=samples,
    )


def _spread(branches: list[_Branch], n: int, L: float) -> list[FloatArray]:
    """``n`` poses (each (3,)) evenly spaced by arc length along ``branches`` taken in turn.

    Each is a point of its branch's curve (the poses that keep its two contacts), not of the
    polyline through the traced points: a chord between two of them leaves the curve, and
    with it the reading, by more than the zero-noise tolerance.
    """
    segs = [(br, i) for br in branches for i in range(br.path.shape[0] - 1)]
    if not segs:
        return [_native(branches[0].path[0], L)] * n
    lengths = np.array([float(np.linalg.norm(br.path[i + 1] - br.path[i])) for br, i in segs])
    s = np.concatenate([[0.0], np.cumsum(lengths)])
    out = []
    for t in np.linspace(0.0, s[-1], n):
        k = int(min(np.searchsorted(s, t, side="right") - 1, len(segs) - 1))
        u = 0.0 if lengths[k] == 0 else min((t - s[k]) / lengths[k], 1.0)
        br, i = segs[k]
        along = br.along[i] + u * (br.along[i + 1] - br.along[i])
        pose = br.curve.poses(np.array([along]), L)
        on_curve = pose is not None and bool(np.isfinite(pose).all())
        out.append(pose[0] if on_curve and pose is not None else _native(br.path[i], L))
    return out


def _trace_all(
    rc: RankingContext, verts: FloatArray, curves: list[_PairCurve]
) -> list[tuple[FloatArray, FloatArray]]:
    """Follow each branch from its candidate while it verifies: its points (N, 3, w metric)
    from the candidate to the bound, and their curve parameters (N,).

    Each curve is sampled on a grid (finer near the candidate) and every curve's samples
    are verified in one batch; the interval where a curve first fails is resampled
    (:data:`_REFINE` rounds of :data:`_REFINE_POINTS`), again all curves at once.
    """
    L = rc.scale
    eps = 2.0 * rc.exact_tol.distance + 1e-6 * L
    reach = _TRACE_REACH * L
    grid = np.concatenate(
        [[0.0], np.geomspace(eps, 0.05 * L, 12), np.linspace(0.05 * L, reach, 25)[1:]]
    )
    grids: list[FloatArray | None] = [grid] * len(curves)
    kept: list[list[float]] = [[0.0] for _ in curves]
    for _ in range(_REFINE + 1):
        batch: list[FloatArray] = []
        spans: list[tuple[int, int, NDArray[np.bool_]]] = []  # curve, offset, its finite mask
        for i, (curve, s) in enumerate(zip(curves, grids, strict=True)):
            if s is None:
                continue
            poses = curve.poses(s[1:], L)
            if poses is None:
                grids[i] = None
                continue
            finite = np.all(np.isfinite(poses), axis=1)
            spans.append((i, sum(len(b) for b in batch), finite))
            batch.append(poses[finite])
        if not spans:
            break
        stacked = np.concatenate(batch, axis=0)
        ok_all = (
            verify_polygons(rc.exact_ctx, world_from_object(verts, stacked))
            if stacked.shape[0]
            else np.zeros(0, dtype=bool)
        )
        for i, offset, finite in spans:
            s = grids[i]
            assert s is not None
            ok = np.zeros(s.size - 1, dtype=bool)
            ok[finite] = ok_all[offset : offset + int(finite.sum())]
            bad = np.flatnonzero(~ok)
            if bad.size == 0:
                kept[i].extend(s[1:].tolist())
                grids[i] = None
                continue
            first = int(bad[0])
            kept[i].extend(s[1 : first + 1].tolist())
            lo, hi = s[first], s[first + 1]
            grids[i] = None if hi - lo <= 1e-7 * L else np.linspace(lo, hi, _REFINE_POINTS)
    out = []
    for curve, ks in zip(curves, kept, strict=True):
        along = np.array(ks)
        poses = curve.poses(along, L)
        assert poses is not None
        out.append((np.array([_w(p, L) for p in poses]), along))
    return out


def _length(path: FloatArray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


# --------------------------------------------------------------------------- the prior


def _n_images(obj: ObjectModel) -> int:
    return len(obj.vertices) // obj.symmetry_shift


def symmetric_images(obj: ObjectModel, pose: FloatArray) -> list[FloatArray]:
    """``pose`` and the other poses that put a symmetric part on the same points."""
    shift = obj.symmetry_shift
    n = len(obj.vertices)
    if shift >= n:
        return [pose]
    verts = obj.vertex_array
    world = world_from_object(verts, pose)
    out = [pose]
    for m in range(shift, n, shift):
        target = np.roll(world, -m, axis=0)  # vertex i lands where vertex i + m was
        out.append(_fit_pose(verts, target))
    return out


def _fit_pose(src: FloatArray, dst: FloatArray) -> FloatArray:
    """The rigid planar pose taking points ``src`` (V, 2) onto ``dst`` (V, 2) (least squares)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - cs, dst - cd
    theta = math.atan2(float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])), float(np.sum(a * b)))
    c, s = math.cos(theta), math.sin(theta)
    t = cd - np.array([c * cs[0] - s * cs[1], s * cs[0] + c * cs[1]])
    return np.array([t[0], t[1], theta])


def _wrapped(delta: FloatArray) -> FloatArray:
    out = np.array(delta, dtype=float)
    out[..., 2] = (out[..., 2] + math.pi) % (2 * math.pi) - math.pi
    return out


def effective_prior(prior: Prior, closing: ClosingStrategy) -> Prior:
    """The prior on the *final* pose: the same for ``sequential`` closing (the part does
    not move); shifted and widened by the measured slide for ``simultaneous``."""
    if closing == "sequential":
        return prior
    if isinstance(prior, GaussianPrior):
        mean = prior.mean.as_array() + SLIDE_MEAN
        cov = np.array(prior.covariance) + SLIDE_COVARIANCE
        rows = tuple((float(r[0]), float(r[1]), float(r[2])) for r in cov)
        return GaussianPrior(Pose(*(float(x) for x in mean)), rows)
    spread = 2.0 * np.sqrt(np.diag(SLIDE_COVARIANCE))
    low = prior.low.as_array() + SLIDE_MEAN - spread
    high = prior.high.as_array() + SLIDE_MEAN + spread
    high[2] = min(high[2], low[2] + 2 * math.pi)
    return BoxPrior(Pose(*low), Pose(*high))


def _log_prior(rc: RankingContext, obj: ObjectModel, a: _Analysis) -> float:
    assert rc.prior is not None
    prior = effective_prior(rc.prior, rc.closing)
    logs: list[float] = []
    assert a.path is not None and a.weights is not None
    for pose, weight in zip(a.path, a.weights, strict=True):
        for image in symmetric_images(obj, pose):
            if isinstance(prior, GaussianPrior):
                cov = np.array(prior.covariance)
                delta = _wrapped(image - prior.mean.as_array())
                _, logdet = np.linalg.slogdet(2 * math.pi * cov)
                value = -0.5 * float(delta @ np.linalg.solve(cov, delta)) - 0.5 * logdet
            else:
                lo, hi = prior.low.as_array(), prior.high.as_array()
                p = image.copy()
                centre = 0.5 * (lo[2] + hi[2])
                p[2] = centre + (p[2] - centre + math.pi) % (2 * math.pi) - math.pi
                inside = bool(np.all(p >= lo - 1e-12) and np.all(p <= hi + 1e-12))
                value = -float(np.sum(np.log(hi - lo))) if inside else -math.inf
            if math.isfinite(value):
                logs.append(value + math.log(max(float(weight), 1e-300)))
    if not logs:
        return -math.inf
    top = max(logs)
    return top + math.log(sum(math.exp(v - top) for v in logs))
