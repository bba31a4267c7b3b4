"""Polyhedral parts from mesh files: loading, the checks a part must pass, its stable faces.

A part resting on a table lies on one of its *stable faces* (the paper's §1, §3.7): the
faces of its convex hull whose support polygon holds the centre of mass, each with the
probability that a part dropped at random comes to rest on it.  ``trimesh`` reads the file
(STL, OBJ, PLY) and finds the stable poses (:func:`trimesh.poses.compute_stable_poses`);
this module checks the mesh, merges the stable poses that a symmetry of the part makes one
resting state (a hexagonal prism's six sides), and keeps those above a probability the
caller sets.

Frames: ``rest_from_mesh`` (4 x 4) takes a mesh point to the *rest frame* of a face, z up
from the table (z = 0), its xy axes those of the planar problem (``docs/conventions.md``).
"""

from __future__ import annotations

import hashlib
import io
import math
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import InvalidInputError
from graspose.core.model import MIN_DIMENSION

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

MeshFormat = Literal["stl", "obj", "ply"]
MESH_FORMATS: tuple[MeshFormat, ...] = get_args(MeshFormat)
#: The units a mesh file may be written in, and their length in metres.
MESH_UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
#: Largest mesh file accepted (bytes) and most triangles: the stable-pose analysis and the
#: slices grow with the triangle count, and a part a hand grasps needs no more.
MAX_MESH_BYTES = 4 << 20
MAX_MESH_TRIANGLES = 20_000
#: Largest part (m, its bounding box's longest side).
MAX_PART_SIZE = 10.0
#: Stable faces below this probability are dropped unless the caller sets another threshold.
DEFAULT_MIN_FACE_PROBABILITY = 0.01
#: Two vertices closer than this share of the part's size are one point (symmetry test: a
#: file's rounding, 8 digits in OBJ, moves them by ~1e-8 of the size).
_SAME_POINT = 1e-4


@dataclass(frozen=True)
class StableFace:
    """One resting state of a part on the table.

    Attributes
    ----------
    index : int
        The face's place in the part's list (most probable first).
    probability : float
        The probability that the part comes to rest so (trimesh's estimate, summed over the
        resting poses a symmetry of the part makes this one).
    rest_from_mesh : tuple of 4 tuples of 4 floats
        Takes a mesh point (metres) to the rest frame: z up from the table at z = 0.
    top : float
        How high the part stands on this face (m): a grasp plane must lie in (0, top).
    equivalent : int
        How many of trimesh's stable poses this face stands for (1 without symmetry).
    """

    index: int
    probability: float
    rest_from_mesh: tuple[tuple[float, ...], ...]
    top: float
    equivalent: int = 1

    @property
    def matrix(self) -> FloatArray:
        """``rest_from_mesh`` as an array, shape (4, 4)."""
        return np.asarray(self.rest_from_mesh, dtype=float)


LoopRule = Literal["refuse", "outer"]
LOOP_RULES: tuple[LoopRule, ...] = get_args(LoopRule)


@dataclass(frozen=True)
class SectionOptions:
    """How a slice becomes the planar part.

    Attributes
    ----------
    loops : str
        ``refuse`` (the default) refuses a slice with holes; ``outer`` takes its outer loop.
    convex : bool
        Take the convex hull of the slice instead (its pieces and holes included).
    """

    loops: LoopRule = "refuse"
    convex: bool = False


@dataclass(frozen=True, eq=False)
class MeshPart:
    """A polyhedral part: its file, its triangles in metres and its stable faces.

    Attributes
    ----------
    id : str
    file_format : str
        ``stl``, ``obj`` or ``ply``.
    unit : str
        The unit the file is written in (a key of :data:`MESH_UNITS`).
    data : bytes
        The file as given.
    mesh_hash : str
        SHA-256 of ``data`` (hex): the part's identity in memory keys and slice caches.
    vertices : ndarray, shape (N, 3)
        Metres, in the mesh's own frame.
    triangles : ndarray, shape (M, 3)
        Vertex indices, outward normals.
    faces : tuple of StableFace
        The stable faces kept, most probable first.
    min_face_probability : float
        The threshold the faces were kept by.
    section : SectionOptions
    """

    id: str
    file_format: MeshFormat
    unit: str
    data: bytes
    mesh_hash: str
    vertices: FloatArray
    triangles: IntArray
    faces: tuple[StableFace, ...]
    min_face_probability: float = DEFAULT_MIN_FACE_PROBABILITY
    section: SectionOptions = SectionOptions()

    @property
    def size(self) -> float:
        """The longest side of the mesh's bounding box (m)."""
        return float(np.max(np.ptp(self.vertices, axis=0)))

    def rest_vertices(self, face: StableFace) -> FloatArray:
        """The vertices in ``face``'s rest frame, shape (N, 3)."""
        m = face.matrix
        return self.vertices @ m[:3, :3].T + m[:3, 3]


def mesh_hash(data: bytes) -> str:
    """The content hash of a mesh file (SHA-256, hex)."""
    return hashlib.sha256(data).hexdigest()


def load_mesh(
    data: bytes, file_format: str, unit: str, field_name: str = "mesh"
) -> tuple[FloatArray, IntArray]:
    """Read and check a mesh file.

    Parameters
    ----------
    data : bytes
        The file's contents.
    file_format : str
        ``stl`` (binary or ASCII), ``obj`` or ``ply``.
    unit : str
        What one unit of the file's coordinates is (``m``, ``cm``, ``mm``, ``in``).
    field_name : str
        Where the mesh sits in the request, for error messages (``mesh`` ->
        ``mesh.data``, ``mesh.format``...).

    Returns
    -------
    vertices : ndarray, shape (N, 3)
        Metres.
    triangles : ndarray, shape (M, 3)
        With outward normals (a mesh written inside out is turned).

    Raises
    ------
    InvalidInputError
        An unknown format or unit, a file over :data:`MAX_MESH_BYTES` or
        :data:`MAX_MESH_TRIANGLES`, one that does not parse, a mesh that is not watertight,
        has zero volume, or is larger than :data:`MAX_PART_SIZE` or smaller than
        :data:`~graspose.core.model.MIN_DIMENSION`.
    """
    if file_format not in MESH_FORMATS:
        said = ", ".join(MESH_FORMATS)
        raise InvalidInputError(f"{field_name}.format", f"must be one of {said}", file_format)
    if unit not in MESH_UNITS:
        said = ", ".join(MESH_UNITS)
        raise InvalidInputError(f"{field_name}.unit", f"must be one of {said}", unit)
    where = f"{field_name}.data"
    if len(data) > MAX_MESH_BYTES:
        raise InvalidInputError(where, f"is larger than {MAX_MESH_BYTES} bytes", len(data))
    if not data:
        raise InvalidInputError(where, "is empty")
    import trimesh  # loaded on the first mesh: its imports take most of a second

    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=file_format, force="mesh", process=True)
    except Exception as exc:  # trimesh raises whatever its parsers raise on a bad file
        reason = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise InvalidInputError(
            where, f"does not parse as a {file_format.upper()} mesh: {reason}"
        ) from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InvalidInputError(where, f"does not parse as a {file_format.upper()} mesh: no faces")
    if len(loaded.faces) > MAX_MESH_TRIANGLES:
        raise InvalidInputError(
            where, f"has more than {MAX_MESH_TRIANGLES} triangles", len(loaded.faces)
        )
    vertices = np.asarray(loaded.vertices, dtype=float) * MESH_UNITS[unit]
    if not np.all(np.isfinite(vertices)):
        raise InvalidInputError(where, "has vertices that are not finite numbers")
    mesh = trimesh.Trimesh(vertices, np.asarray(loaded.faces), process=True)
    size = float(np.max(np.ptp(mesh.vertices, axis=0)))
    if size > MAX_PART_SIZE:
        raise InvalidInputError(
            where, f"is {size:.3g} m across, more than {MAX_PART_SIZE:g} m (is the unit right?)"
        )
    if size < MIN_DIMENSION:
        raise InvalidInputError(where, f"is {size:.3g} m across: no physical part")
    if not mesh.is_watertight:
        raise InvalidInputError(
            where, "is not watertight (every edge must join exactly two triangles)"
        )
    volume = float(mesh.volume)
    if abs(volume) <= 1e-9 * size**3:
        raise InvalidInputError(where, "encloses zero volume", volume)
    if volume < 0:  # written inside out
        mesh.invert()
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)


def stable_faces(
    vertices: FloatArray,
    triangles: IntArray,
    min_probability: float = DEFAULT_MIN_FACE_PROBABILITY,
    field_name: str = "min_face_probability",
) -> tuple[StableFace, ...]:
    """The part's stable faces with their probabilities, most probable first.

    Resting poses that a symmetry of the part maps onto each other (the part occupies the
    same points, turned about the vertical and shifted) are one face, with their
    probabilities summed.  Faces below ``min_probability`` are dropped.

    Parameters
    ----------
    vertices : ndarray, shape (N, 3)
    triangles : ndarray, shape (M, 3)
    min_probability : float
        In [0, 1).

    Raises
    ------
    InvalidInputError
        When no face reaches ``min_probability`` (naming ``field_name``).
    """
    import trimesh

    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    transforms, probabilities = trimesh.poses.compute_stable_poses(mesh)
    size = float(np.max(np.ptp(vertices, axis=0)))
    classes: list[tuple[list[FloatArray], float]] = []
    for m, p in zip(transforms, probabilities, strict=True):
        m = np.asarray(m, dtype=float)
        rest = vertices @ m[:3, :3].T + m[:3, 3]
        for k, (members, q) in enumerate(classes):
            other = members[0]
            if _same_resting_state(rest, vertices @ other[:3, :3].T + other[:3, 3], size):
                classes[k] = ([*members, m], q + float(p))
                break
        else:
            classes.append(([m], float(p)))
    # trimesh's order of the resting poses must not decide the answer (among poses of equal
    # probability it varies with the versions of trimesh and its dependencies): each face is
    # its member that turns the part least, and faces of equal probability go in the order
    # of those transforms.
    merged = [(min(members, key=_turn_key), q, len(members)) for members, q in classes]
    merged.sort(key=lambda item: (-round(item[1], 9), _turn_key(item[0])))
    kept = [item for item in merged if item[1] >= min_probability]
    if not kept:
        best = merged[0][1] if merged else 0.0
        raise InvalidInputError(
            field_name, f"keeps no stable face: the most probable has probability {best:.3g}"
        )
    out = []
    for index, (m, p, n) in enumerate(kept):
        rest = vertices @ m[:3, :3].T + m[:3, 3]
        lift = np.eye(4)
        lift[2, 3] = -float(np.min(rest[:, 2]))  # the lowest point on the table exactly
        m = lift @ m
        top = float(np.max(rest[:, 2]) - np.min(rest[:, 2]))
        matrix = tuple(tuple(float(x) for x in row) for row in m)
        out.append(StableFace(index, round(p, 12), matrix, top, n))
    return tuple(out)


def _turn_key(m: FloatArray) -> tuple[float, ...]:
    """Orders resting poses: the least turn first (the largest trace), then by the rotation's
    entries (rounded, so that a file's rounding does not reorder ties)."""
    return (-round(float(np.trace(m[:3, :3])), 9), *(round(float(x), 9) for x in m[:3, :3].ravel()))


def _same_resting_state(a: FloatArray, b: FloatArray, size: float) -> bool:
    """Whether the point sets ``a`` and ``b`` (N, 3) differ by a turn about z and a shift.

    The candidate motions come from the two sets' footprints (convex hulls of the xy
    projections): each pairing of hull vertices gives one, tested on every point.
    """
    tol = _SAME_POINT * size
    if abs(float(np.ptp(a[:, 2]) - np.ptp(b[:, 2]))) > tol:
        return False
    from scipy.spatial import cKDTree

    hull_a, hull_b = _footprint(a), _footprint(b)
    if len(hull_a) != len(hull_b):
        return False
    tree = cKDTree(b)
    n = len(hull_a)
    for shift in range(n):
        src = np.roll(hull_a, -shift, axis=0)
        rot, trans = fit_turn(src, hull_b)
        if np.max(np.linalg.norm(src @ rot.T + trans - hull_b, axis=1)) > tol:
            continue
        moved = a.copy()
        moved[:, :2] = a[:, :2] @ rot.T + trans
        moved[:, 2] += float(np.min(b[:, 2]) - np.min(a[:, 2]))
        dist, _ = tree.query(moved)
        if float(np.max(dist)) <= tol:
            back, _ = cKDTree(moved).query(b)
            if float(np.max(back)) <= tol:
                return True
    return False


def _footprint(points: FloatArray) -> FloatArray:
    """The convex hull of the xy projection, counter-clockwise, shape (H, 2), without the
    corners that a file's rounding puts on its edges (turning by less than 1e-6 rad)."""
    from scipy.spatial import ConvexHull

    xy = points[:, :2]
    hull = np.asarray(xy[ConvexHull(xy).vertices], dtype=float)
    while len(hull) > 3:
        before, after = hull - np.roll(hull, 1, axis=0), np.roll(hull, -1, axis=0) - hull
        cross = before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0]
        lengths = np.linalg.norm(before, axis=1) * np.linalg.norm(after, axis=1)
        turn = cross / np.maximum(lengths, 1e-300)
        k = int(np.argmin(turn))
        if turn[k] >= 1e-6:
            break
        hull = np.delete(hull, k, axis=0)
    return hull


def fit_turn(src: FloatArray, dst: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The rotation (2 x 2, det +1) and shift best taking ``src`` onto ``dst`` (K, 2)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    h = (src - cs).T @ (dst - cd)
    angle = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    return rot, cd - rot @ cs


def make_part(
    part_id: str,
    data: bytes,
    file_format: str,
    unit: str = "m",
    min_face_probability: float = DEFAULT_MIN_FACE_PROBABILITY,
    section: SectionOptions | None = None,
    field_name: str = "mesh",
) -> MeshPart:
    """Load, check and analyse a mesh file into a :class:`MeshPart`.

    Raises
    ------
    InvalidInputError
        As :func:`load_mesh` and :func:`stable_faces` do.
    """
    if not 0.0 <= min_face_probability < 1.0:
        raise InvalidInputError("min_face_probability", "must lie in [0, 1)", min_face_probability)
    vertices, triangles = load_mesh(data, file_format, unit, field_name)
    faces = stable_faces(vertices, triangles, min_face_probability)
    fmt: MeshFormat = file_format  # type: ignore[assignment]  # checked by load_mesh
    return MeshPart(
        id=part_id,
        file_format=fmt,
        unit=unit,
        data=bytes(data),
        mesh_hash=mesh_hash(data),
        vertices=vertices,
        triangles=triangles,
        faces=faces,
        min_face_probability=min_face_probability,
        section=section or SectionOptions(),
    )
