"""Self-calibration of fingertip force-sensor frames from the weight invariant.

A grasped object at rest is held by the fingertips alone, so the forces it applies to the tips
sum to its weight vector ``(0, 0, -W)`` (world z up) in *every* orientation the arm turns it
through.  The forces a tip reports are expressed in its *nominal* world frame (sensor reading
times the nominal tip-to-world rotation from the robot's kinematics).  When that rotation is
wrong, the sums stop adding up; this module finds one correction rotation per tip (nominal to
true) and, if it is not given, the weight, that make the sums agree with the invariant over all
samples.

Two error models (``frame``):

``"world"``
    The correction of tip ``i`` is a constant rotation ``R_i`` in the world frame:
    ``true force = R_i @ nominal force``.  A rotation of all tips together about world z leaves
    every sum's agreement with ``(0, 0, -W)`` unchanged, so it cannot be observed.  We fix that
    gauge by requiring tip 0's correction vector to have no world-z component (its axis is
    horizontal: it is the pure tilt that brings its nominal gravity direction onto the true
    one).  Every other rotation parameter is observable from varied orientations.
``"hand"``
    The correction ``C_i`` is constant in the hand frame; every sample carries the arm's
    hand-to-world rotation ``H_s`` and ``true force = H_s C_i H_s^T @ nominal force``.  When
    the hand is turned about at least two axes all ``3 T`` parameters are observable and there
    is no gauge.

Both models are solved in one form: with ``g_si = H_s^T f_si`` (``H_s = I`` for ``world``) and
``d_s = H_s^T (0, 0, -1)`` the residual of sample ``s`` is::

    r_s = sum_i R_i g_si - (W + W_tips) d_s                                    (3,)

``W_tips`` is the known total weight of the tips themselves when ``tip_masses`` is given: the
readings then include each tip's own weight, which the corrected sum must contain exactly.

Methods: ``"lm"`` (``scipy.optimize.least_squares`` on the residuals, rotation vectors, analytic
Jacobian via the SO(3) left Jacobian; ``trf`` is used when a robust loss is asked for),
``"linear"`` (one small-angle linear least-squares solve, ``R ~ I + [w]x``) and ``"iterated"``
(that linearisation repeated about the current estimate until the step vanishes).

Everything here is pure numpy/scipy: plain data in, plain data out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from graspose.core.errors import InvalidInputError

FloatArray = NDArray[np.float64]

Method = Literal["lm", "linear", "iterated"]
Frame = Literal["world", "hand"]
Loss = Literal["linear", "soft_l1", "huber"]

METHODS: tuple[str, ...] = ("lm", "linear", "iterated")
FRAMES: tuple[str, ...] = ("world", "hand")
LOSSES: tuple[str, ...] = ("linear", "soft_l1", "huber")

#: Standard gravity (m/s^2), z up.
GRAVITY = 9.81
#: Requests with more tips or samples than this are refused (bounded answers).
MAX_TIPS = 16
MAX_SAMPLES = 20_000
#: Largest magnitude of any number in a calibration or orientation request (squares of it
#: must stay finite: 1e300 overflowed the norms and read as "no force").
MAX_MAGNITUDE = 1e12
MAX_ITERATIONS = 10_000
DEFAULT_MAX_ITERATIONS = 200
#: A rotation matrix may deviate from orthonormal by this much (Frobenius norm).
ROTATION_TOL = 1e-6
#: Smallest relative singular value of the column-scaled Jacobian judged as full rank.
RANK_TOL = 1e-8
#: Relative singular value below which the solution gets a weak-direction warning.
WEAK_TOL = 1e-4
#: Hand orientations (rad) closer than this count as one orientation.
ORIENTATION_TOL = 1e-6
#: Below this noise-floor ratio of the weakest combination the result carries a warning.
INFORMATION_WARN = 1.5
#: Robust loss without ``loss_scale``: the scale is this many robust sigmas (Huber's 1.345).
ROBUST_K = 1.345
#: Robust loss without ``loss_scale``: at most this many scale re-estimates.
ROBUST_PASSES = 5
#: ``iterated`` also stops when the cost changes by less than this fraction in one step.
COST_TOL = 1e-10
#: ``iterated`` stops when no update component exceeds this (rad, and relative for weight).
STEP_TOL = 1e-10

GAUGE_WORLD = (
    "world-z: a common rotation of all tips about world z is unobservable; it is fixed by "
    "giving tip 0's correction no rotation about world z (its rotation vector has z component "
    "0, i.e. it is the pure tilt that aligns tip 0's nominal gravity direction with the true one)"
)
GAUGE_HAND = (
    "none: corrections are constant in the hand frame and every axis is observable from the "
    "varied hand orientations"
)

HAND_FRAME_CAVEAT = (
    "hand frame: when the grasp is rigid with point contacts, the tip forces balance moments "
    "about the centre of mass in every sample, so turning each tip about its own lever arm "
    "(angle proportional to the lever length) leaves every force sum unchanged to first "
    "order; that one combination is fixed only by second-order effects, is poorly determined "
    "under noise, and its standard errors are not reliable"
)


# --------------------------------------------------------------------------- validation


def _numeric_array(value: Any, field_name: str) -> FloatArray:
    """Coerce ``value`` to a float array, refusing text, booleans and ragged lists."""
    if isinstance(value, (str, bytes, Mapping)):
        raise InvalidInputError(field_name, "must be numbers", value)
    try:
        raw = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise InvalidInputError(field_name, "must be a regular (non-ragged) array", value) from exc
    if raw.dtype.kind not in "iuf":
        raise InvalidInputError(field_name, "must contain only numbers", value)
    out = np.asarray(raw, dtype=float)
    if not np.all(np.isfinite(out)):
        raise InvalidInputError(field_name, "must contain only finite numbers", value)
    if out.size and float(np.max(np.abs(out))) > MAX_MAGNITUDE:
        raise InvalidInputError(
            field_name, f"has a number beyond {MAX_MAGNITUDE:g} (no force, torque or normal is)"
        )
    return out


def check_array(value: Any, field_name: str, shape: tuple[int | None, ...]) -> FloatArray:
    """Coerce ``value`` to a finite float array of ``shape`` (``None`` = any length).

    Parameters
    ----------
    value : array_like
        The input (nested lists from JSON, or an array).
    field_name : str
        Dotted path used in the error.
    shape : tuple of int or None
        Expected shape; ``None`` entries match any length.

    Returns
    -------
    ndarray
        The coerced array, shape ``shape``.
    """
    out = _numeric_array(value, field_name)
    if out.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(out.shape, shape, strict=True)
    ):
        want_text = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise InvalidInputError(
            field_name, f"must have shape {want_text}, got shape {out.shape}", value
        )
    return out


def check_forces(value: Any, field_name: str, n_tips: int | None = None) -> FloatArray:
    """Coerce per-tip force vectors, shape ``(T, 3)`` (N)."""
    out = check_array(value, field_name, (n_tips, 3))
    if out.shape[0] == 0:
        raise InvalidInputError(field_name, "needs at least one tip", value)
    if out.shape[0] > MAX_TIPS:
        raise InvalidInputError(field_name, f"allows at most {MAX_TIPS} tips", out.shape[0])
    return out


def check_rotation_matrix(value: Any, field_name: str) -> FloatArray:
    """Coerce a proper rotation matrix, shape ``(3, 3)`` (orthonormal, determinant +1)."""
    out = check_array(value, field_name, (3, 3))
    off = float(np.linalg.norm(out.T @ out - np.eye(3)))
    if off > ROTATION_TOL or np.linalg.det(out) <= 0.0:
        raise InvalidInputError(
            field_name,
            f"must be a rotation matrix (orthonormal, det +1; |R^T R - I| = {off:.2e})",
            value,
        )
    return out


def check_rotation_matrices(value: Any, field_name: str, n: int | None = None) -> FloatArray:
    """Coerce a stack of rotation matrices, shape ``(n, 3, 3)``."""
    out = check_array(value, field_name, (n, 3, 3))
    for k in range(out.shape[0]):
        check_rotation_matrix(out[k], f"{field_name}[{k}]")
    return out


def check_weight(value: Any, field_name: str) -> float | None:
    """``None`` (unknown) or a positive finite weight (N)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(field_name, "must be a number (N) or null", value)
    out = float(value)
    if not math.isfinite(out) or out <= 0.0:
        raise InvalidInputError(field_name, "must be a positive finite number (N) or null", value)
    return out


def check_tip_masses(value: Any, field_name: str, n_tips: int | None = None) -> FloatArray | None:
    """``None`` or non-negative finite per-tip masses, shape ``(T,)`` (kg)."""
    if value is None:
        return None
    out = check_array(value, field_name, (n_tips,))
    if np.any(out < 0.0):
        raise InvalidInputError(field_name, "masses must be non-negative (kg)", value)
    return out


def check_choice(value: Any, field_name: str, choices: tuple[str, ...], default: str) -> str:
    if value is None:
        return default
    if not isinstance(value, str) or value not in choices:
        raise InvalidInputError(field_name, f"must be one of {', '.join(choices)}", value)
    return value


def check_positive_int(value: Any, field_name: str, upper: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidInputError(field_name, "must be an integer", value)
    if not 1 <= int(value) <= upper:
        raise InvalidInputError(field_name, f"must lie in [1, {upper}]", value)
    return int(value)


def check_positive_number(value: Any, field_name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(field_name, "must be a number", value)
    out = float(value)
    if not math.isfinite(out) or out <= 0.0:
        raise InvalidInputError(field_name, "must be a positive finite number", value)
    return out


# --------------------------------------------------------------------------- request


@dataclass(frozen=True)
class CalibrationSettings:
    """Everything of a calibration request except its samples.

    Attributes
    ----------
    weight : float or None
        Object weight (N); ``None`` estimates it.
    method, frame, loss : str
        See the module docstring.
    loss_scale : float or None
        Residual scale (N) where the robust loss starts to discount; ``None`` chooses it
        from the data: 1.345 robust sigmas (1.4826 MAD) of the residual components, re-estimated
        after each robust pass until it settles (at most :data:`ROBUST_PASSES` passes).
    tip_masses : ndarray or None
        Shape ``(T,)`` (kg).  When given, the readings include each tip's own weight.
    max_iterations : int
        Function evaluations (``lm``) or linear solves (``iterated``) allowed.
    """

    weight: float | None = None
    method: Method = "lm"
    frame: Frame = "world"
    loss: Loss = "linear"
    loss_scale: float | None = None
    tip_masses: FloatArray | None = None
    max_iterations: int = DEFAULT_MAX_ITERATIONS


@dataclass(frozen=True)
class CalibrationRequest:
    """A validated calibration problem.

    Attributes
    ----------
    forces : ndarray, shape (S, T, 3)
        Force the object applies to each tip, in that tip's nominal world frame (N).  Samples
        given as raw tip-frame readings are already rotated by their nominal tip-to-world
        rotations.
    hand_rotations : ndarray, shape (S, 3, 3), or None
        The arm's hand-to-world rotation per sample (required for ``frame="hand"``; optional
        for ``"world"``, where it only serves the observability check).
    settings : CalibrationSettings
        Weight, method, frame, loss and the rest.
    """

    forces: FloatArray
    hand_rotations: FloatArray | None
    settings: CalibrationSettings = field(default_factory=CalibrationSettings)

    @property
    def n_samples(self) -> int:
        return int(self.forces.shape[0])

    @property
    def n_tips(self) -> int:
        return int(self.forces.shape[1])


def stack_hand_rotations(rotations: Sequence[FloatArray | None], frame: str) -> FloatArray | None:
    """Stack the hand rotations: all samples must carry one, or (``world`` frame) none."""
    missing = [k for k, r in enumerate(rotations) if r is None]
    if len(missing) == len(rotations) and frame == "world":
        return None
    if missing:
        raise InvalidInputError(
            f"samples[{missing[0]}].hand_rotation",
            "is required when other samples carry one (give it in every sample or in none)",
        )
    return np.stack([cast(FloatArray, r) for r in rotations])


# --------------------------------------------------------------------------- result


@dataclass(frozen=True)
class CalibrationResult:
    """The solved corrections.

    Attributes
    ----------
    rotation_vectors : ndarray, shape (T, 3)
        Per-tip correction (nominal to true) as rotation vectors (rad), in the stated gauge.
    weight : float
        Object weight (N), estimated or as given.
    residuals : ndarray, shape (S,)
        Norm of each sample's force-sum residual at the solution (N).
    residual_rms : float
        Root mean square of ``residuals`` (N).
    rotation_vector_std : ndarray, shape (T, 3)
        Standard errors of ``rotation_vectors`` (rad); 0 for the gauge-fixed component.
    weight_std : float or None
        Standard error of the weight (N); ``None`` when the weight was given.
    sigma : float
        Estimated standard deviation of one residual component (N).
    converged, iterations, gauge, method, frame, loss
        Solver report.
    condition : float
        Smallest over largest singular value of the column-scaled Jacobian at the solution
        (gauge removed), evaluated on equilibrium-consistent forces.  Near 0: some combination
        of the unknowns is not seen to first order (see ``weakest_direction``).
    weakest_direction : ndarray, shape (T, 3)
        Rotation-vector part of the unit right singular vector of that smallest value.
    information_ratio : float
        The Jacobian's smallest singular value over the level reading noise alone would give
        it (infinite without noise); below about 1.5 the samples barely constrain the
        weakest combination.
    warnings : tuple of str
        Plain-language cautions (weakly determined direction, no convergence).
    """

    rotation_vectors: FloatArray
    weight: float
    residuals: FloatArray
    residual_rms: float
    rotation_vector_std: FloatArray
    weight_std: float | None
    sigma: float
    converged: bool
    iterations: int
    gauge: str
    method: str
    frame: str
    loss: str
    condition: float = math.nan
    weakest_direction: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    information_ratio: float = math.inf
    warnings: tuple[str, ...] = ()

    @property
    def n_tips(self) -> int:
        return int(self.rotation_vectors.shape[0])

    @property
    def rotations(self) -> Any:
        """The corrections as one ``scipy.spatial.transform.Rotation`` of length T."""
        return Rotation.from_rotvec(self.rotation_vectors)

    def correct(self, vectors: Any, hand_rotation: Any = None) -> FloatArray:
        """Apply the corrections to per-tip nominal world vectors (forces or normals).

        Parameters
        ----------
        vectors : array_like, shape (..., T, 3)
            Per-tip vectors in the nominal world frames.
        hand_rotation : array_like, shape (3, 3) or (..., 3, 3), optional
            Hand-to-world rotation(s); required for ``frame == "hand"``.

        Returns
        -------
        ndarray, shape (..., T, 3)
            The vectors in the true world frame.
        """
        v = np.asarray(vectors, dtype=float)
        R = self.rotations.as_matrix()
        if self.frame == "hand":
            if hand_rotation is None:
                raise InvalidInputError("hand_rotation", "is required for hand-frame corrections")
            H = np.asarray(hand_rotation, dtype=float)
            local = np.einsum("...ba,...tb->...ta", H, v)
            return np.asarray(
                np.einsum("...ab,...tb->...ta", H, np.einsum("tab,...tb->...ta", R, local))
            )
        return np.asarray(np.einsum("tab,...tb->...ta", R, v))


# --------------------------------------------------------------------------- SO(3) helpers


def skew(v: FloatArray) -> FloatArray:
    """Cross-product matrices ``[v]x`` of vectors, shape (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def left_jacobian(rotvecs: FloatArray) -> FloatArray:
    """SO(3) left Jacobians, shape (T, 3) -> (T, 3, 3).

    ``exp(w + dw) = exp(J_l(w) dw) exp(w)`` to first order.
    """
    w = np.asarray(rotvecs, dtype=float)
    theta2 = np.sum(w * w, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0 - theta2 / 120.0, (safe - np.sin(safe)) / safe**3)
    K = skew(w)
    return np.asarray(np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K))


def apply_gauge(rotation_vectors: Any) -> FloatArray:
    """Move world-frame corrections into the ``world`` gauge.

    Rotates every correction by the one rotation about world z that leaves tip 0's rotation
    vector with zero z component.  Force sums are unchanged by it.

    Parameters
    ----------
    rotation_vectors : array_like, shape (T, 3)

    Returns
    -------
    ndarray, shape (T, 3)
    """
    R = Rotation.from_rotvec(np.asarray(rotation_vectors, dtype=float)).as_matrix()
    return np.asarray(Rotation.from_matrix(_gauge_matrices(R)).as_rotvec())


def _gauge_matrices(R: FloatArray) -> FloatArray:
    """Gauge-fix correction matrices (T, 3, 3): tip 0 becomes a pure tilt (horizontal axis)."""
    u = R[0].T @ np.array([0.0, 0.0, 1.0])  # nominal direction that tip 0 maps onto world z
    axis = np.array([u[1], -u[0], 0.0])  # u x e_z
    s = float(np.linalg.norm(axis))
    if s < 1e-15:
        tilt = np.eye(3) if u[2] > 0 else Rotation.from_rotvec([math.pi, 0.0, 0.0]).as_matrix()
    else:
        tilt = Rotation.from_rotvec(axis / s * math.atan2(s, u[2])).as_matrix()
    about_z = tilt @ R[0].T
    return np.asarray(np.einsum("ab,tbc->tac", about_z, R))


# --------------------------------------------------------------------------- the problem


@dataclass(frozen=True)
class _Problem:
    """Internal solving form: ``r_s = sum_i R_i g_si - (W + tip_weight) d_s``."""

    readings: FloatArray  # (S, T, 3) g_si
    down: FloatArray  # (S, 3) d_s
    tip_weight: float
    weight: float | None  # known weight, or None
    gauged: bool  # world frame: tip 0 z-rotation fixed

    @property
    def n_samples(self) -> int:
        return int(self.readings.shape[0])

    @property
    def n_tips(self) -> int:
        return int(self.readings.shape[1])

    @property
    def free(self) -> NDArray[np.bool_]:
        """Mask over the 3T flattened rotation-vector entries that are unknowns."""
        mask = np.ones(3 * self.n_tips, dtype=bool)
        if self.gauged:
            mask[2] = False
        return mask

    @property
    def n_unknowns(self) -> int:
        return int(self.free.sum()) + (1 if self.weight is None else 0)


def _problem(request: CalibrationRequest) -> _Problem:
    s = request.settings
    down_world = np.array([0.0, 0.0, -1.0])
    if s.frame == "hand":
        H = cast(FloatArray, request.hand_rotations)
        readings = np.einsum("sba,stb->sta", H, request.forces)
        down = np.einsum("sba,b->sa", H, down_world)
    else:
        readings = request.forces
        down = np.broadcast_to(down_world, (request.n_samples, 3)).copy()
    tip_weight = 0.0 if s.tip_masses is None else float(GRAVITY * np.sum(s.tip_masses))
    return _Problem(readings, down, tip_weight, s.weight, s.frame == "world")


def _pack(rotvecs: FloatArray, weight: float, prob: _Problem) -> FloatArray:
    x = rotvecs.reshape(-1)[prob.free]
    return x if prob.weight is not None else np.append(x, weight)


def _unpack(x: FloatArray, prob: _Problem) -> tuple[FloatArray, float]:
    flat = np.zeros(3 * prob.n_tips)
    n_rot = int(prob.free.sum())
    flat[prob.free] = x[:n_rot]
    weight = float(x[n_rot]) if prob.weight is None else prob.weight
    return flat.reshape(prob.n_tips, 3), weight


def _corrected(R: FloatArray, prob: _Problem) -> FloatArray:
    """Corrected readings ``R_i g_si``, shape (S, T, 3)."""
    return np.asarray(np.einsum("tab,stb->sta", R, prob.readings))


def _residual_of(q: FloatArray, weight: float, prob: _Problem) -> FloatArray:
    """Force-sum residuals (S, 3) from corrected readings (S, T, 3)."""
    return np.asarray(q.sum(axis=1) - (weight + prob.tip_weight) * prob.down)


def _design(q: FloatArray, prob: _Problem, tangent: FloatArray | None) -> FloatArray:
    """Jacobian of the flattened residuals (3S, n_unknowns).

    ``tangent`` (T, 3, 3) maps the parameters to left perturbations (the left Jacobian for
    rotation vectors); ``None`` means the parameters are left perturbations themselves.
    """
    blocks = -skew(q)  # (S, T, 3, 3): d(R_i g_si) / d(left perturbation of tip i)
    if tangent is not None:
        blocks = np.einsum("stab,tbc->stac", blocks, tangent)
    J = blocks.transpose(0, 2, 1, 3).reshape(3 * prob.n_samples, 3 * prob.n_tips)
    J = J[:, prob.free]
    if prob.weight is None:
        J = np.hstack([J, -prob.down.reshape(-1, 1)])
    return np.asarray(J)


def _initial_weight(prob: _Problem) -> float:
    """Mean magnitude of the uncorrected force sums, less the tips' own weight."""
    if prob.weight is not None:
        return prob.weight
    return float(np.mean(np.linalg.norm(prob.readings.sum(axis=1), axis=1)) - prob.tip_weight)


def _check_observable(prob: _Problem, frame: str, hand_rotations: FloatArray | None) -> None:
    """Refuse samples that cannot determine the unknowns (beyond the gauge)."""
    n = prob.n_unknowns
    if 3 * prob.n_samples < n:
        raise InvalidInputError(
            "samples",
            f"{n} unknowns need at least {math.ceil(n / 3)} samples (3 equations each)",
            prob.n_samples,
        )
    tip_load = np.max(np.linalg.norm(prob.readings, axis=2), axis=0)  # (T,)
    scale = float(np.max(tip_load))
    if scale == 0.0:
        raise InvalidInputError("samples", "every force is zero")
    idle = np.flatnonzero(tip_load <= 1e-12 * scale)
    if idle.size:
        raise InvalidInputError(
            f"samples[*].forces[{int(idle[0])}]",
            f"tip {int(idle[0])} carries no force in any sample, so its correction is unknown",
        )
    if hand_rotations is not None and prob.n_samples > 1:
        turns = np.einsum("ba,sbc->sac", hand_rotations[0], hand_rotations)
        angles = np.arccos(np.clip((np.trace(turns, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
        if float(np.max(angles)) < ORIENTATION_TOL:
            raise InvalidInputError(
                "samples[*].hand_rotation",
                "every sample holds the hand in the same orientation, which cannot separate "
                "the tip corrections: turn the object through several orientations",
            )
    if frame == "hand":
        spread = np.linalg.norm(prob.down - prob.down[0], axis=1)
        if float(np.max(spread)) < ORIENTATION_TOL:
            raise InvalidInputError(
                "samples[*].hand_rotation",
                "every sample holds the hand with the same direction vertical, so the rotation "
                "about it is unobservable: turn the hand about at least two axes",
            )
    # Judge the structure on equilibrium-consistent forces (the misfit spread evenly over the
    # tips) so that noise cannot hide a degeneracy that holds for exact data.
    weight = _initial_weight(prob)
    misfit = _residual_of(prob.readings, weight, prob)
    q = prob.readings - misfit[:, None, :] / prob.n_tips
    J = _design(q, prob, None)
    norms = np.linalg.norm(J, axis=0)
    sv = np.linalg.svd(J / np.where(norms > 0, norms, 1.0), compute_uv=False)
    rank = int(np.sum(sv > RANK_TOL * sv[0]))
    if rank < n:
        where = "world z" if frame == "world" else "none"
        raise InvalidInputError(
            "samples",
            f"the samples determine only {rank} of the {n} unknowns (gauge {where} already "
            "removed): hold the object in more, and more varied, orientations",
            prob.n_samples,
        )


# --------------------------------------------------------------------------- solvers


def calibrate(request: CalibrationRequest, *, initial: Any = None) -> CalibrationResult:
    """Solve a calibration request.

    Parameters
    ----------
    request : CalibrationRequest
        Validated samples and settings (a JSON body gives one through
        :func:`graspose.wire_json.calibration_request_from_dict`).
    initial : array_like, shape (T, 3), optional
        Starting corrections (rotation vectors) for ``lm`` and ``iterated``; identity if
        omitted.  The stream accumulator passes its previous estimate.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    InvalidInputError
        When the samples cannot determine the corrections (field ``samples``...).
    """
    prob = _problem(request)
    s = request.settings
    _check_observable(prob, s.frame, request.hand_rotations)
    if initial is None:
        start = np.zeros((prob.n_tips, 3))
    else:
        start = check_array(initial, "initial", (prob.n_tips, 3))
        if prob.gauged:
            start = apply_gauge(start)
    f_scale: float | None = None
    if s.method == "linear":
        rotvecs, weight, converged, iterations = _solve_linear(prob)
    elif s.method == "iterated":
        rotvecs, weight, converged, iterations = _solve_iterated(prob, start, s.max_iterations)
    else:
        rotvecs, weight, converged, iterations, f_scale = _solve_lm(prob, start, s)
    if prob.gauged:
        rotvecs[0, 2] = 0.0  # exactly, not up to rounding
    return _result(prob, s, rotvecs, weight, converged, iterations, f_scale)


def _solve_linear(prob: _Problem) -> tuple[FloatArray, float, bool, int]:
    """One small-angle solve about the nominal frames: ``R_i ~ I + [w_i]x``."""
    weight0 = 0.0 if prob.weight is None else prob.weight
    residual = _residual_of(prob.readings, weight0, prob)
    J = _design(prob.readings, prob, None)
    x = np.asarray(np.linalg.lstsq(J, -residual.reshape(-1), rcond=None)[0], dtype=float)
    if prob.weight is None:
        x[-1] += weight0
    rotvecs, weight = _unpack(x, prob)
    return rotvecs, weight, True, 1


def _solve_iterated(
    prob: _Problem, start: FloatArray, max_iterations: int
) -> tuple[FloatArray, float, bool, int]:
    """The small-angle solve repeated about the current estimate (undamped Gauss-Newton).

    Stops when the step vanishes, or when the cost stops falling (relative change below
    :data:`COST_TOL`, e.g. rounding-level wander along a weakly determined direction); returns
    the lowest-cost iterate.
    """
    R = Rotation.from_rotvec(start).as_matrix()
    weight = _initial_weight(prob)
    n_rot = int(prob.free.sum())
    best_cost, best_R, best_weight = math.inf, R, weight
    previous = math.inf
    scale = float(np.max(np.linalg.norm(prob.readings, axis=2)))
    floor = 3.0 * prob.n_samples * (1e-13 * scale) ** 2  # rounding level
    for iteration in range(1, max_iterations + 1):
        q = _corrected(R, prob)
        residual = _residual_of(q, weight, prob)
        cost = float(np.sum(residual**2))
        if not math.isfinite(cost):
            break
        if cost < best_cost:
            best_cost, best_R, best_weight = cost, R, weight
        if cost <= floor or (
            math.isfinite(previous) and abs(previous - cost) <= COST_TOL * previous
        ):
            return _rotvecs(best_R), best_weight, True, iteration
        previous = cost
        step = np.linalg.lstsq(_design(q, prob, None), -residual.reshape(-1), rcond=None)[0]
        delta = np.zeros(3 * prob.n_tips)
        delta[prob.free] = step[:n_rot]
        if not np.all(np.isfinite(step)) or np.max(np.abs(delta)) > math.pi:
            break  # a small-angle step larger than half a turn: the linearisation has failed
        R = np.einsum("tab,tbc->tac", Rotation.from_rotvec(delta.reshape(-1, 3)).as_matrix(), R)
        R = Rotation.from_matrix(R).as_matrix()  # keep R orthonormal against rounding drift
        if prob.gauged:
            R = _gauge_matrices(R)
        d_weight = float(step[n_rot]) if prob.weight is None else 0.0
        weight += d_weight
        if not np.all(np.isfinite(R)) or not math.isfinite(weight):
            break
        if np.max(np.abs(step[:n_rot])) < STEP_TOL and abs(d_weight) <= STEP_TOL * max(
            1.0, abs(weight)
        ):
            return _rotvecs(R), weight, True, iteration
    return _rotvecs(best_R), best_weight, False, max_iterations


def _rotvecs(R: FloatArray) -> FloatArray:
    return np.asarray(Rotation.from_matrix(R).as_rotvec())


def _solve_lm(
    prob: _Problem, start: FloatArray, settings: CalibrationSettings
) -> tuple[FloatArray, float, bool, int, float | None]:
    """Levenberg-Marquardt (or trf with a robust loss) on the force-sum residuals."""

    def fun(x: FloatArray) -> FloatArray:
        rotvecs, weight = _unpack(x, prob)
        q = _corrected(Rotation.from_rotvec(rotvecs).as_matrix(), prob)
        return _residual_of(q, weight, prob).reshape(-1)

    def jac(x: FloatArray) -> FloatArray:
        rotvecs, _ = _unpack(x, prob)
        q = _corrected(Rotation.from_rotvec(rotvecs).as_matrix(), prob)
        return _design(q, prob, left_jacobian(rotvecs))

    x0 = _pack(start, _initial_weight(prob), prob)
    tol = 1e-10
    if settings.loss == "linear":
        sol = least_squares(
            fun,
            x0,
            jac=jac,
            method="lm",
            x_scale="jac",
            xtol=tol,
            ftol=tol,
            gtol=tol,
            max_nfev=settings.max_iterations,
        )
        f_scale = None
    else:
        f_scale = settings.loss_scale
        first_scale = f_scale
        if first_scale is None:
            first_scale = 0.1 * float(np.median(np.linalg.norm(prob.readings, axis=2)))
        sol = _robust(fun, jac, x0, settings, first_scale)
        if f_scale is None:  # re-estimate the scale from the residuals until it settles
            f_scale = first_scale
            for _ in range(ROBUST_PASSES):
                component_sigma = 1.4826 * float(np.median(np.abs(sol.fun)))
                new_scale = max(ROBUST_K * component_sigma, 1e-9 * first_scale)
                settled = abs(new_scale - f_scale) <= 0.05 * f_scale
                f_scale = new_scale
                sol = _robust(fun, jac, sol.x, settings, f_scale)
                if settled:
                    break
    rotvecs, weight = _unpack(np.asarray(sol.x, dtype=float), prob)  # gauge kept: w_0z = 0
    iterations = int(sol.njev if sol.njev is not None else sol.nfev)
    return rotvecs, weight, bool(sol.status > 0), iterations, f_scale


def _robust(
    fun: Any, jac: Any, x0: FloatArray, settings: CalibrationSettings, f_scale: float
) -> Any:
    tol = 1e-10
    return least_squares(
        fun,
        x0,
        jac=jac,
        method="trf",
        loss=settings.loss,
        f_scale=f_scale,
        x_scale="jac",
        xtol=tol,
        ftol=tol,
        gtol=tol,
        max_nfev=settings.max_iterations,
    )


def _loss_weights(residual: FloatArray, loss: str, f_scale: float | None) -> FloatArray:
    """IRLS weights ``rho'(z)`` of each residual component (1 for the linear loss)."""
    if loss == "linear" or f_scale is None:
        return np.ones_like(residual)
    z = (residual / f_scale) ** 2
    if loss == "soft_l1":
        return np.asarray(1.0 / np.sqrt(1.0 + z))
    return np.asarray(np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1.0))))


def _result(
    prob: _Problem,
    settings: CalibrationSettings,
    rotvecs: FloatArray,
    weight: float,
    converged: bool,
    iterations: int,
    f_scale: float | None,
) -> CalibrationResult:
    q = _corrected(Rotation.from_rotvec(rotvecs).as_matrix(), prob)
    residual = _residual_of(q, weight, prob)
    flat = residual.reshape(-1)
    J = _design(q, prob, left_jacobian(rotvecs))
    w = _loss_weights(flat, settings.loss, f_scale)
    dof = flat.size - J.shape[1]
    sigma2 = float(np.sum(w * flat**2) / dof) if dof > 0 else math.nan
    cov = sigma2 * np.linalg.pinv(J.T @ (w[:, None] * J))
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    n_rot = int(prob.free.sum())
    rot_std = np.zeros(3 * prob.n_tips)
    rot_std[prob.free] = std[:n_rot]
    norms = np.linalg.norm(residual, axis=1)
    finite = bool(np.all(np.isfinite(rotvecs)) and math.isfinite(weight))
    condition, weakest = _weakest_direction(q - residual[:, None, :] / prob.n_tips, rotvecs, prob)
    information = _information_ratio(J, sigma2, prob)
    warnings: list[str] = []
    if not (converged and finite):
        warnings.append("the solver did not converge; the corrections are not reliable")
    if not condition >= WEAK_TOL:
        warnings.append(
            f"one combination of the corrections is only weakly determined (condition "
            f"{condition:.1e}, see observability.weakest_direction); its standard errors are "
            "not reliable"
        )
    if information < INFORMATION_WARN:
        warnings.append(
            f"the weakest combination of the unknowns is determined only {information:.2f} "
            "times above the reading-noise floor (observability.information_ratio): the "
            "samples barely constrain it; use more, and more varied, orientations"
        )
    if not prob.gauged:
        warnings.append(HAND_FRAME_CAVEAT)
    return CalibrationResult(
        rotation_vectors=rotvecs,
        weight=weight,
        residuals=norms,
        residual_rms=float(np.sqrt(np.mean(norms**2))),
        rotation_vector_std=rot_std.reshape(prob.n_tips, 3),
        weight_std=float(std[n_rot]) if prob.weight is None else None,
        sigma=math.sqrt(sigma2) if math.isfinite(sigma2) else math.nan,
        converged=converged and finite,
        iterations=iterations,
        gauge=GAUGE_WORLD if prob.gauged else GAUGE_HAND,
        method=settings.method,
        frame=settings.frame,
        loss=settings.loss,
        condition=condition,
        weakest_direction=weakest,
        information_ratio=information,
        warnings=tuple(warnings),
    )


def _information_ratio(J: FloatArray, sigma2: float, prob: _Problem) -> float:
    """Smallest singular value of the Jacobian over the one that reading noise alone gives.

    Noise of standard deviation ``sigma_f`` per tip-reading component puts singular values of
    about ``sigma_f sqrt(3 S)`` into the Jacobian even for a combination the true forces do
    not constrain at all, so a ratio near 1 (or below) means that combination is determined by
    noise.  ``sigma_f`` is estimated from the residuals (``sigma / sqrt(T)``).  Infinite for
    noise-free data.
    """
    if not (math.isfinite(sigma2) and sigma2 > 0.0):
        return math.inf
    scaled = J.copy()
    if prob.weight is None:  # weight column in force units, comparable with the others
        scaled[:, -1] *= float(np.median(np.linalg.norm(prob.readings, axis=2)))
    sv = np.linalg.svd(scaled, compute_uv=False)
    floor = math.sqrt(sigma2 / prob.n_tips) * math.sqrt(3.0 * prob.n_samples)
    return float(sv[-1] / floor)


def _weakest_direction(
    q_balanced: FloatArray, rotvecs: FloatArray, prob: _Problem
) -> tuple[float, FloatArray]:
    """Relative smallest singular value and its rotation-vector direction (T, 3)."""
    J = _design(q_balanced, prob, left_jacobian(rotvecs))
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    _, sv, vt = np.linalg.svd(J / norms, full_matrices=False)
    if not np.all(np.isfinite(sv)) or sv[0] == 0.0:
        return math.nan, np.zeros((prob.n_tips, 3))
    v = vt[-1] / norms
    flat = np.zeros(3 * prob.n_tips)
    flat[prob.free] = v[: int(prob.free.sum())]
    size = float(np.linalg.norm(flat))
    if size > 0:
        flat /= size
    # A sign convention so that the direction is reproducible: largest component positive.
    if flat[np.argmax(np.abs(flat))] < 0:
        flat = -flat
    return float(sv[-1] / sv[0]), flat.reshape(prob.n_tips, 3)


# --------------------------------------------------------------------------- streaming


class CalibrationAccumulator:
    """Collect samples from a stream and estimate on demand, in bounded memory.

    Keeps a sliding window of the ``window`` most recent samples (a ring buffer: calibration
    drifts, so recent samples matter most); ``window=None`` means :data:`MAX_SAMPLES`.
    Memory is ``O(window * T)`` whatever the length of the stream.  Each estimate starts from
    the previous one, so a slowly changing calibration converges in few iterations.

    Parameters
    ----------
    request_template : CalibrationRequest or CalibrationSettings
        The settings (weight, method, frame, loss, tip_masses, ...).  A request's samples
        are added first.
    window : int, optional
        Number of most recent samples kept.
    """

    def __init__(
        self,
        request_template: CalibrationRequest | CalibrationSettings,
        window: int | None = None,
    ) -> None:
        size = MAX_SAMPLES if window is None else check_positive_int(window, "window", MAX_SAMPLES)
        self.window = size
        self._forces: FloatArray | None = None
        self._hand: FloatArray | None = None
        self._count = 0  # samples currently held
        self._next = 0  # ring position of the next sample
        self._seen = 0
        self._previous: FloatArray | None = None
        self._has_hand = np.zeros(0, dtype=bool)
        if isinstance(request_template, CalibrationSettings):
            self.settings = request_template
        else:
            self.settings = request_template.settings
            for k in range(request_template.n_samples):
                hand = (
                    None
                    if request_template.hand_rotations is None
                    else request_template.hand_rotations[k]
                )
                self._store(request_template.forces[k], hand)

    @property
    def n_samples(self) -> int:
        """Samples currently held (at most ``window``)."""
        return self._count

    @property
    def n_seen(self) -> int:
        """Samples added since creation (or the last :meth:`clear`)."""
        return self._seen

    @property
    def n_tips(self) -> int | None:
        return None if self._forces is None else int(self._forces.shape[1])

    def add(self, forces: FloatArray, hand_rotation: FloatArray | None = None) -> None:
        """Keep one validated sample (see :func:`check_forces`, :func:`check_rotation_matrix`).

        Parameters
        ----------
        forces : ndarray, shape (T, 3)
            Nominal world-frame forces (N); ``T`` must match the samples before it.
        hand_rotation : ndarray, shape (3, 3), optional
            The arm's hand-to-world rotation (required for ``frame="hand"``).
        """
        where = f"samples[{self._seen}]"
        n_tips = self.n_tips
        if n_tips is not None and forces.shape[0] != n_tips:
            raise InvalidInputError(
                f"{where}.forces",
                f"has {forces.shape[0]} tips but the samples before it have {n_tips}",
            )
        if hand_rotation is None and self.settings.frame == "hand":
            raise InvalidInputError(f"{where}.hand_rotation", "is required when frame is 'hand'")
        masses = self.settings.tip_masses
        if self._forces is None and masses is not None and masses.shape[0] != forces.shape[0]:
            raise InvalidInputError(
                f"{where}.forces",
                f"has {forces.shape[0]} tips but tip_masses has {masses.shape[0]}",
            )
        self._store(forces, hand_rotation)

    def _store(self, forces: FloatArray, hand: FloatArray | None) -> None:
        if self._forces is None:
            self._forces = np.zeros((self.window, forces.shape[0], 3))
            self._hand = np.zeros((self.window, 3, 3))
            self._has_hand = np.zeros(self.window, dtype=bool)
        assert self._hand is not None
        self._forces[self._next] = forces
        self._hand[self._next] = np.eye(3) if hand is None else hand
        self._has_hand[self._next] = hand is not None
        self._next = (self._next + 1) % self.window
        self._count = min(self._count + 1, self.window)
        self._seen += 1

    def clear(self) -> None:
        """Forget every sample and the previous estimate."""
        self._forces = None
        self._hand = None
        self._count = self._next = self._seen = 0
        self._previous = None

    def request(self) -> CalibrationRequest:
        """The held samples as a request, oldest first."""
        if self._forces is None or self._hand is None or self._count == 0:
            raise InvalidInputError("samples", "needs at least one sample", 0)
        if self._count < self.window:
            order = np.arange(self._count)
        else:
            order = (np.arange(self.window) + self._next) % self.window
        with_hand = self.settings.frame == "hand" or bool(np.all(self._has_hand[order]))
        hand = self._hand[order] if with_hand else None
        return CalibrationRequest(self._forces[order].copy(), hand, self.settings)

    def estimate(self) -> CalibrationResult:
        """Solve over the held samples (warm-started from the previous estimate)."""
        result = calibrate(self.request(), initial=self._previous)
        if result.converged:
            self._previous = result.rotation_vectors
        return result
