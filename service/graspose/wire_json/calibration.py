"""Calibration, orientation and wrench-simulation bodies in the JSON contract's shape.

``POST /v1/calibrations``, ``POST /v1/orientations``, the gRPC calibration stream's samples
and the ``graspose calibrate`` CLI all read their bodies here; the numeric core
(:mod:`graspose.core.calibration`) takes validated arrays only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from graspose.core.calibration.fit import (
    DEFAULT_MAX_ITERATIONS,
    FRAMES,
    LOSSES,
    MAX_ITERATIONS,
    MAX_SAMPLES,
    METHODS,
    CalibrationAccumulator,
    CalibrationRequest,
    CalibrationResult,
    CalibrationSettings,
    Frame,
    Loss,
    Method,
    calibrate,
    check_choice,
    check_forces,
    check_positive_int,
    check_positive_number,
    check_rotation_matrices,
    check_rotation_matrix,
    check_tip_masses,
    check_weight,
    stack_hand_rotations,
)
from graspose.core.calibration.orientation import (
    INDEPENDENCE_TOL,
    OrientationRequest,
    OrientationResult,
    check_unit_vectors,
    fit_orientation,
)
from graspose.core.calibration.wrench_sim import WrenchTruth
from graspose.core.errors import InvalidInputError
from graspose.wire_json.fields import reject_unknown

FloatArray = NDArray[np.float64]


_KNOWN_REQUEST_KEYS = frozenset(
    {
        "samples",
        "weight",
        "method",
        "frame",
        "loss",
        "loss_scale",
        "tip_masses",
        "max_iterations",
    }
)


_KNOWN_SAMPLE_KEYS = frozenset({"forces", "hand_rotation", "raw_forces", "tip_rotations"})


def _check_keys(data: Mapping[str, Any], known: frozenset[str], field_name: str) -> None:
    reject_unknown(
        data, tuple(known), field_name, f"is not a known field (known: {', '.join(sorted(known))})"
    )


def calibration_settings_from_dict(
    data: Mapping[str, Any], n_tips: int | None = None
) -> CalibrationSettings:
    """Validate the non-sample fields of a request dict (``samples`` is ignored here)."""
    if not isinstance(data, Mapping):
        raise InvalidInputError("body", "must be an object", data)
    _check_keys(data, _KNOWN_REQUEST_KEYS, "")
    method = check_choice(data.get("method"), "method", METHODS, "lm")
    frame = check_choice(data.get("frame"), "frame", FRAMES, "world")
    loss = check_choice(data.get("loss"), "loss", LOSSES, "linear")
    if loss != "linear" and method != "lm":
        raise InvalidInputError("loss", f"a robust loss needs method 'lm', not {method!r}", loss)
    loss_scale = data.get("loss_scale")
    max_iterations = data.get("max_iterations")
    return CalibrationSettings(
        weight=check_weight(data.get("weight"), "weight"),
        method=cast(Method, method),
        frame=cast(Frame, frame),
        loss=cast(Loss, loss),
        loss_scale=None if loss_scale is None else check_positive_number(loss_scale, "loss_scale"),
        tip_masses=check_tip_masses(data.get("tip_masses"), "tip_masses", n_tips),
        max_iterations=(
            DEFAULT_MAX_ITERATIONS
            if max_iterations is None
            else check_positive_int(max_iterations, "max_iterations", MAX_ITERATIONS)
        ),
    )


def sample_from_dict(
    sample: Any, index: int, frame: str, n_tips: int | None = None
) -> tuple[FloatArray, FloatArray | None]:
    """Validate one sample dict.

    Parameters
    ----------
    sample : dict
        ``{"forces": (T, 3)}`` or ``{"raw_forces": (T, 3), "tip_rotations": (T, 3, 3)}``,
        plus ``"hand_rotation": (3, 3)`` (required when ``frame == "hand"``).
    index : int
        Position of the sample, used in error fields (``samples[index].forces``).
    frame : str
        ``"world"`` or ``"hand"``.
    n_tips : int, optional
        Required tip count (that of the samples before it).

    Returns
    -------
    forces : ndarray, shape (T, 3)
        Nominal world-frame forces (N).
    hand_rotation : ndarray, shape (3, 3), or None
    """
    where = f"samples[{index}]"
    if not isinstance(sample, Mapping):
        raise InvalidInputError(where, "must be an object", sample)
    _check_keys(sample, _KNOWN_SAMPLE_KEYS, where)
    has_forces = sample.get("forces") is not None
    has_raw = sample.get("raw_forces") is not None
    if has_forces == has_raw:
        raise InvalidInputError(
            f"{where}.forces", "give exactly one of forces or raw_forces (+ tip_rotations)"
        )
    if has_forces:
        forces = _check_tip_count(sample["forces"], f"{where}.forces", n_tips)
    else:
        raw = _check_tip_count(sample["raw_forces"], f"{where}.raw_forces", n_tips)
        if sample.get("tip_rotations") is None:
            raise InvalidInputError(f"{where}.tip_rotations", "is required with raw_forces")
        tip_rotations = check_rotation_matrices(
            sample["tip_rotations"], f"{where}.tip_rotations", raw.shape[0]
        )
        forces = np.einsum("tab,tb->ta", tip_rotations, raw)
    hand_rotation: FloatArray | None = None
    if sample.get("hand_rotation") is not None:
        hand_rotation = check_rotation_matrix(sample["hand_rotation"], f"{where}.hand_rotation")
    elif frame == "hand":
        raise InvalidInputError(f"{where}.hand_rotation", "is required when frame is 'hand'")
    return forces, hand_rotation


def _check_tip_count(value: Any, field_name: str, n_tips: int | None) -> FloatArray:
    forces = check_forces(value, field_name)
    if n_tips is not None and forces.shape[0] != n_tips:
        raise InvalidInputError(
            field_name,
            f"has {forces.shape[0]} tips but the samples before it have {n_tips}",
            value,
        )
    return forces


def calibration_request_from_dict(data: Mapping[str, Any]) -> CalibrationRequest:
    """Validate a calibration request dict (the JSON wire shape) into a request.

    Raises
    ------
    InvalidInputError
        Naming the first offending field, e.g. ``samples[3].forces``.
    """
    if not isinstance(data, Mapping):
        raise InvalidInputError("body", "must be an object", data)
    samples = data.get("samples")
    if not isinstance(samples, Sequence) or isinstance(samples, (str, bytes)):
        raise InvalidInputError("samples", "must be a list of samples", samples)
    if len(samples) == 0:
        raise InvalidInputError("samples", "needs at least one sample", 0)
    if len(samples) > MAX_SAMPLES:
        raise InvalidInputError("samples", f"allows at most {MAX_SAMPLES} samples", len(samples))
    settings = calibration_settings_from_dict(data)
    forces_list: list[FloatArray] = []
    rotations: list[FloatArray | None] = []
    n_tips: int | None = None
    for k, sample in enumerate(samples):
        forces, hand_rotation = sample_from_dict(sample, k, settings.frame, n_tips)
        n_tips = forces.shape[0]
        forces_list.append(forces)
        rotations.append(hand_rotation)
    assert n_tips is not None
    if settings.tip_masses is not None and settings.tip_masses.shape[0] != n_tips:
        raise InvalidInputError(
            "tip_masses",
            f"has {settings.tip_masses.shape[0]} entries but the samples have {n_tips} tips",
            settings.tip_masses.tolist(),
        )
    hand_rotations = stack_hand_rotations(rotations, settings.frame)
    return CalibrationRequest(np.stack(forces_list), hand_rotations, settings)


def _json_float(value: float | None) -> float | None:
    """``None`` for missing or non-finite numbers (JSON has no NaN)."""
    return None if value is None or not math.isfinite(value) else float(value)


def _json_floats(values: FloatArray) -> list[Any]:
    """Nested lists with non-finite entries as ``None``."""
    return [_json_floats(v) if np.ndim(v) else _json_float(float(v)) for v in values]


def calibrate_dict(data: Mapping[str, Any]) -> dict[str, Any]:
    """Validate a request dict, solve it and return the response dict."""
    return calibration_result_to_dict(calibrate(calibration_request_from_dict(data)))


def calibration_result_to_dict(result: CalibrationResult) -> dict[str, Any]:
    """The JSON response shape (angles in rad, forces in N)."""
    rot = result.rotations
    quats = rot.as_quat(canonical=True)
    eulers = rot.as_euler("ZYX")
    return {
        "corrections": [
            {
                "quaternion": quats[i].tolist(),
                "rotation_vector": result.rotation_vectors[i].tolist(),
                "euler_zyx": eulers[i].tolist(),
            }
            for i in range(result.n_tips)
        ],
        "weight": _json_float(result.weight),
        "residual_rms": _json_float(result.residual_rms),
        "residuals": _json_floats(result.residuals),
        "standard_errors": {
            "rotation_vector": _json_floats(result.rotation_vector_std),
            "weight": _json_float(result.weight_std),
            "sigma": _json_float(result.sigma),
        },
        "converged": result.converged,
        "iterations": result.iterations,
        "gauge": result.gauge,
        "method": result.method,
        "frame": result.frame,
        "loss": result.loss,
        "n_samples": int(result.residuals.shape[0]),
        "observability": {
            "condition": _json_float(result.condition),
            "weakest_direction": result.weakest_direction.tolist(),
            "information_ratio": _json_float(result.information_ratio),
        },
        "warnings": list(result.warnings),
    }


def accumulator_from_dict(
    template: Mapping[str, Any], window: int | None = None
) -> CalibrationAccumulator:
    """A stream accumulator from a request-shaped dict: its settings, then its samples."""
    settings = calibration_settings_from_dict(template)  # checks it is an object; skips samples
    acc = CalibrationAccumulator(settings, window=window)
    for sample in template.get("samples") or []:
        add_sample(acc, sample)
    return acc


def add_sample(acc: CalibrationAccumulator, sample: Any) -> None:
    """Validate one sample dict (see :func:`sample_from_dict`) and add it to ``acc``."""
    forces, hand_rotation = sample_from_dict(sample, acc.n_seen, acc.settings.frame, acc.n_tips)
    acc.add(forces, hand_rotation)


_KNOWN_KEYS = frozenset({"measured_normals", "model_normals"})


def orientation_request_from_dict(data: Mapping[str, Any]) -> OrientationRequest:
    """Validate ``{"measured_normals": (K, 3), "model_normals": (K, 3)}``.

    Raises
    ------
    InvalidInputError
        Fewer than 3 faces, mismatched counts, zero or non-finite vectors, or model normals of
        rank < 3 (the field is named).
    """
    if not isinstance(data, Mapping):
        raise InvalidInputError("body", "must be an object", data)
    reject_unknown(data, tuple(_KNOWN_KEYS), "", "is not a known field")
    for key in ("measured_normals", "model_normals"):
        if data.get(key) is None:
            raise InvalidInputError(key, "is required")
    measured = check_unit_vectors(data["measured_normals"], "measured_normals")
    model = check_unit_vectors(data["model_normals"], "model_normals")
    for key, normals in (("measured_normals", measured), ("model_normals", model)):
        if normals.shape[0] < 3:
            raise InvalidInputError(key, "needs normals of at least 3 faces", normals.shape)
    if measured.shape[0] != model.shape[0]:
        raise InvalidInputError(
            "measured_normals",
            f"has {measured.shape[0]} normals but model_normals has {model.shape[0]}",
            measured.shape,
        )
    sv = np.linalg.svd(model, compute_uv=False)
    if sv[2] < INDEPENDENCE_TOL * sv[0]:
        raise InvalidInputError(
            "model_normals",
            f"the model normals span fewer than 3 dimensions (singular values "
            f"{np.array2string(sv, precision=3)}): pick faces whose normals are independent",
        )
    return OrientationRequest(measured, model)


def fit_orientation_dict(data: Mapping[str, Any]) -> dict[str, Any]:
    """Validate a request dict, fit it and return the response dict."""
    return orientation_result_to_dict(fit_orientation(orientation_request_from_dict(data)))


def orientation_result_to_dict(result: OrientationResult) -> dict[str, Any]:
    """The JSON response shape (radians)."""
    rot = result.rotation
    return {
        "quaternion": rot.as_quat(canonical=True).tolist(),
        "rotation_vector": result.rotation_vector.tolist(),
        "euler_zyx": rot.as_euler("ZYX").tolist(),
        "residuals_rad": result.residuals_rad.tolist(),
        "rms_rad": result.rms_rad,
        "converged": result.converged,
        "iterations": result.iterations,
    }


def wrench_truth_to_dict(truth: WrenchTruth) -> dict[str, Any]:
    """A JSON-friendly summary (no per-sample arrays)."""
    return {
        "corrections": truth.corrections.tolist(),
        "gauged_corrections": truth.gauged_corrections.tolist(),
        "weight": truth.weight,
        "contacts": truth.contacts.tolist(),
        "bias": truth.bias.tolist(),
        "frame": truth.frame,
    }
