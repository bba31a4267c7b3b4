"""Request bodies: ``POST /v1/poses`` and ``POST /v1/grasps:simulate``, from every interface."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from graspose.core.errors import InvalidInputError
from graspose.core.model import (
    Hand,
    ObjectModel,
    PoseRequest,
    SimulateRequest,
    check_dimension,
    check_resource_id,
    options_for_hand,
)
from graspose.core.solid.mesh import MeshPart
from graspose.core.solid.section import check_height, face_height, face_section, sections_of
from graspose.wire_json.cache import ParsedModels
from graspose.wire_json.fields import reject_unknown
from graspose.wire_json.meshes import Part, part_from_dict
from graspose.wire_json.models import (
    check_pose,
    hand_from_dict,
    options_from_dict,
    reading_from_dict,
)

#: Most object models one request may name (small-set recognition), and most planar
#: problems they may make (a 3-D part makes one per stable face).
MAX_OBJECTS = 16
MAX_SECTIONS = 64


#: The fields of a ``POST /v1/poses`` body.
REQUEST_FIELDS = (
    "hand",
    "hand_id",
    "objects",
    "object_ids",
    "joint_angles",
    "torque_flags",
    "link_contacts",
    "palm_contact",
    "grasp_height",
    "options",
)


#: The fields of a ``POST /v1/grasps:simulate`` body.
SIMULATE_FIELDS = ("hand", "hand_id", "object", "object_id", "pose", "face", "grasp_height")


def parse_pose_request(
    data: Mapping[str, Any],
    resolve_hand: Callable[[str], Hand] | None = None,
    resolve_object: Callable[[str], Part] | None = None,
    models: ParsedModels | None = None,
) -> PoseRequest:
    """Validate a request dictionary; ``hand_id`` / ``object_ids`` go through the resolvers.

    With ``models``, an inline hand or object model already validated (the same wire form)
    is taken from it, the very same object, instead of being validated again.

    Raises
    ------
    InvalidInputError
        Naming the failing field.
    UnknownResourceError
        From a resolver, for an id that is not registered.
    """
    if not isinstance(data, Mapping):
        raise InvalidInputError("body", "must be a JSON object", type(data).__name__)
    reject_unknown(data, REQUEST_FIELDS, "", "is not a request field")
    hand_id = data.get("hand_id")
    parse_hand, parse_object = _parsers(models)
    hand = _one_of(data, "hand", "hand_id", parse_hand, resolve_hand)

    objects: list[Part] = []
    raw_objects = data.get("objects")
    if raw_objects is not None:
        if not isinstance(raw_objects, Sequence) or isinstance(raw_objects, (str, bytes)):
            raise InvalidInputError("objects", "must be a list", raw_objects)
        objects.extend(parse_object(o, f"objects[{i}]") for i, o in enumerate(raw_objects))
    raw_ids = data.get("object_ids")
    if raw_ids is not None:
        if not isinstance(raw_ids, Sequence) or isinstance(raw_ids, (str, bytes)):
            raise InvalidInputError("object_ids", "must be a list of ids", raw_ids)
        for i, oid in enumerate(raw_ids):
            check_resource_id(oid, f"object_ids[{i}]")
            if resolve_object is None:
                raise InvalidInputError(f"object_ids[{i}]", "must name a registered object", oid)
            objects.append(resolve_object(oid))
    if not objects:
        raise InvalidInputError("objects", "at least one object model is required (or object_ids)")
    if len(objects) > MAX_OBJECTS:
        raise InvalidInputError("objects", f"at most {MAX_OBJECTS} object models", len(objects))
    ids = [o.id for o in objects]
    dup = next((i for i in ids if ids.count(i) > 1), None)
    if dup is not None:
        raise InvalidInputError("objects", "object ids must be unique", dup)

    options = options_for_hand(options_from_dict(data.get("options")), hand)
    reading = reading_from_dict(data, hand, options.joint_noise)
    planar, skipped, missed = planar_problems(objects, *grasp_height(data, hand))
    if options.mode in ("precomputed", "interpolate") and any(o.section for o in planar):
        raise InvalidInputError(
            "options.mode",
            "precomputed and interpolated memories hold planar parts: solve 3-D parts with "
            "exact or memory",
            options.mode,
        )
    return PoseRequest(
        hand=hand,
        objects=planar,
        reading=reading,
        options=options,
        hand_id=hand_id if isinstance(hand_id, str) else None,
        skipped_faces=skipped,
        missed_faces=missed,
    )


def grasp_height(data: Mapping[str, Any], hand: Hand) -> tuple[float | None, str]:
    """The grasp plane's height above the table (m) and the field that gave it: the
    request's ``grasp_height``, else the hand's, else None (each face's middle)."""
    raw = data.get("grasp_height")
    if raw is not None:
        return check_dimension(raw, "grasp_height"), "grasp_height"
    if hand.grasp_height is not None:
        return hand.grasp_height, "hand.grasp_height"
    return None, "grasp_height"  # each face's middle: a bad slice is cured by giving one


def planar_problems(
    objects: list[Part], height: float | None, height_field: str = "grasp_height"
) -> tuple[tuple[ObjectModel, ...], tuple[str, ...], tuple[str, ...]]:
    """The planar parts to solve: each polygon, and each 3-D part's slice on every one of
    its stable faces (:func:`~graspose.core.solid.section.sections_of`); and the faces left
    out, as warnings: those whose slice is refused, and those the grasp plane misses."""
    out: list[ObjectModel] = []
    skipped: list[str] = []
    missed: list[str] = []
    for obj in objects:
        if isinstance(obj, MeshPart):
            made = sections_of(obj, height, height_field)
            out.extend(made.sections)
            skipped.extend(made.refused)
            missed.extend(made.missed)
        else:
            out.append(obj)
    if len(out) > MAX_SECTIONS:
        raise InvalidInputError(
            "objects", f"make more than {MAX_SECTIONS} planar problems (stable faces)", len(out)
        )
    ids = [o.id for o in out]
    dup = next((i for i in ids if ids.count(i) > 1), None)
    if dup is not None:
        raise InvalidInputError("objects", "object ids must be unique (a face's is id:faceK)", dup)
    return tuple(out), tuple(skipped), tuple(missed)


def parse_simulate_request(
    data: Mapping[str, Any],
    resolve_hand: Callable[[str], Hand] | None = None,
    resolve_object: Callable[[str], Part] | None = None,
    models: ParsedModels | None = None,
) -> SimulateRequest:
    """Validate a simulation request; ``hand_id`` / ``object_id`` go through the resolvers.

    A 3-D part is simulated on its stable face ``face`` (default 0), sliced at the grasp
    height (the request's, the hand's, or that face's middle).
    """
    if not isinstance(data, Mapping):
        raise InvalidInputError("body", "must be a JSON object", type(data).__name__)
    reject_unknown(data, SIMULATE_FIELDS, "", "is not a request field")
    parse_hand, parse_object = _parsers(models)
    hand = _one_of(data, "hand", "hand_id", parse_hand, resolve_hand)
    part = _one_of(data, "object", "object_id", parse_object, resolve_object)
    if data.get("pose") is None:
        raise InvalidInputError("pose", "is required: {x, y, theta}")
    raw_face = data.get("face")
    if isinstance(part, MeshPart):
        face = 0 if raw_face is None else raw_face
        n = len(part.faces)
        if isinstance(face, bool) or not isinstance(face, int) or not 0 <= face < n:
            raise InvalidInputError("face", f"must be a stable face index in [0, {n - 1}]", face)
        height, height_field = grasp_height(data, hand)
        check_height(
            part, part.faces[face], face_height(part, part.faces[face], height), height_field
        )
        obj = face_section(part, face, height, height_field)
    else:
        if raw_face is not None:
            raise InvalidInputError("face", "applies to 3-D parts (mesh objects) only", raw_face)
        obj = part
    return SimulateRequest(hand, obj, check_pose(data["pose"], "pose"))


def _parsers(
    models: ParsedModels | None,
) -> tuple[Callable[[Any, str], Hand], Callable[[Any, str], Part]]:
    if models is None:
        return hand_from_dict, part_from_dict
    return models.hand, models.object


def _one_of(
    data: Mapping[str, Any],
    key: str,
    id_key: str,
    parse: Callable[[Any, str], Any],
    resolve: Callable[[str], Any] | None,
) -> Any:
    """The model given inline under ``key`` or registered under the id at ``id_key``."""
    resource_id = data.get(id_key)
    if data.get(key) is not None:
        if resource_id is not None:
            raise InvalidInputError(id_key, f"give either {key} or {id_key}, not both")
        return parse(data[key], key)
    if resource_id is None:
        raise InvalidInputError(key, f"is required (or {id_key})")
    check_resource_id(resource_id, id_key)
    if resolve is None:
        raise InvalidInputError(id_key, f"must name a registered {key}", resource_id)
    return resolve(resource_id)
