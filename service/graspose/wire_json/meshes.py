"""3-D parts (mesh objects) in the JSON contract, both ways.

A mesh object is ``{"id", "mesh": {"format", "data", "unit"}, "min_face_probability",
"section": {"loops", "convex"}}``; ``data`` is the file's bytes in base64.  The registry
keeps this form (and the mesh hash); ``GET /v1/objects/{id}`` adds the stable faces.
"""

from __future__ import annotations

import base64
import binascii
from collections.abc import Mapping
from typing import Any

from graspose.core.errors import InvalidInputError
from graspose.core.model import ObjectModel, check_finite, check_resource_id
from graspose.core.solid.mesh import (
    DEFAULT_MIN_FACE_PROBABILITY,
    LOOP_RULES,
    MAX_MESH_BYTES,
    MeshPart,
    SectionOptions,
    make_part,
)
from graspose.core.solid.section import face_height, slice_outline
from graspose.wire_json.fields import check_fields, required
from graspose.wire_json.models import object_from_dict

#: The fields of a mesh object, of its ``mesh`` and of its ``section``.
MESH_OBJECT_FIELDS = ("id", "mesh", "mesh_hash", "min_face_probability", "section")
MESH_FIELDS = ("format", "data", "unit")
SECTION_FIELDS = ("loops", "convex")

Part = ObjectModel | MeshPart


def part_from_dict(data: Any, field_name: str = "objects[0]") -> Part:
    """An object model: a polygon (``vertices``) or a 3-D part (``mesh``)."""
    if isinstance(data, Mapping) and "mesh" in data:
        return mesh_part_from_dict(data, field_name)
    return object_from_dict(data, field_name)


def mesh_part_from_dict(data: Mapping[str, Any], field_name: str = "object") -> MeshPart:
    """Build and check a :class:`MeshPart` from its wire form (the mesh is loaded here).

    ``mesh_hash``, when given, must be the hash of the data (the registry's stored form
    carries it).
    """
    data = check_fields(data, MESH_OBJECT_FIELDS, field_name)
    part_id = data.get("id", "object")
    check_resource_id(part_id, f"{field_name}.id")
    mesh = check_fields(required(data, "mesh", field_name), MESH_FIELDS, f"{field_name}.mesh")
    where = f"{field_name}.mesh"
    file_format = required(mesh, "format", where)
    if not isinstance(file_format, str):
        raise InvalidInputError(f"{where}.format", "must be a string: stl, obj or ply", file_format)
    unit = mesh.get("unit", "m")
    if not isinstance(unit, str):
        raise InvalidInputError(f"{where}.unit", "must be a string", unit)
    raw = required(mesh, "data", where)
    if not isinstance(raw, str):
        raise InvalidInputError(f"{where}.data", "must be the file in base64 (a string)", raw)
    if len(raw) > (MAX_MESH_BYTES * 4) // 3 + 4:
        raise InvalidInputError(
            f"{where}.data", f"is larger than {MAX_MESH_BYTES} bytes (decoded)", len(raw)
        )
    try:
        blob = base64.b64decode(raw, validate=True)
    except (binascii.Error, ValueError):
        raise InvalidInputError(f"{where}.data", "is not valid base64") from None
    threshold = check_finite(
        data.get("min_face_probability", DEFAULT_MIN_FACE_PROBABILITY),
        f"{field_name}.min_face_probability",
    )
    if not 0.0 <= threshold < 1.0:
        raise InvalidInputError(
            f"{field_name}.min_face_probability", "must lie in [0, 1)", threshold
        )
    section = section_options_from_dict(data.get("section"), f"{field_name}.section")
    try:
        part = make_part(part_id, blob, file_format.lower(), unit, threshold, section, where)
    except InvalidInputError as exc:
        if exc.field == "min_face_probability":
            raise InvalidInputError(
                f"{field_name}.min_face_probability", exc.message, exc.value
            ) from None
        raise
    given = data.get("mesh_hash")
    if given is not None and given != part.mesh_hash:
        raise InvalidInputError(f"{field_name}.mesh_hash", "is not the SHA-256 of mesh.data", given)
    return part


def section_options_from_dict(data: Any, field_name: str = "section") -> SectionOptions:
    if data is None:
        return SectionOptions()
    data = check_fields(data, SECTION_FIELDS, field_name)
    loops = data.get("loops", "refuse")
    if loops not in LOOP_RULES:
        raise InvalidInputError(f"{field_name}.loops", "must be refuse or outer", loops)
    convex = data.get("convex", False)
    if not isinstance(convex, bool):
        raise InvalidInputError(f"{field_name}.convex", "must be true or false", convex)
    return SectionOptions(loops=loops, convex=convex)


def mesh_part_to_dict(part: MeshPart) -> dict[str, Any]:
    """The wire (and stored) form: what :func:`mesh_part_from_dict` reads."""
    return {
        "id": part.id,
        "mesh": {
            "format": part.file_format,
            "data": base64.b64encode(part.data).decode("ascii"),
            "unit": part.unit,
        },
        "mesh_hash": part.mesh_hash,
        "min_face_probability": part.min_face_probability,
        "section": {"loops": part.section.loops, "convex": part.section.convex},
    }


def stable_faces_to_dict(part: MeshPart) -> list[dict[str, Any]]:
    """Each stable face: index, probability, height, transform and its mid-height slice."""
    out = []
    for face in part.faces:
        h = face_height(part, face, None)
        entry: dict[str, Any] = {
            "index": face.index,
            "probability": face.probability,
            "top": face.top,
            "equivalent": face.equivalent,
            "rest_from_mesh": [list(row) for row in face.rest_from_mesh],
            "section": None,
        }
        try:
            outline = slice_outline(part, face, h, part.section)
            entry["section"] = {"height": h, "vertices": outline.tolist()}
        except InvalidInputError as exc:
            entry["section"] = {"height": h, "vertices": None, "error": exc.message}
        out.append(entry)
    return out


def registered_part_to_dict(part: MeshPart) -> dict[str, Any]:
    """``GET /v1/objects/{id}`` of a mesh object: its form without the file, and its faces."""
    return {
        "id": part.id,
        "mesh": {"format": part.file_format, "unit": part.unit, "bytes": len(part.data)},
        "mesh_hash": part.mesh_hash,
        "min_face_probability": part.min_face_probability,
        "section": {"loops": part.section.loops, "convex": part.section.convex},
        "stable_faces": stable_faces_to_dict(part),
    }
