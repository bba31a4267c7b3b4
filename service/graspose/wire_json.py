"""The JSON wire contract (shared by REST, the CLI, gRPC's converter and the memory).

One conversion module: JSON text to dictionaries (:func:`loads_strict`), dictionaries in the
contract's shape to domain types and back.  Every interface parses a request here, so each
rule is checked once, by the same code, with the same field names and messages; REST's
pydantic schemas only document the shape (``openapi.yaml``).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from graspose.core.errors import InvalidInputError
from graspose.core.model import (
    Advice,
    Candidate,
    GraspReading,
    Hand,
    ObjectModel,
    Pose,
    PoseFamily,
    PoseRequest,
    SimulateRequest,
    SolveResult,
    check_pose,
    check_resource_id,
    hand_from_dict,
    object_from_dict,
    options_for_hand,
    options_from_dict,
    reading_from_dict,
    reject_unknown,
)
from graspose.core.simulation.grasp import SimulatedGrasp
from graspose.core.solver.covariance import uncertainty_of

#: Most object models one request may name (small-set recognition).
MAX_OBJECTS = 16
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
    "options",
)
#: The fields of a ``POST /v1/grasps:simulate`` body.
SIMULATE_FIELDS = ("hand", "hand_id", "object", "object_id", "pose")


class NonFiniteNumberError(ValueError):
    """A ``NaN`` / ``Infinity`` literal: JSON has no such number and the contract none."""

    def __init__(self, literal: str) -> None:
        super().__init__(f"non-finite number literal {literal} is not allowed")


def _reject_constant(literal: str) -> Any:
    raise NonFiniteNumberError(literal)


def loads_strict(text: str | bytes) -> Any:
    """``json.loads`` that refuses the ``NaN``, ``Infinity`` and ``-Infinity`` literals.

    Raises
    ------
    ValueError
        ``json.JSONDecodeError`` for text that is not JSON (or not UTF-8),
        :class:`NonFiniteNumberError` for a non-finite literal, and :class:`TooDeepError`
        for nesting deeper than the parser's recursion allows.
    """
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise TooDeepError() from None


class TooDeepError(ValueError):
    """Arrays or objects nested deeper than the parser goes (no valid request nests so)."""

    def __init__(self) -> None:
        super().__init__("nested too deeply")


def json_error_reason(exc: ValueError) -> str:
    """What :func:`loads_strict` objected to, in a few words (no position: the text is long)."""
    return exc.msg if isinstance(exc, json.JSONDecodeError) else str(exc)


def parse_pose_request(
    data: Mapping[str, Any],
    resolve_hand: Callable[[str], Hand] | None = None,
    resolve_object: Callable[[str], ObjectModel] | None = None,
) -> PoseRequest:
    """Validate a request dictionary; ``hand_id`` / ``object_ids`` go through the resolvers.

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
    hand = _one_of(data, "hand", "hand_id", hand_from_dict, resolve_hand)

    objects: list[ObjectModel] = []
    raw_objects = data.get("objects")
    if raw_objects is not None:
        if not isinstance(raw_objects, Sequence) or isinstance(raw_objects, (str, bytes)):
            raise InvalidInputError("objects", "must be a list", raw_objects)
        objects.extend(object_from_dict(o, f"objects[{i}]") for i, o in enumerate(raw_objects))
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
    return PoseRequest(
        hand=hand,
        objects=tuple(objects),
        reading=reading,
        options=options,
        hand_id=hand_id if isinstance(hand_id, str) else None,
    )


def parse_simulate_request(
    data: Mapping[str, Any],
    resolve_hand: Callable[[str], Hand] | None = None,
    resolve_object: Callable[[str], ObjectModel] | None = None,
) -> SimulateRequest:
    """Validate a simulation request; ``hand_id`` / ``object_id`` go through the resolvers."""
    if not isinstance(data, Mapping):
        raise InvalidInputError("body", "must be a JSON object", type(data).__name__)
    reject_unknown(data, SIMULATE_FIELDS, "", "is not a request field")
    hand = _one_of(data, "hand", "hand_id", hand_from_dict, resolve_hand)
    obj = _one_of(data, "object", "object_id", object_from_dict, resolve_object)
    if data.get("pose") is None:
        raise InvalidInputError("pose", "is required: {x, y, theta}")
    return SimulateRequest(hand, obj, check_pose(data["pose"], "pose"))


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


def grasp_to_dict(grasp: SimulatedGrasp) -> dict[str, Any]:
    """A simulated grasp in the ``POST /v1/grasps:simulate`` response shape."""
    return {
        "joint_angles": [list(r) for r in grasp.joint_angles],
        "torque_flags": [list(r) for r in grasp.torque_flags],
        "contacts": [c.to_dict() for c in grasp.contacts],
        "link_contacts": [list(r) for r in grasp.link_contacts],
        "palm_contact": grasp.palm_contact,
    }


def pose_to_dict(pose: Pose) -> dict[str, float]:
    return {"x": pose.x, "y": pose.y, "theta": pose.theta}


def candidate_to_dict(c: Candidate) -> dict[str, Any]:
    out: dict[str, Any] = {
        "object_id": c.object_id,
        "pose": pose_to_dict(c.pose),
        "score": c.score,
        "contacts": [x.to_dict() for x in c.contacts],
        "covariance": None,
        "uncertainty": None,
        "constraints": c.constraints,
        "family": None if c.family is None else family_to_dict(c.family),
    }
    if c.covariance is not None:
        out["covariance"] = [list(row) for row in c.covariance]
        u = uncertainty_of(np.array(c.covariance, dtype=float))
        out["uncertainty"] = {"semi_axes_mm": list(u.semi_axes_mm), "theta_deg": u.theta_deg}
    return out


def family_to_dict(family: PoseFamily) -> dict[str, Any]:
    return {
        "branches": [
            {"direction": list(b.direction), "length": b.length, "end": pose_to_dict(b.end)}
            for b in family.branches
        ],
        "samples": [pose_to_dict(p) for p in family.samples],
    }


def advice_to_dict(a: Advice) -> dict[str, Any]:
    return {
        "action": a.action,
        "params": dict(a.params),
        "outcomes": [
            {"label": label, "probability": p, "candidates": list(members)}
            for label, p, members in a.outcomes
        ],
        "expected_candidates": a.expected_candidates,
        "expected_entropy": a.expected_entropy,
    }


def result_to_dict(result: SolveResult) -> dict[str, Any]:
    """A :class:`SolveResult` in the contract's response shape."""
    out: dict[str, Any] = {
        "candidates": [candidate_to_dict(c) for c in result.candidates],
        "ambiguous": result.ambiguous,
        "source": result.source,
        "complete": result.complete,
        "determinate": result.determinate,
        "disambiguation": [advice_to_dict(a) for a in result.disambiguation],
        "stats": result.stats.to_dict(),
    }
    if result.warnings:
        out["warnings"] = list(result.warnings)
    return out


def reading_to_dict(reading: GraspReading) -> dict[str, Any]:
    return {
        "joint_angles": [list(r) for r in reading.joint_angles],
        "torque_flags": [list(r) for r in reading.torque_flags],
        "link_contacts": None
        if reading.link_contacts is None
        else [list(r) for r in reading.link_contacts],
        "palm_contact": reading.palm_contact,
    }
