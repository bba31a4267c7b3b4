"""The JSON wire contract of ``POST /v1/poses`` (shared by the CLI, REST and the memory).

One conversion module: dictionaries in the contract's shape to domain types and
back.  REST's pydantic schemas document the same shape; they hand their
``model_dump()`` to these functions so validation rules live in one place.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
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
    SolveOptions,
    SolveResult,
    check_resource_id,
    hand_from_dict,
    object_from_dict,
    options_for_hand,
    options_from_dict,
    reading_from_dict,
)
from graspose.core.solver.covariance import uncertainty_of

#: Most object models one request may name (small-set recognition).
MAX_OBJECTS = 16


@dataclass(frozen=True)
class PoseRequest:
    """A validated ``POST /v1/poses`` request."""

    hand: Hand
    objects: tuple[ObjectModel, ...]
    reading: GraspReading
    options: SolveOptions
    hand_id: str | None = None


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
    hand_id = data.get("hand_id")
    if data.get("hand") is not None:
        if hand_id is not None:
            raise InvalidInputError("hand_id", "give either hand or hand_id, not both")
        hand = hand_from_dict(data["hand"], "hand")
    elif hand_id is not None:
        check_resource_id(hand_id, "hand_id")
        if resolve_hand is None:
            raise InvalidInputError("hand_id", "must name a registered hand", hand_id)
        hand = resolve_hand(hand_id)
    else:
        raise InvalidInputError("hand", "is required (or hand_id)")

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
