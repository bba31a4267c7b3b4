"""Frames of 3-D parts: the full pose of a part whose slice has a planar pose.

A part resting on a stable face and grasped in a plane at height ``h`` above the table is
solved as its slice (:mod:`graspose.core.solid.section`), in the *section frame*: the face's
rest frame (z up from the table) moved down by ``h``, so the grasp plane is z = 0.  A planar
pose ``(x, y, theta)`` of the slice in the palm frame places the whole part:

    palm_from_mesh = [Rz(theta) | (x, y, 0)] @ section_from_rest(h) @ rest_from_mesh.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from graspose.core.model import FaceSection, Pose, Pose3D

FloatArray = NDArray[np.float64]


def palm_from_mesh(pose: Pose, section: FaceSection) -> FloatArray:
    """The 4 x 4 transform taking a mesh point to the palm frame, for a planar ``pose``."""
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    planar = np.array(
        [[c, -s, 0.0, pose.x], [s, c, 0.0, pose.y], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )
    down = np.eye(4)
    down[2, 3] = -section.height
    out: FloatArray = planar @ down @ np.asarray(section.rest_from_mesh, dtype=float)
    return out


def pose3d_of(pose: Pose, section: FaceSection) -> Pose3D:
    """The part's 6-DoF pose for a planar ``pose`` of its slice on ``section``'s face."""
    m = palm_from_mesh(pose, section)
    q = Rotation.from_matrix(m[:3, :3]).as_quat()  # x, y, z, w
    if q[3] < 0:  # one of the two signs, always the same one
        q = -q
    position = tuple(float(v) for v in m[:3, 3])
    quaternion = tuple(float(v) for v in q)
    return Pose3D(position, quaternion)  # type: ignore[arg-type]
