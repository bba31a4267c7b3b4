"""Candidates of a 3-D part's slices as candidates of the part: id, stable face, 6-DoF pose.

The solver treats each stable face's slice as a planar part.  Two things change on the way
back to the part:

- The answer names the part (``object_id``), the face and its prior probability, and adds
  the full pose (:func:`~graspose.core.geometry.frames.pose3d_of`): :func:`expand_images`
  after the ranking, then the advice over the part's own candidates, then
  :func:`name_parts`.
- A slice can be more symmetric than the part: a wedge resting on its back is cut in a
  rectangle, which a half turn maps onto itself, but the wedge is not.  The planar solver
  answers one pose per set of points the slice covers; here each such pose becomes one
  candidate per distinct 3-D placement among its symmetric images, sharing its probability
  (a uniform prior over poses gives each image the same mass).  Images that put the whole
  part on the same points (a hexagonal prism on its end or its side) stay one candidate:
  which ones do is found once per slice (:attr:`~graspose.core.model.FaceSection.images`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry.frames import pose3d_of
from graspose.core.model import (
    Candidate,
    Contact,
    FaceSection,
    FamilyBranch,
    ObjectModel,
    Pose,
    PoseFamily,
    SolveResult,
    section_id,
)
from graspose.core.solver.likelihood import symmetric_images

FloatArray = NDArray[np.float64]


def expand_images(
    result: SolveResult, objects: Sequence[ObjectModel], hand_scale: float, limit: int
) -> None:
    """Give ``result``'s slice candidates their face and 6-DoF pose, one per distinct 3-D
    placement among their symmetric images (in place; best first, at most ``limit``).

    The candidates keep their slices' ids, so what comes next (the advice) finds their
    planar parts; :func:`name_parts` then names the parts.

    Parameters
    ----------
    result : SolveResult
        Ranked, best first.
    objects : sequence of ObjectModel
        The request's planar parts (a slice carries its ``section``).
    hand_scale : float
        The hand's size (m): the unit of a family direction's theta component.
    limit : int
        ``options.max_candidates``.
    """
    by_id = {o.id: o for o in objects}
    if not any(by_id[c.object_id].section is not None for c in result.candidates):
        return
    out: list[Candidate] = []
    for c in result.candidates:
        obj = by_id[c.object_id]
        out.extend([c] if obj.section is None else _images_on_face(c, obj, obj.section, hand_scale))
    result.candidates = sorted(out, key=lambda k: -k.score)[:limit]


def name_parts(result: SolveResult, objects: Sequence[ObjectModel]) -> None:
    """A slice's candidates as its part's (in place): the last step of an answer, since a
    slice's id (``part:faceK``) names nothing the caller sent."""
    by_id = {o.id: o for o in objects}
    result.candidates = [
        c
        if (section := by_id[c.object_id].section) is None
        else replace(c, object_id=section.part_id)
        for c in result.candidates
    ]


def _images_on_face(
    c: Candidate, obj: ObjectModel, section: FaceSection, hand_scale: float
) -> list[Candidate]:
    verts = np.asarray(obj.vertices, dtype=float)
    base = c.pose.as_array()
    images = symmetric_images(obj, base)
    # the slice's images that place the whole part differently (found with the slice:
    # FaceSection.images); each stands for an equal share of the candidate's mass
    kept = [m for m in section.images if m < len(images)]
    share = c.score / len(kept)
    n = len(verts)
    shift = n // len(images)
    out = []
    for m in kept:
        contacts = c.contacts
        if m == 0:
            pose, cov, family = c.pose, c.covariance, c.family
        else:
            pose = _pose(images[m])
            cov, family = _moved(c, obj, m * shift, hand_scale)
            contacts = tuple(_renamed(k, m * shift, n) for k in c.contacts)
        out.append(
            replace(
                c,
                pose=pose,
                contacts=contacts,
                score=round(share, 6),
                covariance=cov,
                family=family,
                face=section.face,
                face_probability=section.probability,
                pose3d=pose3d_of(pose, section),
            )
        )
    return out


def _renamed(contact: Contact, shift: int, n: int) -> Contact:
    """A contact as the image ``shift`` vertices on sees it: where the candidate put vertex
    ``i`` (edge ``e``), the image puts vertex ``i + shift`` (edge ``e + shift``)."""
    vertex = None if contact.vertex is None else (contact.vertex + shift) % n
    edge = None if contact.edge is None else (contact.edge + shift) % n
    return replace(contact, vertex=vertex, edge=edge)


def _pose(p: FloatArray) -> Pose:
    theta = (float(p[2]) + math.pi) % (2 * math.pi) - math.pi
    return Pose(float(p[0]), float(p[1]), theta)


def _image(obj: ObjectModel, pose: Pose, shift: int) -> Pose:
    """The pose that puts vertex ``i + shift`` where ``pose`` puts vertex ``i``."""
    images = symmetric_images(obj, pose.as_array())
    step = len(obj.vertices) // len(images)
    return _pose(images[shift // step])


def _moved(
    c: Candidate, obj: ObjectModel, shift: int, hand_scale: float
) -> tuple[tuple[tuple[float, float, float], ...] | None, PoseFamily | None]:
    """The candidate's covariance and family carried to its image ``shift`` vertices on."""
    base = c.pose.as_array()
    image = _image(obj, c.pose, shift).as_array()
    # image = pose o S^-1: its translation turns with theta about the pose's origin
    c0, s0 = math.cos(base[2]), math.sin(base[2])
    local = np.array([[c0, s0], [-s0, c0]]) @ (image[:2] - base[:2])  # R(theta)^T (t' - t)
    jac = np.eye(3)
    jac[0, 2], jac[1, 2] = -s0 * local[0] - c0 * local[1], c0 * local[0] - s0 * local[1]
    cov = None
    if c.covariance is not None:
        moved = jac @ np.asarray(c.covariance, dtype=float) @ jac.T
        cov = tuple((float(r[0]), float(r[1]), float(r[2])) for r in moved)
    family = None
    if c.family is not None:
        branches = []
        for b in c.family.branches:
            d = np.array(b.direction, dtype=float)
            d[2] /= hand_scale
            d = jac @ d
            d[2] *= hand_scale
            d /= max(float(np.linalg.norm(d)), 1e-300)
            end = _image(obj, b.end, shift)
            direction = (float(d[0]), float(d[1]), float(d[2]))
            branches.append(FamilyBranch(direction, b.length, end))
        samples = tuple(_image(obj, p, shift) for p in c.family.samples)
        family = PoseFamily(tuple(branches), samples)
    return cov, family


def planar_part_of(c: Candidate, objects: Sequence[ObjectModel]) -> ObjectModel | None:
    """The planar part a candidate was solved on: its object, or for a 3-D part's candidate
    the slice of its face (None when ``objects`` has neither)."""
    wanted = c.object_id if c.face is None else section_id(c.object_id, c.face)
    return next((o for o in objects if o.id == wanted), None)
