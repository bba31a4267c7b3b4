"""3-D parts for the tests: the example meshes, an independent slicer, file writers, bad parts.

The slicer shares nothing with :mod:`graspose.core.solid.section`: it cuts each triangle by
the plane itself (numpy, each crossing edge interpolated from its lower-numbered end so that
the two triangles on an edge give the very same point), polygonizes the segments with
shapely (``unary_union`` nodes them) and takes the even-odd region of the loops (the
symmetric difference of their interiors), where the product counts nesting depths.

The writers put a mesh's own vertices and triangles in ASCII STL, OBJ and PLY with
``repr`` floats (no digits lost), without trimesh's exporters.
"""

from __future__ import annotations

import base64
import functools
import itertools
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import trimesh
from numpy.typing import NDArray
from shapely.geometry import MultiPolygon, Polygon
from shapely.ops import unary_union

from graspose.core.geometry.frames import palm_from_mesh
from graspose.core.model import FaceSection, Pose
from graspose.core.solid.mesh import MeshPart, make_part

FloatArray = NDArray[np.float64]

MESH_DIR = Path(__file__).resolve().parents[2] / "examples" / "meshes"
HAND_DIR = Path(__file__).resolve().parents[2] / "examples" / "hands"
EXAMPLES = ("l_bracket", "hex_prism", "wedge")


def example_bytes(name: str) -> bytes:
    """The committed binary STL of an example part."""
    return (MESH_DIR / f"{name}.stl").read_bytes()


@functools.cache
def example_part(name: str) -> MeshPart:
    """An example part, loaded once per process."""
    return make_part(name, example_bytes(name), "stl")


def hand_dict(name: str) -> dict[str, Any]:
    import json

    out: dict[str, Any] = json.loads((HAND_DIR / f"{name}.json").read_text())
    return out


def mesh_object(
    part_id: str, data: bytes, file_format: str = "stl", **extra: Any
) -> dict[str, Any]:
    """The wire form of a mesh object (``extra`` adds ``unit`` to the mesh, or top-level
    fields such as ``min_face_probability`` and ``section``)."""
    mesh: dict[str, Any] = {"format": file_format, "data": base64.b64encode(data).decode()}
    if "unit" in extra:
        mesh["unit"] = extra.pop("unit")
    return {"id": part_id, "mesh": mesh, **extra}


# ----------------------------------------------------------------------------- the slicer


def cut_segments(rest: FloatArray, triangles: NDArray[np.int64], height: float) -> FloatArray:
    """The segments (S, 2, 2) where the plane z = ``height`` cuts the triangles.

    A vertex on the plane counts as above it (the cut is the limit of those just below:
    the same polygon wherever no face of the part lies flat in the plane, which the
    callers check with :func:`flat_at`); a segment that shrinks to a point is dropped.
    """
    d = rest[:, 2] - height
    above = d >= 0
    out = []
    for tri in triangles:
        points = []
        for i, j in ((0, 1), (1, 2), (2, 0)):
            a, b = sorted((int(tri[i]), int(tri[j])))
            if above[a] != above[b]:
                t = d[a] / (d[a] - d[b])
                points.append(rest[a, :2] + t * (rest[b, :2] - rest[a, :2]))
        if points:
            assert len(points) == 2
            if not np.array_equal(points[0], points[1]):
                out.append(points)
    return np.asarray(out, dtype=float).reshape(-1, 2, 2)


def flat_at(rest: FloatArray, triangles: NDArray[np.int64], height: float) -> bool:
    """Whether some triangle lies in the plane z = ``height`` (within 1e-12 m)."""
    return bool(np.any(np.all(np.abs(rest[triangles, 2] - height) <= 1e-12, axis=1)))


def slice_region(
    rest: FloatArray, triangles: NDArray[np.int64], height: float
) -> Polygon | MultiPolygon:
    """The area the plane cuts from the part (rest frame, xy): pieces and holes kept."""
    segments = cut_segments(rest, triangles, height)
    lines = unary_union(shapely.linestrings(segments))
    loops = [g for g in shapely.get_parts(shapely.polygonize(shapely.get_parts(lines)))]
    region: Any = Polygon()
    for loop in loops:
        region = region.symmetric_difference(Polygon(loop.exterior))
    assert isinstance(region, (Polygon, MultiPolygon)), region.geom_type
    return region


def vertex_levels(rest: FloatArray) -> FloatArray:
    """The distinct heights of the vertices (rest frame), ascending."""
    z = np.sort(rest[:, 2])
    keep = np.concatenate(([True], np.diff(z) > 1e-9))
    return z[keep]


def slab_heights(rest: FloatArray, fractions: tuple[float, ...] = (0.5,)) -> list[float]:
    """Heights strictly inside each slab between consecutive vertex levels."""
    levels = vertex_levels(rest)
    return [float(lo + f * (hi - lo)) for lo, hi in itertools.pairwise(levels) for f in fractions]


def drop_collinear(points: FloatArray, tol: float) -> FloatArray:
    """A closed ring's vertices (V, 2) without those within ``tol`` (m) of the line through
    their neighbours, nor repeats."""
    pts = [p for p in np.asarray(points, dtype=float)]
    changed = True
    while changed and len(pts) > 3:
        changed = False
        for i in range(len(pts)):
            a, p, b = pts[i - 1], pts[i], pts[(i + 1) % len(pts)]
            ab = b - a
            length = float(np.hypot(*ab))
            off = (
                float(np.hypot(*(p - a)))
                if length == 0
                else abs(float(ab[0] * (p - a)[1] - ab[1] * (p - a)[0])) / length
            )
            if off <= tol:
                del pts[i]
                changed = True
                break
    return np.asarray(pts, dtype=float)


def ring(polygon: Polygon) -> FloatArray:
    """A polygon's exterior vertices without the closing repeat, shape (V, 2)."""
    return np.asarray(polygon.exterior.coords, dtype=float)[:-1]


def point_set_distance(a: FloatArray, b: FloatArray) -> float:
    """The Hausdorff distance between two finite point sets (any dimension)."""
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    return float(max(d.min(axis=0).max(), d.min(axis=1).max()))


# ----------------------------------------------------------------------------- placements


def placed_vertices(part: MeshPart, pose: Pose, section: FaceSection) -> FloatArray:
    """All the part's mesh vertices in the palm frame for a planar pose on ``section``."""
    m = palm_from_mesh(pose, section)
    out: FloatArray = part.vertices @ m[:3, :3].T + m[:3, 3]
    return out


# ----------------------------------------------------------------------------- writers


def _f(x: float) -> str:
    return repr(float(x))


def ascii_stl(vertices: FloatArray, triangles: NDArray[np.int64]) -> bytes:
    lines = ["solid part"]
    for tri in triangles:
        a, b, c = vertices[tri]
        n = np.cross(b - a, c - a)
        n = n / max(float(np.linalg.norm(n)), 1e-300)
        lines.append("  facet normal " + " ".join(_f(x) for x in n))
        lines.append("    outer loop")
        lines.extend("      vertex " + " ".join(_f(x) for x in p) for p in (a, b, c))
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append("endsolid part")
    return ("\n".join(lines) + "\n").encode()


def obj_text(vertices: FloatArray, triangles: NDArray[np.int64]) -> bytes:
    lines = ["# part"]
    lines.extend("v " + " ".join(_f(x) for x in p) for p in vertices)
    lines.extend("f " + " ".join(str(int(i) + 1) for i in tri) for tri in triangles)
    return ("\n".join(lines) + "\n").encode()


def ply_ascii(vertices: FloatArray, triangles: NDArray[np.int64]) -> bytes:
    head = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(vertices)}",
        "property double x",
        "property double y",
        "property double z",
        f"element face {len(triangles)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    body = [" ".join(_f(x) for x in p) for p in vertices]
    body += ["3 " + " ".join(str(int(i)) for i in tri) for tri in triangles]
    return ("\n".join(head + body) + "\n").encode()


def binary_stl(mesh: trimesh.Trimesh) -> bytes:
    out = mesh.export(file_type="stl")
    assert isinstance(out, bytes)
    return out


# ----------------------------------------------------------------------------- test parts


def box_with_hole() -> trimesh.Trimesh:
    """A 40 x 30 x 20 mm box with a 12 mm bore along z: its slices across the bore have a
    hole."""
    box = trimesh.creation.box((0.040, 0.030, 0.020))
    bore = trimesh.creation.cylinder(radius=0.006, height=0.030, sections=16)
    out = box.difference(bore)
    assert isinstance(out, trimesh.Trimesh) and out.is_watertight
    return out


def u_shape() -> trimesh.Trimesh:
    """A 40 x 20 x 30 mm block with a 20 mm wide, 20 mm deep slot from the top: above the
    slot's floor it is cut in two pieces."""
    block = trimesh.creation.box((0.040, 0.020, 0.030))
    slot = trimesh.creation.box((0.020, 0.030, 0.020))
    slot.apply_translation((0.0, 0.0, 0.015))
    out = block.difference(slot)
    assert isinstance(out, trimesh.Trimesh) and out.is_watertight
    return out


def open_box() -> trimesh.Trimesh:
    """A box with one triangle removed: not watertight."""
    box = trimesh.creation.box((0.020, 0.030, 0.040))
    return trimesh.Trimesh(box.vertices, box.faces[1:], process=False)


def flat_sheet() -> trimesh.Trimesh:
    """One triangle twice, facing both ways: every edge joins two triangles, no volume."""
    v = [[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.02, 0.0]]
    return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 1]], process=False)
