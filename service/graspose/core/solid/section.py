"""Cross-sections of a resting part at the grasp plane (the paper's §3.7).

A part resting on stable face ``k`` and grasped in a plane at height ``h`` above the table is
the planar part its slice at ``z = h`` cuts, in the *section frame* (the face's rest frame
moved down by ``h``; :mod:`graspose.core.geometry.frames` maps a planar pose of the slice
back to the part's 6-DoF pose).

Slices are cached by (mesh hash, face, height, options): a cell sends the same part with
every request.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import InvalidInputError
from graspose.core.model import (
    MAX_OBJECT_VERTICES,
    FaceSection,
    ObjectModel,
    check_simple_ccw_polygon,
    section_id,
)
from graspose.core.solid.mesh import MeshPart, SectionOptions, StableFace, fit_turn

if TYPE_CHECKING:
    from shapely.geometry import MultiPolygon, Polygon

FloatArray = NDArray[np.float64]

#: A grasp plane closer than this share of the part's height to the table or the part's top
#: slices a face or an edge, not the part: it is refused.
_PLANE_MARGIN = 1e-6
#: Endpoints of the cut closer than this share of the part's size are one point.
_SNAP = 1e-9
#: Slices kept (mesh hash, face, height, options).
_CACHE_SIZE = 512


def face_height(part: MeshPart, face: StableFace, height: float | None) -> float:
    """The grasp plane's height on ``face``: ``height``, or half the part's height there."""
    return face.top / 2 if height is None else height


def check_height(part: MeshPart, face: StableFace, height: float, field_name: str) -> None:
    """Raise unless a plane at ``height`` (m above the table) cuts the part on ``face``."""
    margin = _PLANE_MARGIN * face.top
    if not math.isfinite(height) or not margin < height < face.top - margin:
        raise InvalidInputError(
            field_name,
            f"misses part {part.id!r} on stable face {face.index}: it stands "
            f"{face.top:.6g} m high there, so the grasp plane must lie strictly between 0 and "
            "that",
            height,
        )


def slice_outline(
    part: MeshPart,
    face: StableFace,
    height: float,
    options: SectionOptions | None = None,
    field_name: str = "grasp_height",
) -> FloatArray:
    """The planar part cut at ``height`` on ``face``: a simple counter-clockwise polygon.

    Parameters
    ----------
    part : MeshPart
    face : StableFace
    height : float
        Of the grasp plane above the table (m).
    options : SectionOptions, optional
        The part's own (``part.section``) when not given.
    field_name : str
        The field that gave the height, for errors.

    Returns
    -------
    ndarray, shape (V, 2)
        The outline in the section frame (m), without repeated or collinear vertices.

    Raises
    ------
    InvalidInputError
        When the plane misses the part, or the slice has several pieces or holes that the
        options do not resolve, or more than ``MAX_OBJECT_VERTICES`` vertices.
    """
    options = options or part.section
    check_height(part, face, height, field_name)
    key = (part.mesh_hash, face.rest_from_mesh, float(height), options)
    with _LOCK:
        found = _SLICES.get(key)
        if found is not None:
            _SLICES.move_to_end(key)
            return found.copy()
    outline = _cut(part, face, height, options, field_name)
    with _LOCK:
        _SLICES[key] = outline
        while len(_SLICES) > _CACHE_SIZE:
            _SLICES.popitem(last=False)
    return outline.copy()


_SLICES: OrderedDict[tuple[object, ...], FloatArray] = OrderedDict()
_LOCK = threading.Lock()


def _cut(
    part: MeshPart, face: StableFace, height: float, options: SectionOptions, field_name: str
) -> FloatArray:
    # trimesh and shapely load on the first slice (0.9 s of imports a planar cell never needs)
    import trimesh
    from shapely.geometry import MultiPolygon, Polygon
    from shapely.geometry.polygon import orient

    rest = trimesh.Trimesh(part.rest_vertices(face), part.triangles, process=False)
    segments = trimesh.intersections.mesh_plane(  # type: ignore[no-untyped-call]
        rest, plane_normal=[0.0, 0.0, 1.0], plane_origin=[0.0, 0.0, height]
    )
    where = f"part {part.id!r} on stable face {face.index} at height {height:.6g} m"
    region = _region(np.asarray(segments, dtype=float)[:, :, :2], part.size)
    if region.is_empty:
        raise InvalidInputError(field_name, f"cuts no area of {where}", height)
    if options.convex:
        hull = region.convex_hull
        assert isinstance(hull, Polygon)
        polygon = hull
    elif isinstance(region, MultiPolygon):
        raise InvalidInputError(
            field_name,
            f"cuts {where} in {len(region.geoms)} pieces: set section.convex to true to take "
            "their convex hull, or choose another height",
            height,
        )
    else:
        assert isinstance(region, Polygon)
        polygon = region
        if polygon.interiors:
            if options.loops != "outer":
                raise InvalidInputError(
                    field_name,
                    f"cuts {where} in a loop with {len(polygon.interiors)} hole(s): set "
                    "section.loops to 'outer' to take the outer loop, or section.convex to true",
                    height,
                )
            polygon = Polygon(polygon.exterior)
    outline = _clean(np.asarray(orient(polygon, 1.0).exterior.coords, dtype=float)[:-1], part.size)
    if len(outline) > MAX_OBJECT_VERTICES:
        raise InvalidInputError(
            field_name,
            f"cuts {where} in an outline of {len(outline)} vertices, more than "
            f"{MAX_OBJECT_VERTICES}: set section.convex to true or simplify the mesh",
            height,
        )
    check_simple_ccw_polygon(outline, field_name)
    return outline


def _region(segments: FloatArray, size: float) -> Polygon | MultiPolygon:
    """The area the cut's segments (S, 2, 2) enclose: loops joined, holes subtracted."""
    import shapely
    from shapely.geometry import Polygon

    snap = _SNAP * size
    pts = np.round(segments / snap) * snap
    lengths = np.linalg.norm(pts[:, 1] - pts[:, 0], axis=1)
    pts = pts[lengths > 0]
    if len(pts) == 0:
        return Polygon()
    lines = shapely.linestrings(pts)
    faces = shapely.get_parts(shapely.polygonize(shapely.get_parts(shapely.node(lines))))
    if len(faces) == 0:
        return Polygon()
    # polygonize returns every face of the arrangement, a ring around a hole with the hole
    # already cut and the hole's own disk beside it: the region is the even-odd combination
    # of the faces' outer loops (a loop inside another is a hole, one inside that an island)
    region: Polygon | MultiPolygon = Polygon()
    for piece in faces:
        region = region.symmetric_difference(Polygon(piece.exterior))
    return shapely.make_valid(region) if not region.is_valid else region


def _clean(outline: FloatArray, size: float) -> FloatArray:
    """Drop vertices that lie on the line through their neighbours (shape (V, 2)), to the
    cut's snap grid: a side's diagonal crossing the plane leaves a point on an edge that the
    grid puts up to ``_SNAP * size`` off it."""
    tol = 10 * _SNAP * size
    keep = np.ones(len(outline), dtype=bool)
    changed = True
    while changed and keep.sum() > 3:
        changed = False
        idx = np.flatnonzero(keep)
        for k, i in enumerate(idx):
            a, b = outline[idx[k - 1]], outline[idx[(k + 1) % len(idx)]]
            p = outline[i]
            cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
            if abs(cross) <= tol * float(np.hypot(*(b - a))):  # p within tol of line ab
                keep[i] = False
                changed = True
                break
    return outline[keep]


class Sections(NamedTuple):
    """A 3-D part's planar problems at one grasp height.

    Attributes
    ----------
    sections : tuple of ObjectModel
        One per stable face sliced, each with its :class:`~graspose.core.model.FaceSection`.
    refused : tuple of str
        Why each face whose slice the part's options refuse (pieces, holes, too many
        vertices) was left out: a pose on it was not searched.
    missed : tuple of str
        The faces the grasp plane passes above (or below): a hand grasping there cannot
        touch a part resting on them, so no pose on them is possible.
    """

    sections: tuple[ObjectModel, ...]
    refused: tuple[str, ...]
    missed: tuple[str, ...]


def sections_of(
    part: MeshPart, height: float | None = None, field_name: str = "grasp_height"
) -> Sections:
    """One planar part per stable face, each cut at ``height`` (or its own middle).

    Raises
    ------
    InvalidInputError
        When no face gives a slice: ``height`` misses the part on every face, or every
        slice is refused (the first face's reason).
    """
    out = []
    refused = []
    missed = []
    first_error: InvalidInputError | None = None
    for face in part.faces:
        try:
            check_height(part, face, face_height(part, face, height), field_name)
        except InvalidInputError as exc:
            first_error = first_error or exc
            missed.append(
                f"{part.id} stable face {face.index} left out: a grasp plane "
                f"{face_height(part, face, height):.6g} m above the table misses the part "
                f"resting there ({face.top:.6g} m high)"
            )
            continue
        try:
            out.append(face_section(part, face.index, height, field_name))
        except InvalidInputError as exc:
            first_error = first_error or exc
            refused.append(f"{part.id} stable face {face.index} not solved: {exc.message}")
    if first_error is not None and not out:
        raise first_error
    return Sections(tuple(out), tuple(refused), tuple(missed))


def face_section(
    part: MeshPart, face_index: int, height: float | None, field_name: str = "grasp_height"
) -> ObjectModel:
    """The planar part of one stable face (raises when its slice cannot be made).

    The same part, face, height and options give the very same object every time, so the
    solver's identity memos (object shapes, request states) serve a registered part's
    slices as they serve a polygon's.
    """
    face = part.faces[face_index]
    h = face_height(part, face, height)
    key = (part.id, part.mesh_hash, face, float(h), part.section)
    with _LOCK:
        found = _SECTIONS.get(key)
        if found is not None:
            _SECTIONS.move_to_end(key)
            return found
    made = _face_section(part, face, h, field_name)
    with _LOCK:
        _SECTIONS[key] = made
        while len(_SECTIONS) > _CACHE_SIZE:
            _SECTIONS.popitem(last=False)
    return made


_SECTIONS: OrderedDict[tuple[object, ...], ObjectModel] = OrderedDict()


def _face_section(part: MeshPart, face: StableFace, h: float, field_name: str) -> ObjectModel:
    outline = slice_outline(part, face, h, part.section, field_name)
    vertices = tuple((float(x), float(y)) for x, y in outline)
    return ObjectModel(
        id=section_id(part.id, face.index),
        vertices=vertices,
        section=FaceSection(
            part_id=part.id,
            mesh_hash=part.mesh_hash,
            face=face.index,
            probability=face.probability,
            height=h,
            rest_from_mesh=face.rest_from_mesh,
            images=distinct_images(part, face, outline),
        ),
    )


def distinct_images(part: MeshPart, face: StableFace, outline: FloatArray) -> tuple[int, ...]:
    """The symmetric images of a slice (shape (V, 2)) that place the part differently.

    A turn that maps the slice onto itself (vertex ``i`` onto ``i + k s``) places the part
    on the same points only when it maps the part, resting on ``face``, onto itself too.
    """
    shift = ObjectModel(part.id, tuple((float(x), float(y)) for x, y in outline)).symmetry_shift
    n = len(outline)
    from scipy.spatial import cKDTree

    rest = part.rest_vertices(face)
    tol = 1e-6 * part.size
    kept: list[tuple[int, FloatArray]] = [(0, rest)]
    for k, m in enumerate(range(shift, n, shift), start=1):
        rot, trans = fit_turn(outline, np.roll(outline, -m, axis=0))
        moved = rest.copy()
        moved[:, :2] = rest[:, :2] @ rot.T + trans
        tree = cKDTree(moved)
        if all(float(np.max(tree.query(other)[0])) > tol for _, other in kept):
            kept.append((k, moved))
    return tuple(k for k, _ in kept)
