"""Builders of requests for the adversarial galleries (REST, gRPC) and the pool's slow solve."""

from __future__ import annotations

import copy
import math
from typing import Any

from support.service_fixtures import pose_request

Body = dict[str, Any]


def base() -> Body:
    """A valid request (the square in the two-finger hand), searched exactly."""
    body = pose_request()
    body["options"] = {"mode": "exact"}
    return copy.deepcopy(body)


def with_(path: str, value: Any, body: Body | None = None) -> Body:
    """``body`` (default :func:`base`) with the value at ``a.b[0].c`` replaced (or added)."""
    out = base() if body is None else body
    keys: list[str | int] = []
    for part in path.replace("]", "").replace("[", ".").split("."):
        keys.append(int(part) if part.isdigit() else part)
    node: Any = out
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    return out


def without(path: str) -> Body:
    out = base()
    head, _, last = path.rpartition(".")
    node: Any = out
    for k in head.split(".") if head else []:
        node = node[k]
    del node[last]
    return out


def polygon(n: int, radius: float = 0.02, ccw: bool = True) -> list[list[float]]:
    step = 2 * math.pi / n * (1 if ccw else -1)
    return [[radius * math.cos(i * step), radius * math.sin(i * step)] for i in range(n)]


def big_hand(n_fingers: int, n_links: int) -> Body:
    """A hand of ``n_fingers`` fingers of ``n_links`` short links along a wide palm."""
    fingers = []
    for f in range(n_fingers):
        x = -0.08 + 0.16 * f / max(1, n_fingers - 1)
        fingers.append(
            {
                "name": f"f{f}",
                "base": [x, 0.0],
                "base_angle": math.pi / 2,
                "flex": 1 if x >= 0 else -1,
                "links": [{"length": 0.02, "width": 0.006} for _ in range(n_links)],
                "joint_limits": [[-0.4, 1.4] for _ in range(n_links)],
            }
        )
    return {"palm": {"start": [-0.09, 0.0], "end": [0.09, 0.0], "width": 0.02}, "fingers": fingers}


def explosion(n_objects: int, n_vertices: int, n_fingers: int, n_links: int, options: Body) -> Body:
    """Many objects x many vertices x many faces, every joint blocked by the object."""
    return {
        "hand": big_hand(n_fingers, n_links),
        "objects": [
            {"id": f"o{i}", "vertices": polygon(n_vertices, 0.02 + 0.001 * i)}
            for i in range(n_objects)
        ],
        "joint_angles": [[0.25 + 0.01 * j for j in range(n_links)] for _ in range(n_fingers)],
        "torque_flags": [[True] * n_links for _ in range(n_fingers)],
        "options": {"mode": "exact", "faces": "all", **options},
    }
