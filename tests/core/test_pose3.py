"""Pose from three hypotheses against known placements."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspose.core.geometry.planar import polygon_edge_normals, world_from_object
from graspose.core.solver.pose3 import ev_rows, triple_roots
from graspose.core.solver.pose3 import ve_rows as _ve_rows

SQUARE = np.array([[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]])


def _ve(vertex: np.ndarray, pose: np.ndarray, normal_angle: float) -> np.ndarray:
    """A VE row whose face line passes through the placed vertex with the given normal."""
    n = np.array([math.cos(normal_angle), math.sin(normal_angle)])
    p = world_from_object(vertex[None], pose)[0]
    return _ve_rows(vertex[None], n[None], np.array([n @ p]))[0]


def _ev(edge: int, pose: np.ndarray, along: float) -> np.ndarray:
    """An EV row: a hand point placed on object edge ``edge`` at parameter ``along``."""
    a, b = SQUARE[edge], SQUARE[(edge + 1) % 4]
    point_obj = a + along * (b - a)
    h = world_from_object(point_obj[None], pose)[0]
    m = polygon_edge_normals(SQUARE)[edge]
    return ev_rows(h[None], m[None], np.array([m @ a]))[0]


def _solve(rows: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    triple = np.stack(rows)[None]  # (1, 3, 3, 3)
    theta, t, res, ok, degenerate = triple_roots(triple)
    return theta[0], t[0], (ok & (res < 1e-9))[0] & ~degenerate[0]


def _has_pose(theta: np.ndarray, t: np.ndarray, ok: np.ndarray, pose: np.ndarray) -> bool:
    for th, tt, good in zip(theta, t, ok, strict=True):
        same_angle = abs(math.remainder(th - pose[2], 2 * math.pi)) < 1e-9
        if good and same_angle and np.linalg.norm(tt - pose[:2]) < 1e-9:
            return True
    return False


POSES = [np.array([0.01, 0.04, 0.3]), np.array([-0.02, 0.05, -2.0]), np.array([0.0, 0.03, 3.0])]


@pytest.mark.parametrize("pose", POSES)
def test_three_vertices_on_three_faces(pose: np.ndarray) -> None:
    rows = [_ve(SQUARE[0], pose, 0.2), _ve(SQUARE[1], pose, 2.0), _ve(SQUARE[2], pose, -2.5)]
    assert _has_pose(*_solve(rows), pose)


@pytest.mark.parametrize("pose", POSES)
def test_two_vertices_on_one_face_and_a_point_on_an_edge(pose: np.ndarray) -> None:
    # vertices 0 and 1 on one line (edge 0 flush on a face) plus a point on the side edge 1
    face_normal = pose[2] - math.pi / 2
    rows = [_ve(SQUARE[0], pose, face_normal), _ve(SQUARE[1], pose, face_normal), _ev(1, pose, 0.3)]
    assert _has_pose(*_solve(rows), pose)


def test_flush_edge_with_a_parallel_third_contact_is_not_determinate() -> None:
    # edge 0 flush on a face and a point on the opposite (parallel) edge: free to slide
    pose = POSES[0]
    face_normal = pose[2] - math.pi / 2
    rows = [_ve(SQUARE[0], pose, face_normal), _ve(SQUARE[1], pose, face_normal), _ev(2, pose, 0.3)]
    assert not np.any(_solve(rows)[2])


@pytest.mark.parametrize("pose", POSES)
def test_three_points_on_edges(pose: np.ndarray) -> None:
    rows = [_ev(0, pose, 0.2), _ev(1, pose, 0.7), _ev(3, pose, 0.5)]
    assert _has_pose(*_solve(rows), pose)


@pytest.mark.parametrize("pose", POSES)
def test_mixed_vertex_and_edge_contacts(pose: np.ndarray) -> None:
    rows = [_ve(SQUARE[2], pose, 1.0), _ev(0, pose, 0.4), _ev(1, pose, 0.9)]
    assert _has_pose(*_solve(rows), pose)


def test_parallel_faces_do_not_fix_the_pose() -> None:
    # three vertices on three parallel lines: translation along the lines is free
    pose = POSES[0]
    rows = [_ve(SQUARE[i], pose, 0.5) for i in range(3)]
    _theta, _t, ok = _solve(rows)
    assert not np.any(ok)


def test_wrong_triple_yields_no_exact_pose() -> None:
    pose = POSES[0]
    other = np.array([0.0, 0.0, 1.0])
    rows = [_ve(SQUARE[0], pose, 0.2), _ve(SQUARE[1], pose, 2.0), _ve(SQUARE[2], other, -2.5)]
    theta, t, ok = _solve(rows)
    assert not _has_pose(theta, t, ok, pose)


@pytest.mark.parametrize("slack", [0.0, 0.02, 0.3, 1.5])
def test_orientation_masks_are_the_arcs_they_describe(slack: float) -> None:
    # arc_mask's bins against the angle test it stands for: a bin centre within
    # pi/2 + slack + half a bin of phi = atan2(-(a x b), a . b); zero vectors allow every bin
    from graspose.core.solver.hypotheses import THETA_BINS, arc_mask

    rng = np.random.default_rng(7)
    ang = rng.uniform(-np.pi, np.pi, size=(2, 400))
    a = np.stack([np.cos(ang[0]), np.sin(ang[0])], axis=-1)
    b = np.stack([np.cos(ang[1]), np.sin(ang[1])], axis=-1)
    a[:5] = 0.0  # padding
    mask = arc_mask(a, b, slack)
    width = 2 * np.pi / THETA_BINS
    centres = (np.arange(THETA_BINS) + 0.5) * width
    phi = np.arctan2(
        -(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]
    )
    gap = np.abs(np.remainder(centres[None] - phi[:, None] + np.pi, 2 * np.pi) - np.pi)
    half = np.pi / 2 + slack + width / 2
    clear = np.abs(gap - half) > 1e-9  # a bin exactly on the arc's end may go either way
    assert np.array_equal(mask[5:][clear[5:]], (gap <= half)[5:][clear[5:]])
    assert mask[:5].all()
