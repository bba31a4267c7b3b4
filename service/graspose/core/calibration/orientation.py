"""Object orientation from measured contact normals.

Given unit normals measured at contacts on ``K >= 3`` known faces (world frame, after the tip
corrections of :mod:`graspose.core.calibration.fit`) and the same faces' normals in the object
model's frame, find the rotation ``R`` (object to world) minimising the sum of squared angles
between ``R @ model_k`` and ``measured_k``.

The start is the SVD (Kabsch / Wahba) solution, which minimises the sum of squared chord
lengths; it is then refined on the angle objective itself with ``least_squares``.  Each face's
residual is the rotation vector that takes the measured normal onto the predicted one, whose
norm is the angle error, so the objective is smooth even where an angle is zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from graspose.core.calibration.fit import check_array
from graspose.core.errors import InvalidInputError

FloatArray = NDArray[np.float64]

#: At most this many faces per request.
MAX_FACES = 1000
#: The model normals' smallest singular value relative to the largest must exceed this.
INDEPENDENCE_TOL = 1e-6


@dataclass(frozen=True)
class OrientationRequest:
    """Validated unit normals.

    Attributes
    ----------
    measured_normals : ndarray, shape (K, 3)
        Unit contact normals in the world frame.
    model_normals : ndarray, shape (K, 3)
        Unit normals of the same faces in the object frame (linearly independent, rank 3).
    """

    measured_normals: FloatArray
    model_normals: FloatArray


@dataclass(frozen=True)
class OrientationResult:
    """The fitted orientation.

    Attributes
    ----------
    rotation_vector : ndarray, shape (3,)
        Object-to-world rotation (rad).
    residuals_rad : ndarray, shape (K,)
        Angle between each measured normal and the rotated model normal (rad).
    rms_rad : float
        Root mean square of ``residuals_rad``.
    converged : bool
    iterations : int
    """

    rotation_vector: FloatArray
    residuals_rad: FloatArray
    rms_rad: float
    converged: bool
    iterations: int

    @property
    def rotation(self) -> Any:
        """The orientation as a ``scipy.spatial.transform.Rotation``."""
        return Rotation.from_rotvec(self.rotation_vector)


def check_unit_vectors(value: Any, field_name: str) -> FloatArray:
    """Coerce a list of non-zero 3-vectors and normalise them, shape ``(K, 3)``."""
    out = check_array(value, field_name, (None, 3))
    if out.shape[0] > MAX_FACES:
        raise InvalidInputError(field_name, f"allows at most {MAX_FACES} normals", out.shape[0])
    norms = np.linalg.norm(out, axis=1)
    bad = np.flatnonzero(norms < 1e-12)
    if bad.size:
        k = int(bad[0])
        raise InvalidInputError(f"{field_name}[{k}]", "must be a non-zero vector", out[k].tolist())
    return np.asarray(out / norms[:, None])


def _angles(measured: FloatArray, predicted: FloatArray) -> FloatArray:
    """Angles (K,) between unit vectors (K, 3)."""
    cross = np.linalg.norm(np.cross(measured, predicted), axis=1)
    dot = np.sum(measured * predicted, axis=1)
    return np.asarray(np.arctan2(cross, dot))


def _angle_vectors(measured: FloatArray, predicted: FloatArray) -> FloatArray:
    """Rotation vectors (K, 3) taking each measured normal onto the predicted one."""
    cross = np.cross(measured, predicted)
    s = np.linalg.norm(cross, axis=1)
    theta = np.arctan2(s, np.sum(measured * predicted, axis=1))
    scale = np.where(s > 1e-12, theta / np.where(s > 1e-12, s, 1.0), 1.0)
    return np.asarray(cross * scale[:, None])


def fit_orientation(request: OrientationRequest) -> OrientationResult:
    """Fit the object-to-world rotation to the normals (least squared angle errors).

    Parameters
    ----------
    request : OrientationRequest

    Returns
    -------
    OrientationResult
    """
    measured, model = request.measured_normals, request.model_normals
    start, _ = Rotation.align_vectors(measured, model)
    base = start.as_matrix()
    rotated = model @ base.T  # (K, 3)

    def fun(x: FloatArray) -> FloatArray:
        R = Rotation.from_rotvec(x).as_matrix()
        return _angle_vectors(measured, rotated @ R.T).reshape(-1)

    sol = least_squares(fun, np.zeros(3), jac="3-point", method="lm", xtol=1e-14, ftol=1e-14)
    rotation = Rotation.from_rotvec(np.asarray(sol.x, dtype=float)) * start
    # Keep the refinement only if it does not lose to the start (it never should).
    angles = _angles(measured, model @ rotation.as_matrix().T)
    start_angles = _angles(measured, rotated)
    if float(np.sum(angles**2)) > float(np.sum(start_angles**2)):
        rotation, angles = start, start_angles
    return OrientationResult(
        rotation_vector=np.asarray(rotation.as_rotvec(), dtype=float),
        residuals_rad=angles,
        rms_rad=float(math.sqrt(float(np.mean(angles**2)))),
        converged=bool(sol.status > 0),
        iterations=int(sol.nfev),
    )
