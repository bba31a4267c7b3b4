"""A robot cell controller's loop with graspose_client.

Once: register the hand and the parts (REST).  Then, after each grasp: send only the joint
angles and torque flags (gRPC) and act on the first candidate only when the grasp fixes the
pose and that candidate is likely (``act_on``); otherwise print what would tell the
candidates apart.  Finally: stream fingertip
force samples to the calibration service and print its estimates as they arrive.

    python examples/cell_controller.py --rest http://127.0.0.1:8080 --grpc 127.0.0.1:50051

The joint readings here come from the service's own grasp simulator (``POST
/v1/grasps:simulate``); on a real cell they come from the hand's controller.  The force samples
are synthetic (static equilibrium of a 10 kg part in random orientations).
"""

from __future__ import annotations

import argparse
import math
import random
from collections.abc import Iterator
from typing import Any

from graspose_client import GrasposeClientError, GrpcClient, RestClient, act_on, summary

HAND: dict[str, Any] = {
    "palm": {"start": [-0.05, 0.0], "end": [0.05, 0.0], "width": 0.02},
    "fingers": [
        {
            "name": name,
            "base": [x, 0.0],
            "base_angle": math.pi / 2,
            "flex": flex,
            "links": [{"length": 0.06, "width": 0.012}, {"length": 0.03, "width": 0.01}],
            "joint_limits": [[-0.5, 1.6], [0.0, 1.6]],
        }
        for name, x, flex in (("left", -0.05, -1), ("right", 0.05, 1))
    ],
}
PARTS = {
    "square": [[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]],
    "wedge": [[-0.025, -0.015], [0.025, -0.015], [0.0, 0.025]],
}
#: Where the parts happen to lie when the hand closes (unknown to the controller).
GRASPS = [("square", (0.0, 0.05, 0.3)), ("wedge", (0.004, 0.055, -0.2))]
#: Where the feeder presents each part, to within about 1 cm and 15 degrees (known to it).
NOMINAL = {"square": (0.0, 0.05, 0.25), "wedge": (0.0, 0.05, -0.3)}
SPREAD = (0.01, 0.01, math.radians(15))


def presented(part: str) -> dict[str, Any]:
    """The cell's prior on the pre-grasp pose: a Gaussian around the feeder's position."""
    x, y, theta = NOMINAL[part]
    sx, sy, st = SPREAD
    return {
        "mean": {"x": x, "y": y, "theta": theta},
        "covariance": [[sx * sx, 0.0, 0.0], [0.0, sy * sy, 0.0], [0.0, 0.0, st * st]],
    }


def read_joints(rest: RestClient, part: str, pose: tuple[float, float, float]) -> dict[str, Any]:
    """Stand-in for the hand's controller: the reading after closing on ``part``."""
    x, y, theta = pose
    body = {"hand_id": "cell-hand", "object_id": part, "pose": {"x": x, "y": y, "theta": theta}}
    return rest.request("POST", "/v1/grasps:simulate", body)


def _rotation(rng: random.Random) -> list[list[float]]:
    """A random rotation matrix (uniform quaternion)."""
    u1, u2, u3 = rng.random(), rng.random(), rng.random()
    a, b = math.sqrt(1 - u1), math.sqrt(u1)
    x, y = a * math.sin(2 * math.pi * u2), a * math.cos(2 * math.pi * u2)
    z, w = b * math.sin(2 * math.pi * u3), b * math.cos(2 * math.pi * u3)
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]


def force_samples(n: int, weight: float = 98.1, seed: int = 1) -> Iterator[dict[str, Any]]:
    """Three tips squeezing a part held in ``n`` orientations; forces add up to its weight."""
    rng = random.Random(seed)
    squeeze = [[60.0, 0.0, 0.0], [-30.0, 52.0, 0.0], [-30.0, -52.0, 0.0]]  # sums to zero
    for _ in range(n):
        rot = _rotation(rng)
        forces = []
        for g in squeeze:
            f = [sum(rot[r][c] * g[c] for c in range(3)) for r in range(3)]
            f[2] -= weight / 3
            forces.append(f)
        yield {"forces": forces}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rest", default="http://127.0.0.1:8080")
    ap.add_argument("--grpc", default="127.0.0.1:50051")
    ap.add_argument("--samples", type=int, default=30, help="calibration samples to stream")
    args = ap.parse_args(argv)

    with RestClient(args.rest, deadline_s=10.0) as rest, GrpcClient(args.grpc) as grpc:
        # once, at start-up
        rest.put_hand("cell-hand", HAND)
        for part, vertices in PARTS.items():
            rest.put_object(part, vertices)

        # after each grasp: joint data only
        for part, pose in GRASPS:
            reading = read_joints(rest, part, pose)
            answer = grpc.poses(
                {
                    "hand_id": "cell-hand",
                    "object_ids": list(PARTS),
                    "joint_angles": reading["joint_angles"],
                    "torque_flags": reading["torque_flags"],
                    "options": {"deadline_ms": 500, "prior": presented(part)},
                },
                deadline_s=2.0,
            )
            print(f"grasp of {part} ({answer['source']}):")
            print(summary(answer))
            best = act_on(answer)  # determinate, and the first candidate at p >= 0.9
            if best is None:
                print("  -> not acting on this grasp: follow the advice above, or re-grasp")
                continue
            p = best["pose"]
            print(
                f"  -> acting on {best['object_id']} at x={p['x']:.4f} y={p['y']:.4f} "
                f"theta={p['theta']:.4f}"
            )

        # fingertip calibration, streamed
        try:
            for est in grpc.stream_calibration(force_samples(args.samples), every=10):
                r = est["result"]
                tag = "final" if est["final"] else "update"
                print(
                    f"calibration {tag} after {est['samples_seen']} samples: "
                    f"weight {r['weight']:.2f} N, residual rms {r['residual_rms']:.3g} N"
                )
        except GrasposeClientError as exc:
            print(f"calibration refused: {exc} (field {exc.field})")
            return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
