"""Every validation rule raises InvalidInputError naming the field."""

from __future__ import annotations

import copy
import math
from typing import Any

import pytest

from graspose.core.errors import GrasposeError, InvalidInputError
from graspose.wire_json import (
    hand_from_dict,
    object_from_dict,
    options_from_dict,
    parse_pose_request,
    reading_from_dict,
)
from support.core_gallery import SQUARE, TWO_LINK_HAND, two_link_hand


def _hand_with(path: list[Any], value: Any) -> dict[str, Any]:
    data = copy.deepcopy(TWO_LINK_HAND)
    node: Any = data
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


_DELETE = object()

HAND_CASES = [
    (["palm", "width"], 0.0, "hand.palm.width"),
    (["palm", "width"], -1.0, "hand.palm.width"),
    (["palm", "end"], [-0.05, 0.0], "hand.palm.end"),
    (["palm", "start"], [0.0], "hand.palm.start"),
    (["palm", "start"], [math.nan, 0.0], "hand.palm.start[0]"),
    (["palm", "start"], [math.inf, 0.0], "hand.palm.start[0]"),
    (["palm", "start"], ["a", 0.0], "hand.palm.start[0]"),
    (["palm", "start"], _DELETE, "hand.palm.start"),
    (["fingers"], [], "hand.fingers"),
    (["fingers", 0, "flex"], 2, "hand.fingers[0].flex"),
    (["fingers", 0, "flex"], True, "hand.fingers[0].flex"),
    (["fingers", 0, "links"], [], "hand.fingers[0].links"),
    (["fingers", 0, "links", 0, "length"], 0.0, "hand.fingers[0].links[0].length"),
    (["fingers", 1, "links", 1, "width"], -0.01, "hand.fingers[1].links[1].width"),
    (["fingers", 0, "joint_limits"], [[0.0, 1.0]], "hand.fingers[0].joint_limits"),
    (["fingers", 0, "joint_limits", 1], [1.0, 0.5], "hand.fingers[0].joint_limits[1]"),
    (["fingers", 0, "joint_limits", 1], [0.0, 7.0], "hand.fingers[0].joint_limits[1]"),
    (["fingers", 0, "base_angle"], math.nan, "hand.fingers[0].base_angle"),
    (["fingers", 0, "name"], 3, "hand.fingers[0].name"),
]


@pytest.mark.parametrize(("path", "value", "field"), HAND_CASES)
def test_bad_hand_names_the_field(path: list[Any], value: Any, field: str) -> None:
    with pytest.raises(InvalidInputError) as info:
        hand_from_dict(_hand_with(path, value))
    assert info.value.field == field
    assert field in str(info.value)


OBJECT_CASES = [
    ({"id": "x", "vertices": [[0, 0], [1, 0]]}, "objects[0].vertices"),
    ({"id": "x", "vertices": [[0, 0], [0, 1], [1, 0]]}, "objects[0].vertices"),  # clockwise
    ({"id": "x", "vertices": [[0, 0], [1, 1], [1, 0], [0, 1]]}, "objects[0].vertices"),  # bow tie
    ({"id": "x", "vertices": [[0, 0], [1, 0], [1, 0], [0, 1]]}, "objects[0].vertices[1]"),
    ({"id": "x", "vertices": [[0, 0], [1, 0], [2, 0]]}, "objects[0].vertices"),  # zero area
    ({"id": "x", "vertices": [[0, 0], [1, 0], [0, math.nan]]}, "objects[0].vertices[2][1]"),
    ({"id": "", "vertices": [[0, 0], [1, 0], [0, 1]]}, "objects[0].id"),
    ({"id": "x", "vertices": [[0, 0]] * 65}, "objects[0].vertices"),
    ({"id": "x"}, "objects[0].vertices"),
]


@pytest.mark.parametrize(("data", "field"), OBJECT_CASES)
def test_bad_object_names_the_field(data: dict[str, Any], field: str) -> None:
    with pytest.raises(InvalidInputError) as info:
        object_from_dict(data, "objects[0]")
    assert info.value.field == field


def test_self_intersection_message_names_edges() -> None:
    with pytest.raises(InvalidInputError, match="self-intersecting"):
        object_from_dict({"id": "x", "vertices": [[0, 0], [1, 1], [1, 0], [0, 1]]})


def _reading(**over: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "joint_angles": [[0.4, 0.2], [0.4, 0.2]],
        "torque_flags": [[True, True], [True, False]],
    }
    base.update(over)
    return base


READING_CASES = [
    ({"joint_angles": [[0.4, 0.2]]}, "joint_angles"),
    ({"joint_angles": [[0.4], [0.4, 0.2]]}, "joint_angles[0]"),
    ({"joint_angles": [[0.4, math.nan], [0.4, 0.2]]}, "joint_angles[0][1]"),
    ({"joint_angles": [[0.4, 0.2], [math.inf, 0.2]]}, "joint_angles[1][0]"),
    ({"joint_angles": [[2.0, 0.2], [0.4, 0.2]]}, "joint_angles[0][0]"),  # above the limit
    ({"joint_angles": [[0.4, -0.1], [0.4, 0.2]]}, "joint_angles[0][1]"),  # below the limit
    ({"torque_flags": [[True, True]]}, "torque_flags"),
    ({"torque_flags": [[True], [True, True]]}, "torque_flags[0]"),
    ({"torque_flags": [[True, 1], [True, True]]}, "torque_flags[0][1]"),
    ({"link_contacts": [[True, "yes"], [True, True]]}, "link_contacts[0][1]"),
    ({"palm_contact": "no"}, "palm_contact"),
]


@pytest.mark.parametrize(("over", "field"), READING_CASES)
def test_bad_reading_names_the_field(over: dict[str, Any], field: str) -> None:
    with pytest.raises(InvalidInputError) as info:
        reading_from_dict(_reading(**over), two_link_hand())
    assert info.value.field == field


def test_angles_outside_limits_within_declared_noise_are_accepted() -> None:
    hand = two_link_hand()
    reading = reading_from_dict(_reading(joint_angles=[[0.4, -0.009], [0.4, 0.2]]), hand, 0.003)
    assert reading.joint_angles[0][1] == -0.009
    with pytest.raises(InvalidInputError):
        reading_from_dict(_reading(joint_angles=[[0.4, -0.02], [0.4, 0.2]]), hand, 0.003)


OPTION_CASES = [
    ({"joint_noise": -0.1}, "options.joint_noise"),
    ({"joint_noise": math.nan}, "options.joint_noise"),
    ({"mode": "fast"}, "options.mode"),
    ({"max_candidates": 0}, "options.max_candidates"),
    ({"max_candidates": 1.5}, "options.max_candidates"),
    ({"deadline_ms": 0}, "options.deadline_ms"),
    ({"max_nodes": -5}, "options.max_nodes"),
    ({"faces": "outer"}, "options.faces"),
    ({"bogus": 1}, "options.bogus"),
]


@pytest.mark.parametrize(("options", "field"), OPTION_CASES)
def test_bad_options_name_the_field(options: dict[str, Any], field: str) -> None:
    with pytest.raises(InvalidInputError) as info:
        options_from_dict(options)
    assert info.value.field == field


REQUEST_CASES = [
    ({}, "hand"),
    ({"hand": TWO_LINK_HAND}, "objects"),
    ({"hand": TWO_LINK_HAND, "hand_id": "h", "objects": [SQUARE]}, "hand_id"),
    ({"hand": TWO_LINK_HAND, "objects": [SQUARE, SQUARE]}, "objects"),
    ({"hand": TWO_LINK_HAND, "objects": "square"}, "objects"),
    ({"hand": TWO_LINK_HAND, "objects": [SQUARE], "object_ids": ["a"]}, "object_ids[0]"),
]


@pytest.mark.parametrize(("body", "field"), REQUEST_CASES)
def test_bad_request_names_the_field(body: dict[str, Any], field: str) -> None:
    body = {**_reading(), **body}
    with pytest.raises(InvalidInputError) as info:
        parse_pose_request(body)
    assert info.value.field == field


def test_errors_share_one_root() -> None:
    assert issubclass(InvalidInputError, GrasposeError)
    assert issubclass(InvalidInputError, ValueError)
