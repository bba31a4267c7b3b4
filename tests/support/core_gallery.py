"""Canonical test geometry shared by the core tests (shapely-style gallery)."""

from __future__ import annotations

import math
from typing import Any

from graspose.core.model import Hand, ObjectModel
from graspose.wire_json import hand_from_dict, object_from_dict

TWO_LINK_HAND: dict[str, Any] = {
    "palm": {"start": [-0.05, 0.0], "end": [0.05, 0.0], "width": 0.01},
    "fingers": [
        {
            "name": "left",
            "base": [-0.05, 0.0],
            "base_angle": math.pi / 2,
            "flex": -1,
            "links": [{"length": 0.06, "width": 0.01}, {"length": 0.05, "width": 0.01}],
            "joint_limits": [[-0.3, 1.6], [0.0, 1.6]],
        },
        {
            "name": "right",
            "base": [0.05, 0.0],
            "base_angle": math.pi / 2,
            "flex": 1,
            "links": [{"length": 0.06, "width": 0.01}, {"length": 0.05, "width": 0.01}],
            "joint_limits": [[-0.3, 1.6], [0.0, 1.6]],
        },
    ],
}

SQUARE: dict[str, Any] = {
    "id": "square",
    "vertices": [[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]],
}
TRIANGLE: dict[str, Any] = {
    "id": "triangle",
    "vertices": [[-0.03, -0.015], [0.03, -0.015], [0.0, 0.03]],
}
PENTAGON: dict[str, Any] = {
    "id": "pentagon",
    "vertices": [[-0.02, -0.015], [0.025, -0.02], [0.03, 0.01], [0.0, 0.03], [-0.025, 0.015]],
}
NOTCHED: dict[str, Any] = {
    "id": "notched",
    "vertices": [
        [-0.025, -0.02],
        [0.025, -0.02],
        [0.025, 0.02],
        [0.008, 0.02],
        [0.0, 0.006],
        [-0.008, 0.02],
        [-0.025, 0.02],
    ],
}


def two_link_hand() -> Hand:
    return hand_from_dict(TWO_LINK_HAND)


def gallery_object(data: dict[str, Any]) -> ObjectModel:
    return object_from_dict(data, "object")
