"""Simulated fingertip force readings of a grasped object turned through orientations.

The model: ``T`` point contacts on a rigid object, fixed in the object (and hand) frame while
the arm turns the hand.  In every orientation the tip forces hold the object in static
equilibrium: they sum to the weight vector ``(0, 0, -W)`` and (for three or more tips) their
moments about the centre of mass cancel.  On top of the least-norm equilibrium solution sits an
internal (squeezing) component from the null space of the equilibrium equations, constant in
the object frame, as a grip servoed to set points inside the object produces.

Each tip has a sensor frame whose z axis points along the inward contact normal.  The readings
are what the sensors would report if the tip frames were off by the given errors: in the
``"world"`` model the true tip-to-world rotation is ``E_i @ nominal`` (``E_i`` constant in the
world frame, the paper's model); in the ``"hand"`` model it is ``H_s @ C_i @ (hand frame
nominal)``, the error constant in the hand frame.  Either way ``tip_errors`` are the
*corrections* (nominal to true) that calibration should recover.  Noise and a constant per-tip
bias are added to the tip-frame readings.

Two scales for the noise and bias percentages (``noise_scale``):

``"tip_force"`` (the default)
    A fraction of the tip's own reading, squeeze included.  With the default squeeze of 3 the
    mean tip force is about 3 times the weight, so "10 %" is about 30 N per tip on a 100 N
    object.
``"weight"``
    A fraction of the object's weight W, the scale of Siegel (1991): his simulated noise is a
    "percent of the signal" (§5.6.4), the signal being "the total external force applied to the
    object due to gravity" and the squeeze being what the method must overcome (§5.1.2).  "10 %"
    is 10 N per tip on a 100 N object, whatever the squeeze.

The output is a calibration request dict (the wire shape of
:func:`graspose.wire_json.calibration_request_from_dict`) and the truth behind it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from graspose.core.calibration.fit import (
    GRAVITY,
    MAX_SAMPLES,
    MAX_TIPS,
    apply_gauge,
    check_array,
    skew,
)
from graspose.core.errors import InvalidInputError

FloatArray = NDArray[np.float64]

NoiseScale = Literal["tip_force", "weight"]
#: What ``noise`` and a float ``bias`` are fractions of (see the module docstring).
NOISE_SCALES: tuple[str, ...] = ("tip_force", "weight")


@dataclass(frozen=True)
class WrenchTruth:
    """What the simulated readings were made from.

    Attributes
    ----------
    corrections : ndarray, shape (T, 3)
        The tip corrections (nominal to true) as rotation vectors (rad), as given.
    gauged_corrections : ndarray, shape (T, 3)
        ``corrections`` in the solver's gauge (``world``: rotated about world z so tip 0's
        vector has no z component; ``hand``: unchanged).  Compare estimates with these.
    weight : float
        Object weight (N).
    forces : ndarray, shape (S, T, 3)
        True forces the object applies to the tips, world frame (N).
    hand_rotations : ndarray, shape (S, 3, 3)
        Hand (= object) to world rotation per sample.
    contacts : ndarray, shape (T, 3)
        Contact points relative to the centre of mass, object frame (m).
    bias : ndarray, shape (T, 3)
        Constant offset added to each tip's readings, tip frame (N).
    frame : str
        The error model, ``"world"`` or ``"hand"``.
    """

    corrections: FloatArray
    gauged_corrections: FloatArray
    weight: float
    forces: FloatArray
    hand_rotations: FloatArray
    contacts: FloatArray
    bias: FloatArray
    frame: str


def random_tip_errors(n_tips: int, magnitude: float, rng: np.random.Generator) -> FloatArray:
    """Rotation vectors of the given angle (rad) about uniformly random axes, shape (T, 3)."""
    axes = rng.normal(size=(n_tips, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return np.asarray(magnitude * axes)


def random_orientations(n: int, spread: float, rng: np.random.Generator) -> FloatArray:
    """Hand orientations, shape (n, 3, 3).

    ``spread >= pi`` samples SO(3) uniformly; otherwise random axes with angles uniform in
    ``[0, spread]`` (``spread = 0``: every sample in the identity orientation).
    """
    if spread >= math.pi:
        return np.asarray(Rotation.random(n, random_state=rng).as_matrix()).reshape(n, 3, 3)
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0.0, spread, size=(n, 1))
    return np.asarray(Rotation.from_rotvec(axes * angles).as_matrix()).reshape(n, 3, 3)


def _contacts(n_tips: int, radius: float, rng: np.random.Generator) -> FloatArray:
    """Contact points spread round the object, shape (T, 3) (m)."""
    angles = 2.0 * math.pi * np.arange(n_tips) / n_tips + rng.uniform(-0.3, 0.3, n_tips)
    heights = rng.uniform(-0.3, 0.3, n_tips)
    points = np.stack([np.cos(angles), np.sin(angles), heights], axis=1)
    return np.asarray(radius * points)


def _tip_frames(contacts: FloatArray, rng: np.random.Generator) -> FloatArray:
    """Tip-to-object rotations (T, 3, 3): z along the inward normal, random twist about it."""
    z = -contacts / np.linalg.norm(contacts, axis=1, keepdims=True)
    helper = np.where(np.abs(z[:, [0]]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    base = np.stack([x, y, z], axis=2)
    twist = Rotation.from_rotvec(
        np.outer(rng.uniform(-math.pi, math.pi, contacts.shape[0]), [0, 0, 1])
    )
    return np.asarray(np.einsum("tab,tbc->tac", base, twist.as_matrix()))


def _equilibrium(contacts: FloatArray) -> FloatArray:
    """Equilibrium matrix ``E`` (3 or 6, 3T): force sum (and moments for three or more tips)."""
    n_tips = contacts.shape[0]
    force_rows = np.tile(np.eye(3), (1, n_tips))
    if n_tips < 3:
        return np.asarray(force_rows)
    moment_rows = np.hstack(list(skew(contacts)))
    return np.asarray(np.vstack([force_rows, moment_rows]))


def simulate_wrenches(
    n_tips: int = 3,
    n_samples: int = 50,
    weight: float = 100.0,
    tip_errors: Any = None,
    noise: float = 0.0,
    bias: Any = 0.0,
    frame: str = "world",
    seed: int | None = 0,
    *,
    weight_known: bool = True,
    squeeze: float = 3.0,
    spread: float = math.pi,
    tip_masses: Any = None,
    raw: bool = False,
    radius: float = 0.05,
    method: str = "lm",
    loss: str = "linear",
    hand_rotations: bool = True,
    noise_scale: NoiseScale = "tip_force",
) -> tuple[dict[str, Any], WrenchTruth]:
    """Simulate calibration samples.

    Parameters
    ----------
    n_tips : int
        Number of fingertips T (1..16).  With three or more tips the moments balance too.
    n_samples : int
        Number of orientations S.
    weight : float
        Object weight W (N).
    tip_errors : array_like, shape (T, 3), optional
        Corrections (nominal to true) as rotation vectors (rad); zero if omitted.
    noise : float
        Isotropic Gaussian reading noise, independent per tip and sample, whose RMS length is
        ``noise`` times the reference that ``noise_scale`` names (0.1 = "10 percent"; each
        component's standard deviation is ``noise / sqrt(3)`` times the reference).
    bias : float or array_like, shape (T, 3)
        Constant per-tip offset in the tip frame: a float is a magnitude relative to the
        reference that ``noise_scale`` names (random direction per tip), an array gives the
        offsets in N.
    frame : {"world", "hand"}
        Error model (see the module docstring).
    seed : int or None
        Seed of the random generator (contacts, tip frames, orientations, noise).
    weight_known : bool
        Put the weight into the request (else ``"weight": null``).
    squeeze : float
        Mean internal (squeezing) force per tip, in multiples of the weight.
    spread : float
        Largest orientation angle from the identity (rad); ``>= pi`` samples SO(3) uniformly,
        0 holds every sample in one orientation.
    tip_masses : array_like, shape (T,), optional
        Tip masses (kg): readings then include each tip's own weight, and the request says so.
    raw : bool
        Write tip-frame ``raw_forces`` plus nominal ``tip_rotations`` instead of ``forces``.
    radius : float
        Distance of the contacts from the centre of mass (m).
    method, loss : str
        Copied into the request.
    hand_rotations : bool
        Also write each sample's ``hand_rotation`` in the ``world`` model (it is always
        written for ``hand``); the world-frame solver uses it only to check observability.
    noise_scale : {"tip_force", "weight"}
        The reference of ``noise`` and of a float ``bias``.  ``"tip_force"``: the noise of a
        reading is relative to the magnitude of that tip's noise-free reading, shape (S, T), and
        the bias to the mean of those magnitudes (squeeze included).  ``"weight"``: both are
        relative to the object weight W (N), the paper's scale (Siegel 1991 §5.6.4 and
        §5.1.2): noise RMS ``noise * W`` per tip reading, bias magnitude ``bias * W`` per tip.

    Returns
    -------
    request : dict
        A calibration request in the wire shape.
    truth : WrenchTruth
    """
    if isinstance(n_tips, bool) or not 1 <= int(n_tips) <= MAX_TIPS:
        raise InvalidInputError("n_tips", f"must lie in [1, {MAX_TIPS}]", n_tips)
    if isinstance(n_samples, bool) or not 1 <= int(n_samples) <= MAX_SAMPLES:
        raise InvalidInputError("n_samples", f"must lie in [1, {MAX_SAMPLES}]", n_samples)
    if frame not in ("world", "hand"):
        raise InvalidInputError("frame", "must be one of world, hand", frame)
    if not (math.isfinite(weight) and weight > 0.0):
        raise InvalidInputError("weight", "must be a positive finite number (N)", weight)
    if not (math.isfinite(noise) and noise >= 0.0):
        raise InvalidInputError("noise", "must be a non-negative fraction", noise)
    if not isinstance(noise_scale, str) or noise_scale not in NOISE_SCALES:
        raise InvalidInputError(
            "noise_scale", f"must be one of {', '.join(NOISE_SCALES)}", noise_scale
        )
    T, S = int(n_tips), int(n_samples)
    rng = np.random.default_rng(seed)
    errors = (
        np.zeros((T, 3)) if tip_errors is None else check_array(tip_errors, "tip_errors", (T, 3))
    )
    masses = None if tip_masses is None else check_array(tip_masses, "tip_masses", (T,))

    contacts = _contacts(T, radius, rng)
    tip_to_object = _tip_frames(contacts, rng)
    hand = random_orientations(S, spread, rng)

    # Equilibrium in the object frame: least-norm part + constant internal (squeeze) part.
    E = _equilibrium(contacts)
    E_pinv = np.linalg.pinv(E)
    _, sv, vt = np.linalg.svd(E)
    null = vt[int(np.sum(sv > 1e-10 * sv[0])) :].T  # (3T, k)
    down_object = np.einsum("sba,b->sa", hand, [0.0, 0.0, -weight])  # (S, 3)
    rhs = np.zeros((S, E.shape[0]))
    rhs[:, :3] = down_object
    particular = rhs @ E_pinv.T  # (S, 3T)
    internal = np.zeros(3 * T)
    if null.shape[1] > 0 and squeeze > 0.0:
        outward = contacts / np.linalg.norm(contacts, axis=1, keepdims=True)
        wish = outward.reshape(-1) + 0.5 * rng.normal(size=3 * T)
        internal = null @ (null.T @ wish)
        mean_tip = float(np.mean(np.linalg.norm(internal.reshape(T, 3), axis=1)))
        internal *= squeeze * weight / max(mean_tip, 1e-300)
    forces_object = (particular + internal).reshape(S, T, 3)
    forces_world = np.einsum("sab,stb->sta", hand, forces_object)

    # Sensor frames: nominal tip-to-world, and the true one under the error model.
    correction = Rotation.from_rotvec(errors).as_matrix()  # (T, 3, 3)
    nominal = np.einsum("sab,tbc->stac", hand, tip_to_object)  # (S, T, 3, 3)
    if frame == "world":
        true_tip = np.einsum("tab,stbc->stac", correction, nominal)
    else:
        true_tip = np.einsum("sab,tbc,tcd->stad", hand, correction, tip_to_object)
    loads = forces_world.copy()
    if masses is not None:
        loads[..., 2] -= GRAVITY * masses[None, :]
    clean = np.einsum("stba,stb->sta", true_tip, loads)  # tip-frame readings (S, T, 3)

    # the reference of the percentages: each reading's magnitude (S, T, 1), or the weight
    if noise_scale == "weight":
        reference: FloatArray | float = float(weight)
        bias_reference = float(weight)
    else:
        reference = np.linalg.norm(clean, axis=2, keepdims=True)
        bias_reference = float(np.mean(reference))
    if isinstance(bias, (int, float)) and not isinstance(bias, bool):
        if not (math.isfinite(bias) and bias >= 0.0):
            raise InvalidInputError("bias", "must be a non-negative fraction or (T, 3)", bias)
        directions = rng.normal(size=(T, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        offsets = float(bias) * bias_reference * directions
    else:
        offsets = check_array(bias, "bias", (T, 3))
    # isotropic noise whose RMS length is `noise` times the reference
    readings = (
        clean + offsets[None] + (noise / math.sqrt(3.0)) * reference * rng.normal(size=clean.shape)
    )

    samples: list[dict[str, Any]] = []
    nominal_world = np.einsum("stab,stb->sta", nominal, readings)
    for s in range(S):
        if raw:
            sample: dict[str, Any] = {
                "raw_forces": readings[s].tolist(),
                "tip_rotations": nominal[s].tolist(),
            }
        else:
            sample = {"forces": nominal_world[s].tolist()}
        if frame == "hand" or hand_rotations:
            sample["hand_rotation"] = hand[s].tolist()
        samples.append(sample)
    request: dict[str, Any] = {
        "samples": samples,
        "weight": float(weight) if weight_known else None,
        "method": method,
        "frame": frame,
        "loss": loss,
    }
    if masses is not None:
        request["tip_masses"] = masses.tolist()
    gauged = apply_gauge(errors) if frame == "world" else errors.copy()
    truth = WrenchTruth(
        corrections=errors,
        gauged_corrections=gauged,
        weight=float(weight),
        forces=forces_world,
        hand_rotations=hand,
        contacts=contacts,
        bias=offsets,
        frame=frame,
    )
    return request, truth
