"""3-D parts (issue 14): slices against an independent cut, stable faces, bad meshes, 6-DoF poses.

* Slices: every example part, every stable face, heights inside each slab between vertex
  levels, against :func:`support.meshes.slice_region` (the triangles cut in numpy,
  polygonized by shapely, even-odd): the same area to a 1e-9 m band, Hausdorff <= 1e-9 m,
  the same vertices to 1e-9 m once collinear points are dropped.  A part with a bore and a
  U-shaped part for holes and pieces; the three other file formats and the units.
* Stable faces: probabilities, order, the hex prism's symmetric faces merged, each face
  truly stable (its centre of mass over its support polygon), ``min_face_probability``.
* Bad meshes, at ``make_part`` and at the wire (``part_from_dict``, the request parsers):
  each an :class:`InvalidInputError` naming the field, never another exception.
* ``pose3d_of`` / ``palm_from_mesh``: the slice lands on the planar pose's polygon.
* The committed STL files are what ``examples/meshes/make_meshes.py`` writes.
"""

from __future__ import annotations

import base64
import importlib.util
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
import trimesh
from shapely.geometry import MultiPolygon, Point, Polygon

from graspose.core.errors import InvalidInputError
from graspose.core.geometry.frames import palm_from_mesh, pose3d_of
from graspose.core.model import Pose
from graspose.core.solid.mesh import (
    MAX_MESH_BYTES,
    MAX_MESH_TRIANGLES,
    MeshPart,
    SectionOptions,
    StableFace,
    make_part,
    stable_faces,
)
from graspose.core.solid.section import face_section, sections_of, slice_outline
from graspose.wire_json import parse_pose_request
from graspose.wire_json.meshes import part_from_dict
from graspose.wire_json.requests import parse_simulate_request
from support.meshes import (
    EXAMPLES,
    MESH_DIR,
    ascii_stl,
    binary_stl,
    box_with_hole,
    drop_collinear,
    example_bytes,
    example_part,
    flat_at,
    flat_sheet,
    hand_dict,
    mesh_object,
    obj_text,
    open_box,
    ply_ascii,
    point_set_distance,
    ring,
    slab_heights,
    slice_region,
    u_shape,
)

#: m: the issue's tolerance for a slice against the independent cut.
SLICE_TOL = 1e-9

FACES = [(name, k) for name in EXAMPLES for k in range(len(example_part(name).faces))]


def face_id(item: tuple[str, int]) -> str:
    return f"{item[0]}-face{item[1]}"


def assert_same_outline(outline: np.ndarray, expected: Polygon, where: str = "") -> None:
    """``outline`` (V, 2) is ``expected`` (a polygon without holes) to :data:`SLICE_TOL`."""
    got = Polygon(outline)
    assert got.is_valid and got.exterior.is_ccw, where
    assert len({tuple(p) for p in outline}) == len(outline), f"repeated vertex {where}"
    band = SLICE_TOL * expected.length
    assert got.symmetric_difference(expected).area <= band, where
    assert shapely.hausdorff_distance(got.exterior, expected.exterior) <= SLICE_TOL, where
    mine = drop_collinear(ring(expected), SLICE_TOL)
    theirs = drop_collinear(outline, SLICE_TOL)
    assert len(mine) == len(theirs), (where, mine, theirs)
    assert point_set_distance(mine, theirs) <= SLICE_TOL, where


def find_face(part: MeshPart, wanted: str) -> tuple[StableFace, float, Polygon | MultiPolygon]:
    """A face and height whose independent slice has a hole (``hole``) or pieces
    (``pieces``)."""
    for face in part.faces:
        rest = part.rest_vertices(face)
        for h in slab_heights(rest):
            region = slice_region(rest, part.triangles, h)
            if wanted == "hole" and isinstance(region, Polygon) and region.interiors:
                return face, h, region
            if wanted == "pieces" and isinstance(region, MultiPolygon):
                return face, h, region
    raise AssertionError(f"no face of {part.id} is cut with {wanted}")


# ----------------------------------------------------------------------------- slices


@pytest.mark.parametrize("item", FACES, ids=face_id)
def test_slices_match_an_independent_cut(item: tuple[str, int]) -> None:
    """Every slab of every face, at three heights in it, and the face's middle (the default
    grasp plane; the hex prism's on its side passes two corners): a single piece is the
    outline; a slice in pieces is refused naming grasp_height, and its convex hull is the
    hull."""
    name, k = item
    part = example_part(name)
    face = part.faces[k]
    rest = part.rest_vertices(face)
    heights = slab_heights(rest, (0.23, 0.5, 0.81))
    if not flat_at(rest, part.triangles, face.top / 2):
        heights.append(face.top / 2)
    assert heights and all(0 < h < face.top for h in heights)
    kinds = set()
    for h in heights:
        where = f"{name} face {k} at {h * 1e3:.4f} mm"
        region = slice_region(rest, part.triangles, h)
        if isinstance(region, Polygon):
            assert not region.interiors, where  # no example part has a bore
            assert_same_outline(slice_outline(part, face, h), region, where)
            kinds.add("one")
            continue
        kinds.add("pieces")
        with pytest.raises(InvalidInputError) as info:
            slice_outline(part, face, h)
        assert info.value.field == "grasp_height"
        assert f"{len(region.geoms)} pieces" in info.value.message
        hull = region.convex_hull
        assert isinstance(hull, Polygon)
        assert_same_outline(slice_outline(part, face, h, SectionOptions(convex=True)), hull, where)
    assert "one" in kinds, f"{name} face {k}: no slab is cut in one piece"


def test_the_example_faces_include_a_slice_in_two_pieces() -> None:
    """The L-bracket on its slanted hull face stands on both its ends: low planes cut it in
    two (the parametrized test above then checks the refusal and the hull)."""
    part = example_part("l_bracket")
    face, _, region = find_face(part, "pieces")
    assert len(region.geoms) == 2
    assert face.index in range(len(part.faces))


def test_the_face_section_is_the_slice_at_mid_height() -> None:
    for name in EXAMPLES:
        part = example_part(name)
        for face in part.faces:
            obj = face_section(part, face.index, None)
            section = obj.section
            assert section is not None
            assert obj.id == f"{name}:face{face.index}"
            assert section.part_id == name and section.face == face.index
            assert section.mesh_hash == part.mesh_hash
            assert section.probability == face.probability
            assert section.rest_from_mesh == face.rest_from_mesh
            assert section.height == pytest.approx(face.top / 2, abs=1e-15)
            expected = slice_outline(part, face, face.top / 2)
            np.testing.assert_array_equal(np.asarray(obj.vertices), expected)


def test_slice_outlines_have_no_collinear_vertices() -> None:
    """The wedge on its triangular side is cut in a triangle, not a 4-gon."""
    part = example_part("wedge")
    for face in part.faces:
        outline = slice_outline(part, face, face.top / 2)
        kept = drop_collinear(outline, SLICE_TOL)
        assert len(kept) == len(outline), (face.index, outline)


@pytest.fixture(scope="module")
def holed_part() -> MeshPart:
    return make_part("holed", binary_stl(box_with_hole()), "stl")


@pytest.fixture(scope="module")
def u_part() -> MeshPart:
    return make_part("u", binary_stl(u_shape()), "stl")


def test_a_slice_with_a_hole_is_refused_by_default(holed_part: MeshPart) -> None:
    face, h, region = find_face(holed_part, "hole")
    assert isinstance(region, Polygon) and len(region.interiors) == 1
    with pytest.raises(InvalidInputError) as info:
        slice_outline(holed_part, face, h)
    assert info.value.field == "grasp_height"
    assert "hole" in info.value.message and "section.loops" in info.value.message
    # a request's planar problems leave that face out, saying why
    skipped = sections_of(holed_part, h).refused
    assert any(f"stable face {face.index} not solved" in s for s in skipped), skipped


def test_a_slice_with_a_hole_gives_its_outer_loop_or_its_hull(holed_part: MeshPart) -> None:
    face, h, region = find_face(holed_part, "hole")
    assert isinstance(region, Polygon)
    outer = slice_outline(holed_part, face, h, SectionOptions(loops="outer"))
    assert_same_outline(outer, Polygon(region.exterior), "outer loop")
    hull = slice_outline(holed_part, face, h, SectionOptions(convex=True))
    expected = region.convex_hull
    assert isinstance(expected, Polygon)
    assert_same_outline(hull, expected, "hull")
    # the wire's section options reach the slice
    wire = part_from_dict(
        mesh_object("holed", holed_part.data, section={"loops": "outer"}), "objects[0]"
    )
    assert isinstance(wire, MeshPart) and wire.section == SectionOptions(loops="outer")
    got = face_section(wire, face.index, h).vertices
    assert_same_outline(np.asarray(got), Polygon(region.exterior), "wire outer loop")


def test_a_slice_in_two_pieces_is_refused_unless_convex(u_part: MeshPart) -> None:
    face, h, region = find_face(u_part, "pieces")
    assert isinstance(region, MultiPolygon) and len(region.geoms) == 2
    for options in (SectionOptions(), SectionOptions(loops="outer")):
        with pytest.raises(InvalidInputError) as info:
            slice_outline(u_part, face, h, options)
        assert info.value.field == "grasp_height"
        assert "2 pieces" in info.value.message and "section.convex" in info.value.message
    hull = region.convex_hull
    assert isinstance(hull, Polygon)
    assert_same_outline(slice_outline(u_part, face, h, SectionOptions(convex=True)), hull)
    # the field named is the one that gave the height
    with pytest.raises(InvalidInputError) as info:
        slice_outline(u_part, face, h, field_name="hand.grasp_height")
    assert info.value.field == "hand.grasp_height"


def test_the_u_shape_below_its_slot_is_one_piece(u_part: MeshPart) -> None:
    face, _, _ = find_face(u_part, "pieces")
    rest = u_part.rest_vertices(face)
    checked = 0
    for h in slab_heights(rest, (0.3, 0.7)):
        region = slice_region(rest, u_part.triangles, h)
        if isinstance(region, Polygon):
            assert_same_outline(slice_outline(u_part, face, h), region)
            checked += 1
    assert checked


@pytest.mark.parametrize("name", EXAMPLES)
def test_other_formats_give_the_binary_stls_slices(name: str) -> None:
    """ASCII STL, OBJ and PLY of the binary STL's own vertices and triangles: the same
    mesh, the same stable faces, the same slices."""
    binary = example_part(name)
    v, t = binary.vertices, binary.triangles
    for fmt, data in (("stl", ascii_stl(v, t)), ("obj", obj_text(v, t)), ("ply", ply_ascii(v, t))):
        part = make_part(name, data, fmt)
        np.testing.assert_allclose(part.vertices, v, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(part.triangles, t)
        assert len(part.faces) == len(binary.faces), fmt
        for a, b in zip(part.faces, binary.faces, strict=True):
            assert a.probability == pytest.approx(b.probability, abs=1e-12)
            np.testing.assert_allclose(a.matrix, b.matrix, rtol=0, atol=1e-12)
            for h in slab_heights(binary.rest_vertices(b)):
                try:
                    expected = slice_outline(binary, b, h)
                except InvalidInputError:
                    continue
                np.testing.assert_allclose(slice_outline(part, a, h), expected, atol=SLICE_TOL)


@pytest.mark.parametrize("name", EXAMPLES)
def test_a_reordered_file_gives_congruent_slices(name: str) -> None:
    """The vertices and triangles shuffled (and each triangle's corners rolled): trimesh may
    pick another transform for a face, but each face is one of the binary's, with its
    probability, height and (congruent) slice."""
    rng = np.random.default_rng(14)
    binary = example_part(name)
    perm = rng.permutation(len(binary.vertices))
    inverse = np.argsort(perm)
    tris = inverse[binary.triangles][rng.permutation(len(binary.triangles))]
    tris = np.array([np.roll(tri, int(rng.integers(3))) for tri in tris])
    data = obj_text(binary.vertices[perm], tris)
    part = make_part(name, data, "obj")
    assert len(part.faces) == len(binary.faces)
    for a in part.faces:
        outline = drop_collinear(slice_outline(part, a, a.top / 2), SLICE_TOL)
        assert any(
            b.probability == pytest.approx(a.probability, abs=1e-9)
            and b.top == pytest.approx(a.top, abs=1e-12)
            and congruent(outline, drop_collinear(slice_outline(binary, b, b.top / 2), SLICE_TOL))
            for b in binary.faces
        ), a.index


def congruent(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether a turn and a shift take polygon ``a`` (V, 2) onto ``b`` (vertex for vertex,
    up to where each starts)."""
    if len(a) != len(b):
        return False
    for shift in range(len(a)):
        src = np.roll(a, -shift, axis=0)
        cs, cd = src.mean(axis=0), b.mean(axis=0)
        h = (src - cs).T @ (b - cd)
        angle = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
        c, s = math.cos(angle), math.sin(angle)
        moved = (src - cs) @ np.array([[c, s], [-s, c]]) + cd
        if float(np.max(np.linalg.norm(moved - b, axis=1))) <= 10 * SLICE_TOL:
            return True
    return False


@pytest.mark.parametrize(("unit", "scale"), [("mm", 1e-3), ("cm", 1e-2), ("in", 0.0254)])
def test_a_unit_scales_the_file(unit: str, scale: float) -> None:
    binary = example_part("l_bracket")
    data = ascii_stl(binary.vertices / scale, binary.triangles)
    part = make_part("l_bracket", data, "stl", unit)
    assert part.unit == unit
    np.testing.assert_allclose(part.vertices, binary.vertices, rtol=0, atol=1e-15)
    assert [f.probability for f in part.faces] == pytest.approx(
        [f.probability for f in binary.faces], abs=1e-9
    )
    for a, b in zip(part.faces, binary.faces, strict=True):
        assert a.top == pytest.approx(b.top, abs=1e-12)
        np.testing.assert_allclose(
            slice_outline(part, a, a.top / 2), slice_outline(binary, b, b.top / 2), atol=SLICE_TOL
        )
    # the same file read as metres is a part 1/scale times larger, or refused as too large
    if 1 / scale * binary.size <= 10.0:
        big = make_part("big", data, "stl")
        assert big.size == pytest.approx(binary.size / scale, rel=1e-9)
    else:
        with pytest.raises(InvalidInputError) as info:
            make_part("big", data, "stl")
        assert info.value.field == "mesh.data" and "unit" in info.value.message


def test_a_plane_that_misses_the_part_is_refused() -> None:
    part = example_part("hex_prism")
    face = part.faces[0]
    for h in (0.0, -0.001, face.top, face.top + 1e-3, 1e-12, math.nan, math.inf):
        with pytest.raises(InvalidInputError) as info:
            slice_outline(part, face, h)
        assert info.value.field == "grasp_height"
        assert "misses part 'hex_prism' on stable face 0" in info.value.message


# ----------------------------------------------------------------------------- stable faces


def centre_of_mass(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Of the solid (signed tetrahedra from the origin), computed here."""
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    out: np.ndarray = (vol[:, None] * (a + b + c) / 4.0).sum(axis=0) / vol.sum()
    return out


@pytest.mark.parametrize("name", EXAMPLES)
def test_stable_faces_do_not_depend_on_trimesh_s_order(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # trimesh lists resting poses of equal probability in an order that changed between
    # dependency versions; each face's transform, and the faces' order, must not follow it
    part = example_part(name)
    reference = stable_faces(part.vertices, part.triangles, 0.0)
    compute = trimesh.poses.compute_stable_poses
    for order in ("reversed", "rolled"):

        def shuffled(mesh: trimesh.Trimesh, order: str = order) -> tuple[Any, Any]:
            transforms, probabilities = compute(mesh)
            index = np.arange(len(probabilities))
            index = index[::-1] if order == "reversed" else np.roll(index, 3)
            return transforms[index], probabilities[index]

        monkeypatch.setattr(trimesh.poses, "compute_stable_poses", shuffled)
        assert stable_faces(part.vertices, part.triangles, 0.0) == reference, order


@pytest.mark.parametrize("name", EXAMPLES)
def test_stable_faces_are_stable_and_sorted(name: str) -> None:
    part = example_part(name)
    probs = [f.probability for f in part.faces]
    assert all(0.0 < p <= 1.0 for p in probs)
    assert probs == sorted(probs, reverse=True)
    assert [f.index for f in part.faces] == list(range(len(part.faces)))
    everything = stable_faces(part.vertices, part.triangles, 0.0)
    assert sum(f.probability for f in everything) == pytest.approx(1.0, abs=1e-6)
    poses, _ = trimesh.poses.compute_stable_poses(
        trimesh.Trimesh(part.vertices, part.triangles, process=False)
    )
    assert sum(f.equivalent for f in everything) == len(poses)
    com = centre_of_mass(part.vertices, part.triangles)
    for face in part.faces:
        m = face.matrix
        rot = m[:3, :3]
        np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_array_equal(m[3], [0.0, 0.0, 0.0, 1.0])
        rest = part.rest_vertices(face)
        assert float(rest[:, 2].min()) == pytest.approx(0.0, abs=1e-15)
        assert face.top == pytest.approx(float(np.ptp(rest[:, 2])), abs=1e-15)
        # stable: the centre of mass stands over the polygon the part rests on
        ground = rest[rest[:, 2] <= 1e-9 * part.size, :2]
        assert len(ground) >= 3, (name, face.index)
        support = shapely.MultiPoint([tuple(p) for p in ground]).convex_hull
        c = rot @ com + m[:3, 3]
        assert support.contains(Point(c[:2])), (name, face.index)
        assert c[2] > 0


def test_the_hex_prism_merges_its_symmetric_faces() -> None:
    part = example_part("hex_prism")
    assert len(part.faces) == 2
    side, end = part.faces
    assert (side.equivalent, end.equivalent) == (6, 2)
    r, length = 0.018, 0.030
    assert side.top == pytest.approx(2 * r * math.cos(math.pi / 6), abs=1e-8)  # across flats
    assert end.top == pytest.approx(length, abs=1e-8)
    assert side.probability + end.probability == pytest.approx(1.0, abs=1e-6)
    # the wedge and the bracket have no symmetry that maps one resting state on another
    for name in ("l_bracket", "wedge"):
        assert all(f.equivalent == 1 for f in example_part(name).faces)


def test_min_face_probability_drops_faces() -> None:
    data = example_bytes("l_bracket")
    every = make_part("b", data, "stl", min_face_probability=0.0).faces
    assert min(f.probability for f in every) < 0.05
    kept = make_part("b", data, "stl", min_face_probability=0.05).faces
    assert kept and all(f.probability >= 0.05 for f in kept)
    assert [f.rest_from_mesh for f in kept] == [
        f.rest_from_mesh for f in every if f.probability >= 0.05
    ]
    wire = part_from_dict(mesh_object("b", data, min_face_probability=0.05), "objects[0]")
    assert isinstance(wire, MeshPart) and wire.faces == kept


def test_min_face_probability_that_keeps_no_face_is_refused() -> None:
    data = example_bytes("hex_prism")  # its best face has probability 0.676
    with pytest.raises(InvalidInputError) as info:
        make_part("h", data, "stl", min_face_probability=0.7)
    assert info.value.field == "min_face_probability"
    assert "keeps no stable face" in info.value.message
    for where in ("objects[0]", "object"):
        with pytest.raises(InvalidInputError) as info:
            part_from_dict(mesh_object("h", data, min_face_probability=0.7), where)
        assert info.value.field == f"{where}.min_face_probability"
        assert "keeps no stable face" in info.value.message
    for bad in (1.0, -0.1, 2, math.inf):
        with pytest.raises(InvalidInputError) as info:
            make_part("h", data, "stl", min_face_probability=bad)
        assert info.value.field == "min_face_probability"
    for bad_wire in (1.0, -0.1, "0.5", None):
        body = mesh_object("h", data, min_face_probability=bad_wire)
        if bad_wire is None:
            body["min_face_probability"] = [0.1]
        with pytest.raises(InvalidInputError) as info:
            part_from_dict(body, "objects[2]")
        assert info.value.field == "objects[2].min_face_probability"


# ----------------------------------------------------------------------------- bad meshes


def _ico_over_the_triangle_limit() -> bytes:
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=0.02)
    assert len(mesh.faces) > MAX_MESH_TRIANGLES
    data = binary_stl(mesh)
    assert len(data) < MAX_MESH_BYTES  # refused for its triangles, not its size
    return data


BAD_MESHES: dict[str, tuple[bytes, str, str, str]] = {
    # label: (data, format, unit, what the message says)
    "not watertight": (binary_stl(open_box()), "stl", "m", "not watertight"),
    "zero volume": (binary_stl(flat_sheet()), "stl", "m", "zero volume"),
    "zero volume obj": (obj_text(flat_sheet().vertices, flat_sheet().faces), "obj", "m", "zero"),
    "too many triangles": (_ico_over_the_triangle_limit(), "stl", "m", "more than 20000 triangles"),
    "too many bytes": (
        binary_stl(trimesh.creation.box((0.01, 0.01, 0.01))).ljust(MAX_MESH_BYTES + 1, b"\0"),
        "stl",
        "m",
        "larger than",
    ),
    "empty": (b"", "stl", "m", "empty"),
    "text as stl": (b"hello, world\n", "stl", "m", "does not parse"),
    "empty solid": (b"solid x\nendsolid x\n", "stl", "m", "does not parse"),
    "text as obj": (b"hello, world\n", "obj", "m", "does not parse"),
    "text as ply": (b"hello, world\n", "ply", "m", "does not parse"),
    "stl as ply": (example_bytes("wedge"), "ply", "m", "does not parse"),
    "stl as obj": (example_bytes("wedge"), "obj", "m", "does not parse"),
    "nan vertex": (
        ascii_stl(np.array([[math.nan, 0, 0], [0.01, 0, 0], [0, 0.01, 0]]), np.array([[0, 1, 2]])),
        "stl",
        "m",
        "does not parse",  # trimesh drops the non-finite triangle: no faces are left
    ),
    "larger than 10 m": (
        binary_stl(trimesh.creation.box((20.0, 1.0, 1.0))),
        "stl",
        "m",
        "is the unit right?",
    ),
    "smaller than a micron": (
        binary_stl(trimesh.creation.box((1e-7, 1e-7, 1e-7))),
        "stl",
        "m",
        "no physical part",
    ),
}


@pytest.mark.parametrize("label", list(BAD_MESHES))
def test_bad_meshes_are_refused_naming_the_data(label: str) -> None:
    data, fmt, unit, said = BAD_MESHES[label]
    with pytest.raises(InvalidInputError) as info:
        make_part("p", data, fmt, unit)
    assert info.value.field == "mesh.data"
    assert said in info.value.message
    for where in ("objects[0]", "object"):
        body = mesh_object("p", data, fmt, unit=unit)
        with pytest.raises(InvalidInputError) as info:
            part_from_dict(body, where)
        assert info.value.field == f"{where}.mesh.data", label
        assert said in info.value.message


def test_garbage_bytes_never_raise_anything_else() -> None:
    """Random bytes in every format, and valid files truncated or with bytes flipped: an
    InvalidInputError on mesh.data, or (a flip that leaves a valid part) a part."""
    rng = np.random.default_rng(1991)
    blobs = [rng.bytes(int(n)) for n in rng.integers(1, 4000, size=12)]
    good = [example_bytes(name) for name in EXAMPLES]
    blobs += [g[: int(rng.integers(1, len(g)))] for g in good]
    for g in good:
        flipped = bytearray(g)
        for i in rng.integers(84, len(g), size=8):
            flipped[int(i)] ^= 0xFF
        blobs.append(bytes(flipped))
    blobs += [
        b"\0" * 84 + b"\xff" * 50,
        b"ply\nformat ascii 1.0\nend_header\n",
        b"v 1 2 3\nf 1 2 4\n",
    ]
    for blob in blobs:
        for fmt in ("stl", "obj", "ply"):
            try:
                part = make_part("g", blob, fmt)
            except InvalidInputError as exc:
                assert exc.field == "mesh.data", exc
            else:
                assert part.faces


@pytest.mark.parametrize(
    ("change", "field", "said"),
    [
        ({"data": "not base64!"}, "objects[0].mesh.data", "base64"),
        ({"data": "QUJ"}, "objects[0].mesh.data", "base64"),
        ({"data": "QU JD"}, "objects[0].mesh.data", "base64"),
        ({"data": 12}, "objects[0].mesh.data", "base64"),
        ({"data": ""}, "objects[0].mesh.data", "empty"),
        ({"data": "A" * ((MAX_MESH_BYTES * 4) // 3 + 8)}, "objects[0].mesh.data", "larger"),
        ({"format": "step"}, "objects[0].mesh.format", "stl, obj, ply"),
        ({"format": 3}, "objects[0].mesh.format", "stl, obj or ply"),
        ({"unit": "furlong"}, "objects[0].mesh.unit", "m, cm, mm, in"),
        ({"unit": 1e-3}, "objects[0].mesh.unit", "string"),
    ],
)
def test_bad_mesh_fields_are_named(change: dict[str, Any], field: str, said: str) -> None:
    body = mesh_object("p", example_bytes("wedge"))
    body["mesh"].update(change)
    with pytest.raises(InvalidInputError) as info:
        part_from_dict(body, "objects[0]")
    assert info.value.field == field
    assert said in info.value.message


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"id": "p", "mesh": {"format": "stl"}}, "objects[0].mesh.data"),
        ({"id": "p", "mesh": {"data": "QUJD"}}, "objects[0].mesh.format"),
        ({"id": "p", "mesh": "QUJD"}, "objects[0].mesh"),
        ({"id": "bad id!", "mesh": {"format": "stl", "data": "QUJD"}}, "objects[0].id"),
        ({"id": "p", "section": {"loops": "inner"}}, "objects[0].section.loops"),
        ({"id": "p", "section": {"convex": "yes"}}, "objects[0].section.convex"),
        ({"id": "p", "mesh_hash": "0" * 64}, "objects[0].mesh_hash"),
        ({"id": "p", "section": "outer"}, "objects[0].section"),
    ],
)
def test_bad_mesh_objects_name_the_field(body: dict[str, Any], field: str) -> None:
    good = mesh_object("p", example_bytes("wedge"))
    full = {**good, **body}
    with pytest.raises(InvalidInputError) as info:
        part_from_dict(full, "objects[0]")
    assert info.value.field == field


def test_unknown_fields_of_a_mesh_object_are_named() -> None:
    body = mesh_object("p", example_bytes("wedge"))
    body["mesh"]["scale"] = 2
    with pytest.raises(InvalidInputError) as info:
        part_from_dict(body, "objects[0]")
    assert info.value.field == "objects[0].mesh.scale"
    body = mesh_object("p", example_bytes("wedge"), colour="red")
    with pytest.raises(InvalidInputError) as info:
        part_from_dict(body, "objects[0]")
    assert info.value.field == "objects[0].colour"


def _reading_body(hand: dict[str, Any], obj: dict[str, Any]) -> dict[str, Any]:
    fingers = hand["fingers"]
    return {
        "hand": hand,
        "objects": [obj],
        "joint_angles": [[lo for lo, _ in f["joint_limits"]] for f in fingers],
        "torque_flags": [[False] * len(f["links"]) for f in fingers],
    }


def test_requests_name_a_bad_mesh_and_a_height_that_misses() -> None:
    hand = hand_dict("thumb_finger")
    good = mesh_object("hex", example_bytes("hex_prism"))
    bad = mesh_object("open", binary_stl(open_box()))
    body = _reading_body(hand, good)
    body["objects"] = [good, bad]
    with pytest.raises(InvalidInputError) as info:
        parse_pose_request(body)
    assert info.value.field == "objects[1].mesh.data"
    pose = {"x": 0.0, "y": 0.04, "theta": 0.0}
    with pytest.raises(InvalidInputError) as info:
        parse_simulate_request({"hand": hand, "object": bad, "pose": pose})
    assert info.value.field == "object.mesh.data"
    # a grasp plane above the part (the hex prism stands 30 and 31.2 mm high): above it on
    # every face, refused; above it on one face, that face is left out (no pose there)
    partly = parse_pose_request({**_reading_body(hand, good), "grasp_height": 0.0305})
    assert [o.section.face for o in partly.objects if o.section] == [0]
    assert partly.missed_faces and "stable face 1 left out" in partly.missed_faces[0]
    for height in (0.0305, 0.5):
        body = {**_reading_body(hand, good), "grasp_height": height}
        if height > 0.0312:
            with pytest.raises(InvalidInputError) as info:
                parse_pose_request(body)
            assert info.value.field == "grasp_height"
            assert "misses part 'hex'" in info.value.message
        with pytest.raises(InvalidInputError) as info:
            parse_simulate_request(
                {"hand": hand, "object": good, "pose": pose, "face": 1, "grasp_height": height}
            )
        assert info.value.field == "grasp_height"
    for wrong in (0.0, -0.01, "high"):
        with pytest.raises(InvalidInputError) as info:
            parse_pose_request({**_reading_body(hand, good), "grasp_height": wrong})
        assert info.value.field == "grasp_height"
    # the hand's own grasp height is named when it is the one that misses
    tall = {**hand, "grasp_height": 0.5}
    with pytest.raises(InvalidInputError) as info:
        parse_pose_request(_reading_body(tall, good))
    assert info.value.field == "hand.grasp_height"
    # a height inside the part: accepted, one planar problem per face at that height
    req = parse_pose_request({**_reading_body(hand, good), "grasp_height": 0.01})
    assert [o.section.height for o in req.objects if o.section] == [0.01, 0.01]


def test_a_simulated_face_must_exist() -> None:
    hand = hand_dict("thumb_finger")
    obj = mesh_object("hex", example_bytes("hex_prism"))
    pose = {"x": 0.0, "y": 0.04, "theta": 0.0}
    for face in (2, -1, 1.0, True, "0"):
        with pytest.raises(InvalidInputError) as info:
            parse_simulate_request({"hand": hand, "object": obj, "pose": pose, "face": face})
        assert info.value.field == "face"
    square = {"id": "sq", "vertices": [[0, 0], [0.02, 0], [0.02, 0.02], [0, 0.02]]}
    with pytest.raises(InvalidInputError) as info:
        parse_simulate_request({"hand": hand, "object": square, "pose": pose, "face": 0})
    assert info.value.field == "face"
    req = parse_simulate_request({"hand": hand, "object": obj, "pose": pose, "face": 1})
    assert req.obj.section is not None and req.obj.section.face == 1


# ----------------------------------------------------------------------------- 6-DoF poses


def quaternion_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.mark.parametrize("name", EXAMPLES)
def test_pose3d_places_the_slice_on_the_planar_pose(name: str) -> None:
    rng = np.random.default_rng(3)
    part = example_part(name)
    for face in part.faces:
        for h in (face.top / 2, float(rng.uniform(0.1, 0.9)) * face.top):
            try:
                outline = slice_outline(part, face, h)
            except InvalidInputError:
                outline = slice_outline(part, face, h, SectionOptions(convex=True))
            section = face_section(part, face.index, h).section
            assert section is not None and section.height == h
            mesh_from_rest = np.linalg.inv(face.matrix)
            for _ in range(4):
                pose = Pose(
                    float(rng.uniform(-0.05, 0.05)),
                    float(rng.uniform(0.0, 0.08)),
                    float(rng.uniform(-math.pi, math.pi)),
                )
                m = palm_from_mesh(pose, section)
                p3 = pose3d_of(pose, section)
                q = np.asarray(p3.quaternion)
                assert float(np.linalg.norm(q)) == pytest.approx(1.0, abs=1e-12)
                assert q[3] >= 0.0
                np.testing.assert_allclose(quaternion_matrix(p3.quaternion), m[:3, :3], atol=1e-12)
                np.testing.assert_allclose(p3.position, m[:3, 3], atol=1e-15)
                # the slice's vertices, at z = h in the rest frame, land on the placed polygon
                rest = np.column_stack([outline, np.full(len(outline), h)])
                in_mesh = rest @ mesh_from_rest[:3, :3].T + mesh_from_rest[:3, 3]
                got = in_mesh @ m[:3, :3].T + m[:3, 3]
                c, s = math.cos(pose.theta), math.sin(pose.theta)
                want = outline @ np.array([[c, s], [-s, c]]) + (pose.x, pose.y)
                np.testing.assert_allclose(got[:, :2], want, atol=1e-12)
                np.testing.assert_allclose(got[:, 2], 0.0, atol=1e-12)
                # the table (rest z = 0) is the plane z = -h, below the grasp plane
                table = np.column_stack([rng.uniform(-0.05, 0.05, (5, 2)), np.zeros(5)])
                on = (table @ mesh_from_rest[:3, :3].T + mesh_from_rest[:3, 3]) @ m[:3, :3].T
                np.testing.assert_allclose(on[:, 2] + m[2, 3], -h, atol=1e-12)
                # and the whole part lies between the table and its top
                z = (part.vertices @ m[:3, :3].T + m[:3, 3])[:, 2]
                assert z.min() == pytest.approx(-h, abs=1e-12)
                assert z.max() == pytest.approx(face.top - h, abs=1e-12)


# ----------------------------------------------------------------------------- the files


def test_the_committed_stl_files_are_what_make_meshes_writes(tmp_path: Path) -> None:
    pytest.importorskip("manifold3d")
    spec = importlib.util.spec_from_file_location("make_meshes", MESH_DIR / "make_meshes.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(tmp_path)
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == sorted(f"{name}.stl" for name in EXAMPLES)
    for name in EXAMPLES:
        assert (tmp_path / f"{name}.stl").read_bytes() == example_bytes(name), name


def test_a_mesh_objects_wire_form_round_trips() -> None:
    from graspose.wire_json.meshes import mesh_part_to_dict

    for name in EXAMPLES:
        part = example_part(name)
        wire = mesh_part_to_dict(part)
        assert base64.b64decode(wire["mesh"]["data"]) == example_bytes(name)
        again = part_from_dict(wire, "objects[0]")
        assert isinstance(again, MeshPart)
        assert again.mesh_hash == part.mesh_hash and again.faces == part.faces
