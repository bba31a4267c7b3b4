"""Orientation from contact normals: exact recovery, the angle objective, validation."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from graspose.core.calibration.orientation import fit_orientation
from graspose.core.errors import InvalidInputError
from graspose.wire_json import fit_orientation_dict, orientation_request_from_dict

BOX = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0]], dtype=float)


def request_for(rotation: Any, model: np.ndarray, noise: float = 0.0, seed: int = 0) -> dict:
    measured = model @ rotation.as_matrix().T
    measured = measured + noise * np.random.default_rng(seed).normal(size=measured.shape)
    return {"measured_normals": measured.tolist(), "model_normals": model.tolist()}


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    st.integers(3, 7),
    st.integers(0, 10_000),
)
def test_recovers_a_known_rotation_exactly(rotvec: list[float], n_faces: int, seed: int) -> None:
    model = np.random.default_rng(seed).normal(size=(n_faces, 3))
    if np.linalg.svd(model / np.linalg.norm(model, axis=1)[:, None], compute_uv=False)[2] < 0.05:
        return  # nearly dependent normals are refused or ill-conditioned; tested below
    truth = Rotation.from_rotvec(rotvec)
    result = fit_orientation(orientation_request_from_dict(request_for(truth, model)))
    assert (result.rotation * truth.inv()).magnitude() < 1e-9
    assert np.max(result.residuals_rad) < 1e-9
    assert result.rms_rad < 1e-9


def test_three_box_faces_and_non_unit_inputs() -> None:
    truth = Rotation.from_euler("ZYX", [0.4, -0.2, 1.1])
    data = request_for(truth, BOX[:3] * [[2.0], [0.5], [7.0]])
    result = fit_orientation(orientation_request_from_dict(data))
    assert (result.rotation * truth.inv()).magnitude() < 1e-12


def test_refines_the_angle_objective_beyond_the_svd_start() -> None:
    model = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.6, 0.8, 0], [0, -0.6, 0.8]])
    improved = 0
    for seed in range(10):
        data = request_for(Rotation.from_rotvec([0.3, 0.2, -0.5]), model, noise=0.15, seed=seed)
        parsed = orientation_request_from_dict(data)
        result = fit_orientation(parsed)
        start, _ = Rotation.align_vectors(parsed.measured_normals, parsed.model_normals)
        predicted = parsed.model_normals @ start.as_matrix().T
        cosines = np.clip(np.sum(predicted * parsed.measured_normals, axis=1), -1, 1)
        start_cost = float(np.sum(np.arccos(cosines) ** 2))
        cost = float(np.sum(result.residuals_rad**2))
        assert cost <= start_cost + 1e-12
        improved += cost < start_cost - 1e-9
        # the solution is a stationary point of the angle objective
        for axis in np.eye(3):
            for h in (1e-4, -1e-4):
                turned = Rotation.from_rotvec(h * axis) * result.rotation
                p = parsed.model_normals @ turned.as_matrix().T
                c = np.clip(np.sum(p * parsed.measured_normals, axis=1), -1, 1)
                assert float(np.sum(np.arccos(c) ** 2)) >= cost - 1e-9
    assert improved >= 8


def test_response_shape() -> None:
    truth = Rotation.from_rotvec([0.1, 0.2, 0.3])
    response = fit_orientation_dict(request_for(truth, BOX, noise=0.01))
    assert json.loads(json.dumps(response, allow_nan=False)) == response
    assert set(response) >= {
        "quaternion",
        "rotation_vector",
        "euler_zyx",
        "residuals_rad",
        "rms_rad",
    }
    assert len(response["residuals_rad"]) == 4
    q = Rotation.from_quat(response["quaternion"])
    assert np.allclose(q.as_rotvec(), response["rotation_vector"])
    assert (Rotation.from_euler("ZYX", response["euler_zyx"]) * q.inv()).magnitude() < 1e-12
    assert response["rms_rad"] == pytest.approx(
        np.sqrt(np.mean(np.square(response["residuals_rad"])))
    )


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ([], "body"),
        ({"model_normals": BOX.tolist()}, "measured_normals"),
        ({"measured_normals": BOX.tolist()}, "model_normals"),
        (
            {"measured_normals": BOX[:2].tolist(), "model_normals": BOX[:2].tolist()},
            "measured_normals",  # the first of the two, as the body lists them
        ),
        ({"measured_normals": BOX[:3].tolist(), "model_normals": BOX.tolist()}, "measured_normals"),
        (
            {
                "measured_normals": BOX[:3].tolist(),
                "model_normals": [[1, 0, 0], [0, 1, 0], [1, 1, 0]],
            },
            "model_normals",
        ),
        (
            {
                "measured_normals": BOX.tolist(),
                "model_normals": [[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]],
            },
            "model_normals",
        ),
        (
            {
                "measured_normals": [[1, 0, 0], [0, 0, 0], [0, 0, 1]],
                "model_normals": BOX[:3].tolist(),
            },
            "measured_normals[1]",
        ),
        (
            {
                "measured_normals": [[1, 0, float("nan")], [0, 1, 0], [0, 0, 1]],
                "model_normals": BOX[:3].tolist(),
            },
            "measured_normals",
        ),
        (
            {"measured_normals": [[1, 0], [0, 1], [0, 0]], "model_normals": BOX[:3].tolist()},
            "measured_normals",
        ),
        ({"measured_normals": "abc", "model_normals": BOX[:3].tolist()}, "measured_normals"),
        (
            {"measured_normals": BOX.tolist(), "model_normals": BOX.tolist(), "weights": [1]},
            "weights",
        ),
    ],
    ids=[
        "not a dict",
        "measured missing",
        "model missing",
        "two faces",
        "count mismatch",
        "coplanar normals",
        "opposite pairs in a plane",
        "zero vector",
        "nan",
        "2-vectors",
        "text",
        "unknown key",
    ],
)
def test_rejects_bad_requests_naming_the_field(data: Any, field: str) -> None:
    with pytest.raises(InvalidInputError) as info:
        fit_orientation(orientation_request_from_dict(data))
    assert info.value.field == field, str(info.value)
