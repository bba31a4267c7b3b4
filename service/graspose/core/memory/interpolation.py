"""Memory interpolation: a second-order polynomial per contact configuration (Siegel 1991, §4.4.5).

Entries of an object-space memory are grouped by *contact configuration*: the object, the
torque flags and the set of contacts (which object vertex lies on which hand face, which hand
corner on which object edge).  Within one configuration the pose varies continuously with the
hand shape, so each of ``x``, ``y`` and ``theta`` is fitted as a full second-order polynomial
in the joint angles by linear least squares.

Regressors: the joints whose torque flag is ``true`` in the configuration and that moved off
their lower limit in some sample.  A joint flagged ``false`` sits at its upper limit in every
entry of the configuration, and a distal joint whose link already touched when its proximal joint
stopped stays at its lower limit; neither carries information, and either would only make the
design matrix singular.  With ``k`` such joints a
polynomial has ``m = 1 + k + k (k + 1) / 2`` coefficients per output (15 for the two-finger
two-link hand with every joint stopped); a configuration with fewer than ``m`` samples is
refused with :class:`InsufficientSamplesError`.

A coarse map (bucketed joint angles + flags at a wide bucket width) sends a hand shape to the
configurations seen there; the configurations of the samples nearest the query in joint space
are added (a query at a coarse bucket's edge).  :func:`interpolate_answer` evaluates those
configurations' polynomials, verifies each prediction against the query with
:func:`~.verify.verify_poses`, and -- because a prediction is only as exact as the
fit, and verification at the declared noise admits float error only -- snaps a prediction
that does not verify onto the configuration's contacts: its stored contact triples are
re-solved exactly with :func:`~.resolve.resolve` and the verified solution nearest
to the prediction is returned.  ``source`` is ``"interpolate"``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import GrasposeError, InvalidInputError
from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.memory.answer import APPROXIMATE
from graspose.core.memory.grid import BucketKey, GridEntry, bucket_key
from graspose.core.memory.precomputed import ObjectSpaceMemory
from graspose.core.model import (
    Candidate,
    Contact,
    GraspReading,
    Hand,
    ObjectModel,
    Pose,
    SolveOptions,
    SolveResult,
    SolveStats,
    Triple,
    contact_key,
)
from graspose.core.solver.resolve import resolve
from graspose.core.solver.search import describe_pose, rank_answer
from graspose.core.solver.verify import make_context, tolerances_for, verify_poses

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Default bucket width (rad) of the coarse hand shape -> configurations map.
COARSE_SCALE = 0.1
#: A joint whose angle spans less than this (rad) over a configuration is not a regressor.
ACTIVE_SPREAD = 1e-9
#: Samples nearest the query whose configurations are tried besides the coarse bucket's.
NEAREST_SAMPLES = 16
#: Stored triples per configuration used to snap a prediction onto its contacts.
TRIPLES_PER_CONFIGURATION = 4


class InsufficientSamplesError(GrasposeError):
    """A configuration has fewer samples than its polynomial has coefficients.

    Attributes
    ----------
    samples, needed : int
    configuration : str
        A readable description of the configuration.
    """

    def __init__(self, samples: int, needed: int, configuration: str = "") -> None:
        self.samples = samples
        self.needed = needed
        self.configuration = configuration
        where = f" {configuration}" if configuration else ""
        super().__init__(
            f"configuration{where} has {samples} samples, fewer than the {needed} coefficients "
            "of its second-order polynomial: sample it more finely"
        )


# --------------------------------------------------------------------------- the polynomial


def n_coefficients(k: int) -> int:
    """Coefficients of a full second-order polynomial in ``k`` variables (per output)."""
    return 1 + k + k * (k + 1) // 2


def design_matrix(q: FloatArray) -> FloatArray:
    """Monomials ``1, q_i, q_i q_j (i <= j)`` of every row.

    Parameters
    ----------
    q : ndarray, shape (N, k)

    Returns
    -------
    ndarray, shape (N, n_coefficients(k))
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n, k = q.shape
    cols = [np.ones(n), *(q[:, i] for i in range(k))]
    for i in range(k):
        for j in range(i, k):
            cols.append(q[:, i] * q[:, j])
    return np.stack(cols, axis=1)


def fit_polynomial(q: FloatArray, y: FloatArray, label: str = "") -> tuple[FloatArray, int]:
    """Least-squares coefficients of the second-order polynomial ``q -> y``.

    Parameters
    ----------
    q : ndarray, shape (N, k)
        Regressors (joint angles).
    y : ndarray, shape (N, d)
        Outputs (e.g. ``x, y, theta``).

    Returns
    -------
    coef : ndarray, shape (n_coefficients(k), d)
    rank : int
        Rank of the design matrix (less than its width: minimum-norm solution).

    Raises
    ------
    InsufficientSamplesError
        When ``N < n_coefficients(k)``.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    y = np.asarray(y, dtype=float).reshape(q.shape[0], -1)
    m = n_coefficients(q.shape[1])
    if q.shape[0] < m:
        raise InsufficientSamplesError(q.shape[0], m, label)
    coef, _res, rank, _sv = np.linalg.lstsq(design_matrix(q), y, rcond=None)
    return np.asarray(coef, dtype=float), int(rank)


def evaluate_polynomial(coef: FloatArray, q: FloatArray) -> FloatArray:
    """Values (N, d) of the polynomial with coefficients (m, d) at joint angles (N, k)."""
    return design_matrix(q) @ coef


# --------------------------------------------------------------------------- configurations


@dataclass(frozen=True)
class ConfigurationKey:
    """A contact configuration: the object, the torque flags and the set of contacts."""

    object_id: str
    flags: tuple[bool, ...]
    contacts: tuple[Contact, ...]

    @classmethod
    def of(cls, entry: GridEntry) -> ConfigurationKey:
        ordered = tuple(sorted(set(entry.contacts), key=contact_key))
        return cls(entry.object_id, entry.flags, ordered)

    def describe(self) -> str:
        parts = []
        for c in self.contacts:
            if c.kind.startswith("vertex"):
                where = "palm" if c.finger is None else f"f{c.finger}l{c.link}"
                parts.append(f"v{c.vertex}@{where}:{c.face}")
            else:
                where = "palm" if c.finger is None else f"f{c.finger}l{c.link}"
                parts.append(f"{where}:{c.end}@e{c.edge}")
        return f"{self.object_id}[{', '.join(parts)}]"


@dataclass
class ConfigurationFit:
    """The fitted polynomial of one configuration.

    Attributes
    ----------
    key : ConfigurationKey
    active : ndarray of int, shape (k,)
        Flattened joint indices used as regressors.
    coef : ndarray, shape (n_coefficients(k), 3)
        Coefficients of ``x``, ``y`` and ``theta - theta_ref``.
    theta_ref : float
        Reference angle the configuration's orientations were unwrapped around.
    n_samples, rank : int
    ranges : ndarray, shape (3,)
        Range of x, y, theta over the samples (the paper's denominator of percent error).
    triples : list of (object_id, triple)
        Stored generating triples of the configuration (for snapping).
    """

    key: ConfigurationKey
    active: IntArray
    coef: FloatArray
    theta_ref: float
    n_samples: int
    rank: int
    ranges: FloatArray
    triples: list[tuple[str, Triple]] = field(default_factory=list)

    def predict(self, q_flat: FloatArray) -> FloatArray:
        """Poses (N, 3) at flattened joint angles (N, J) (or one pose (3,) from (J,))."""
        single = np.ndim(q_flat) == 1
        q = np.atleast_2d(q_flat)[:, self.active]
        out = evaluate_polynomial(self.coef, q)
        out[:, 2] = _wrap(out[:, 2] + self.theta_ref)
        return out[0] if single else out


def _wrap(theta: FloatArray) -> FloatArray:
    return np.asarray((theta + math.pi) % (2 * math.pi) - math.pi, dtype=float)


def group_by_configuration(entries: Sequence[GridEntry]) -> dict[ConfigurationKey, list[int]]:
    """Entry positions of every contact configuration, largest configuration first."""
    groups: dict[ConfigurationKey, list[int]] = {}
    for i, e in enumerate(entries):
        groups.setdefault(ConfigurationKey.of(e), []).append(i)
    return dict(sorted(groups.items(), key=lambda kv: -len(kv[1])))


def lower_limits(hand: Hand) -> FloatArray:
    """Lower joint limits flattened over the fingers, shape (J,)."""
    return np.array([lo for f in hand.fingers for lo, _hi in f.joint_limits], dtype=float)


def configuration_arrays(
    entries: Sequence[GridEntry], key: ConfigurationKey, lower: FloatArray | None = None
) -> tuple[IntArray, FloatArray, FloatArray, float]:
    """Regressor joints (k,), flattened joint angles (N, J), poses (N, 3) unwrapped, theta_ref.

    Regressors are the joints flagged ``true`` that are not stuck at their lower limit
    ``lower`` (J,) in every sample; without ``lower``, those whose angle varies over the
    samples.
    """
    q = np.array([e.q for e in entries], dtype=float).reshape(len(entries), len(key.flags))
    poses = np.array([e.pose.as_array() for e in entries], dtype=float).reshape(-1, 3)
    if lower is not None:
        moved = q.max(axis=0) > lower + ACTIVE_SPREAD
    else:
        moved = np.ptp(q, axis=0) > ACTIVE_SPREAD
    active = np.array([i for i, f in enumerate(key.flags) if f and moved[i]], dtype=np.int64)
    theta_ref = float(poses[0, 2])
    poses[:, 2] = _wrap(poses[:, 2] - theta_ref)
    return active, q, poses, theta_ref


def fit_configuration(
    entries: Sequence[GridEntry], key: ConfigurationKey, lower: FloatArray | None = None
) -> ConfigurationFit:
    """Fit one configuration's polynomial (raises :class:`InsufficientSamplesError`)."""
    active, q, poses, theta_ref = configuration_arrays(entries, key, lower)
    coef, rank = fit_polynomial(q[:, active], poses, key.describe())
    seen: list[tuple[str, Triple]] = []
    for e in entries:
        if e.triple is not None and (e.object_id, e.triple) not in seen:
            seen.append((e.object_id, e.triple))
            if len(seen) >= TRIPLES_PER_CONFIGURATION:
                break
    return ConfigurationFit(
        key=key,
        active=active,
        coef=coef,
        theta_ref=theta_ref,
        n_samples=len(entries),
        rank=rank,
        ranges=np.ptp(poses, axis=0),
        triples=seen,
    )


# --------------------------------------------------------------------------- the model


@dataclass
class InterpolationModel:
    """Per-configuration polynomials and the coarse hand shape -> configurations map.

    Attributes
    ----------
    hand : Hand
    objects : tuple of ObjectModel
    fits : list of ConfigurationFit
    refused : list of (ConfigurationKey, samples, needed)
        Configurations too thin to fit (sample them more finely).
    coarse_scale : float
        Bucket width (rad) of the coarse map.
    coarse : dict
        Bucket -> indices into ``fits``.
    sample_q : ndarray, shape (N, J)
        Joint angles of the fitted configurations' samples (flattened).
    sample_flags : ndarray of bool, shape (N, J)
    sample_fit : ndarray of int, shape (N,)
        Index into ``fits`` of each sample.
    """

    hand: Hand
    objects: tuple[ObjectModel, ...]
    fits: list[ConfigurationFit]
    refused: list[tuple[ConfigurationKey, int, int]]
    coarse_scale: float
    coarse: dict[BucketKey, list[int]]
    sample_q: FloatArray
    sample_flags: NDArray[np.bool_]
    sample_fit: IntArray

    @property
    def n_coefficients(self) -> int:
        """Coefficients stored in all (the memory's compact summary)."""
        return int(sum(f.coef.size for f in self.fits))

    def configurations_for(
        self, reading: GraspReading, nearest: int = NEAREST_SAMPLES
    ) -> list[int]:
        """Fits seen in the query's coarse bucket, then those of the ``nearest`` closest samples.

        The nearest samples (joint-space distance, torque flags compatible with the query's
        non-null flags) cover queries at a coarse bucket's edge or with null flags.
        """
        flat = [f for row in reading.torque_flags for f in row]
        found: list[int] = []
        if all(f is not None for f in flat):
            flags = tuple(tuple(bool(b) for b in row) for row in reading.torque_flags)
            key = bucket_key(reading.joint_angles, flags, self.coarse_scale)
            found.extend(self.coarse.get(key, ()))
        if nearest > 0 and self.sample_fit.size:
            q = np.array([a for row in reading.joint_angles for a in row], dtype=float)
            ok = np.ones(self.sample_fit.size, dtype=bool)
            for j, f in enumerate(flat):
                if f is not None:
                    ok &= self.sample_flags[:, j] == f
            d = np.sum((self.sample_q - q) ** 2, axis=1)
            d[~ok] = np.inf
            for i in np.argsort(d, kind="stable")[:nearest]:
                fit = int(self.sample_fit[i])
                if np.isfinite(d[i]) and fit not in found:
                    found.append(fit)
        return found


def build_interpolation(
    memory: ObjectSpaceMemory | Sequence[GridEntry],
    hand: Hand | None = None,
    objects: Sequence[ObjectModel] = (),
    coarse_scale: float = COARSE_SCALE,
) -> InterpolationModel:
    """Group a memory's entries by configuration, fit each, and build the coarse map.

    Parameters
    ----------
    memory : ObjectSpaceMemory or sequence of GridEntry
        Given bare entries, ``hand`` and ``objects`` must be given too.
    coarse_scale : float
        Bucket width (rad) of the coarse map.
    """
    if isinstance(memory, ObjectSpaceMemory):
        entries: Sequence[GridEntry] = memory.entries
        hand = memory.hand
        objects = memory.objects
    else:
        entries = memory
    if hand is None:
        raise InvalidInputError("hand", "is required with bare entries")
    if not (math.isfinite(coarse_scale) and coarse_scale > 0):
        raise InvalidInputError("coarse_scale", "must be positive", coarse_scale)
    lower = lower_limits(hand)
    fits: list[ConfigurationFit] = []
    refused: list[tuple[ConfigurationKey, int, int]] = []
    coarse: dict[BucketKey, list[int]] = {}
    sample_q: list[FloatArray] = []
    sample_flags: list[tuple[bool, ...]] = []
    sample_fit: list[int] = []
    for key, idx in group_by_configuration(entries).items():
        members = [entries[i] for i in idx]
        try:
            fit = fit_configuration(members, key, lower)
        except InsufficientSamplesError as exc:
            refused.append((key, exc.samples, exc.needed))
            continue
        fits.append(fit)
        for e in members:
            sample_q.append(e.q)
            sample_flags.append(e.flags)
            sample_fit.append(len(fits) - 1)
            bucket = coarse.setdefault(bucket_key(e.joint_angles, e.torque_flags, coarse_scale), [])
            if not bucket or bucket[-1] != len(fits) - 1:
                bucket.append(len(fits) - 1)
    return InterpolationModel(
        hand=hand,
        objects=tuple(objects),
        fits=fits,
        refused=refused,
        coarse_scale=coarse_scale,
        coarse=coarse,
        sample_q=np.array(sample_q, dtype=float).reshape(len(sample_fit), hand.n_joints),
        sample_flags=np.array(sample_flags, dtype=bool).reshape(len(sample_fit), hand.n_joints),
        sample_fit=np.array(sample_fit, dtype=np.int64),
    )


def interpolate_answer(
    model: InterpolationModel,
    hand: Hand,
    objects: Sequence[ObjectModel],
    reading: GraspReading,
    options: SolveOptions,
) -> SolveResult:
    """Predict the pose from the configurations of the query's coarse bucket, verify, return.

    A prediction that verifies as it is answers directly; one that does not is snapped onto
    its configuration's contacts (stored triples re-solved exactly, the verified solution
    nearest the prediction kept).  ``source`` is ``"interpolate"``.  ``complete`` is always
    false: the fits cover the configurations seen when the memory was built, not every
    interpretation of this reading (the warnings say so:
    :data:`~graspose.core.memory.answer.APPROXIMATE`).
    """
    t0 = time.perf_counter()
    if model.hand != hand:
        raise InvalidInputError("hand", "is not the hand this interpolation was built for")
    by_id = {o.id: o for o in objects}
    q = np.array([a for row in reading.joint_angles for a in row], dtype=float)
    tol = tolerances_for(hand, options.joint_noise)
    ctx = make_context(hand, reading, tol, closing=options.closing_for(hand))
    geo = hand_geometry(hand, reading.joint_angles)
    stats = SolveStats()
    candidates: list[Candidate] = []
    pending: list[tuple[str, FloatArray]] = []
    triples: list[tuple[str, Triple]] = []
    for i in model.configurations_for(reading):
        fit = model.fits[i]
        obj = by_id.get(fit.key.object_id)
        if obj is None:
            continue
        verts = obj.vertex_array
        pred = fit.predict(q)
        stats.generated_poses += 1
        if verify_poses(ctx, verts, pred[None])[0]:
            contacts, score = describe_pose(geo, verts, pred, tol)
            pose = Pose(float(pred[0]), float(pred[1]), float(pred[2]))
            candidates.append(Candidate(obj.id, pose, round(score, 6), contacts, None))
        elif fit.triples:
            pending.append((obj.id, pred))
            triples.extend(t for t in fit.triples if t not in triples)
    snapped = 0
    if pending:
        # one exact re-solve of every pending configuration's triples; each prediction keeps
        # the verified solution of its object nearest to it
        solved = resolve(hand, list(objects), reading, options, triples).candidates
        for object_id, pred in pending:
            mine = [c for c in solved if c.object_id == object_id]
            if mine:
                dist = [_pose_distance(c.pose, pred, hand.scale) for c in mine]
                candidates.append(mine[int(np.argmin(dist))])
                snapped += 1
    unique: list[Candidate] = []
    eps = max(tol.distance, 1e-6 * hand.scale)
    for c in sorted(candidates, key=lambda c: -c.score):
        if not any(
            u.object_id == c.object_id and _same(u.pose, c.pose, eps, hand.scale) for u in unique
        ):
            unique.append(c)
    stats.verified_poses = len(unique)
    warnings = []
    if snapped:
        warnings.append(f"{snapped} prediction(s) snapped onto their configuration's contacts")
    if not unique:
        warnings.append("no interpolated configuration verifies for this hand shape")
    warnings.append(APPROXIMATE)
    result = SolveResult(
        candidates=unique, complete=False, stats=stats, source="interpolate", warnings=warnings
    )
    rank_answer(result, hand, list(objects), reading, options)  # predicted or snapped alike
    stats.solve_ms = (time.perf_counter() - t0) * 1000.0
    return result


def _pose_distance(pose: Pose, pred: FloatArray, scale: float) -> float:
    d = pose.as_array() - pred
    d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
    return float(math.hypot(d[0], d[1]) + scale * abs(d[2]))


def _same(a: Pose, b: Pose, eps: float, scale: float) -> bool:
    return _pose_distance(a, b.as_array(), scale) <= eps


# --------------------------------------------------------------------------- accuracy


@dataclass(frozen=True)
class HeldOut:
    """Held-out predictions of one configuration (the paper's table 4.1).

    Attributes
    ----------
    truth, predicted : ndarray, shape (M, 3)
    percent : ndarray, shape (M, 3)
        ``100 |predicted - truth| / range`` per parameter (range over the configuration).
    """

    configuration: str
    n_fit: int
    truth: FloatArray
    predicted: FloatArray
    percent: FloatArray


def held_out(
    entries: Sequence[GridEntry],
    key: ConfigurationKey,
    n_fit: int,
    rng: np.random.Generator,
    lower: FloatArray | None = None,
) -> HeldOut:
    """Fit on ``n_fit`` random samples of the configuration and predict the others."""
    active, q, poses, theta_ref = configuration_arrays(entries, key, lower)
    order = rng.permutation(len(entries))
    fit_i, test_i = order[:n_fit], order[n_fit:]
    coef, _rank = fit_polynomial(q[fit_i][:, active], poses[fit_i], key.describe())
    pred = evaluate_polynomial(coef, q[test_i][:, active])
    truth = poses[test_i]
    err = np.abs(pred - truth)
    err[:, 2] = np.abs(_wrap(pred[:, 2] - truth[:, 2]))
    ranges = np.maximum(np.ptp(poses, axis=0), 1e-12)
    out_truth, out_pred = truth.copy(), pred.copy()
    out_truth[:, 2] = _wrap(out_truth[:, 2] + theta_ref)
    out_pred[:, 2] = _wrap(out_pred[:, 2] + theta_ref)
    return HeldOut(key.describe(), n_fit, out_truth, out_pred, 100.0 * err / ranges)


def error_vs_samples(
    entries: Sequence[GridEntry],
    key: ConfigurationKey,
    rng: np.random.Generator,
    steps: int = 8,
    repeats: int = 5,
    lower: FloatArray | None = None,
) -> tuple[IntArray, FloatArray]:
    """Median held-out percent error (x, y, theta) as the fit uses more samples (figs 4.8-4.9).

    Returns
    -------
    n : ndarray, shape (S,)
        Samples used in the fit, from the minimum to all but a few.
    err : ndarray, shape (S, 3)
        Median over ``repeats`` random orders of the mean held-out percent error.
    """
    active, _q, _p, _t = configuration_arrays(entries, key, lower)
    lo = n_coefficients(active.size)
    hi = len(entries) - max(3, len(entries) // 5)
    if hi < lo:
        raise InsufficientSamplesError(len(entries), lo + 3, key.describe())
    ns = np.unique(np.linspace(lo, hi, steps).astype(np.int64))
    err = np.zeros((ns.size, 3))
    for s, n in enumerate(ns):
        runs = [
            held_out(entries, key, int(n), rng, lower).percent.mean(axis=0) for _ in range(repeats)
        ]
        err[s] = np.median(np.array(runs), axis=0)
    return ns, err
