"""Two-contact grasps with and without their contact sensing: is the truth in an answer family?

Run ``python bench/sensing_families.py [--tries 60] [--seed 7] [--out FILE]``.  Writes
``bench/results/sensing_families.json`` and prints one line per (hand, part) and the total.

Grasps come from the independent reference simulator (``tests/support/refsim``) on the three
example hands and four example parts, placed at random (x +-10 mm, y 20-50 mm, theta uniform,
``--tries`` placements per pair); a grasp is kept when its contacts give exactly two
independent constraints, so the reading leaves a family of poses.  Each is solved twice,
``mode: exact`` with 100 family samples: with its torque flags only, and with the simulator's
``link_contacts`` and ``palm_contact`` too.  An answer holds the truth when some candidate, one
of its family's branch ends or samples puts the part on the truth's points within the samples'
spacing (the suite's rule, ``bench/ranking.py``).  Also counted: answers with no candidate.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from report import finish, invocation, machine, source

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from graspose.core.solver.search import solve  # noqa: E402
from graspose.wire_json import parse_pose_request, result_to_dict  # noqa: E402
from support import refsim  # type: ignore[import-not-found]  # noqa: E402
from support.neighbours import (  # type: ignore[import-not-found]  # noqa: E402
    family_holds,
    stands_for,
)

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "sensing_families.json"
HANDS = ("two_finger_two_link", "thumb_finger", "two_finger_four_link")
PARTS = ("square", "pentagon", "wedge", "notched")


def holds_truth(answer: dict[str, Any], obj: dict[str, Any], pose: Any) -> bool:
    """Some candidate, one of its family's ends (within 1e-5 m) or a pose inside its family
    (``support.neighbours.family_holds``) puts the part on the truth's points."""
    return any(
        stands_for(obj, c, pose, 1e-5) or family_holds(obj, c, pose) for c in answer["candidates"]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tries", type=int, default=60, help="placements per hand and part")
    parser.add_argument("--seed", type=int, default=7, help="seed of the placements")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON file to write")
    args = parser.parse_args()
    started = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    rows: list[dict[str, Any]] = []
    for hand_name in HANDS:
        hand = json.loads((ROOT / "examples" / "hands" / f"{hand_name}.json").read_text())
        for part in PARTS:
            obj = json.loads((ROOT / "examples" / "objects" / f"{part}.json").read_text())
            counts = ("grasps", "held_bare", "held_sensed", "empty_bare", "empty_sensed")
            row: dict[str, int] = {k: 0 for k in counts}
            for _ in range(args.tries):
                found = refsim.two_contact_grasp(rng, hand, obj)
                if found is None:
                    continue
                pose, grasp = found
                row["grasps"] += 1
                body = {
                    "hand": hand,
                    "objects": [obj],
                    "joint_angles": grasp.joint_angles,
                    "torque_flags": grasp.torque_flags,
                    "options": {"mode": "exact", "family_samples": 100},
                }
                sensing = {"link_contacts": grasp.link_contacts, "palm_contact": grasp.palm_contact}
                for tag, extra in (("bare", {}), ("sensed", sensing)):
                    req = parse_pose_request({**body, **extra})
                    answer = result_to_dict(solve(req.hand, req.objects, req.reading, req.options))
                    row[f"held_{tag}"] += holds_truth(answer, obj, pose)
                    row[f"empty_{tag}"] += not answer["candidates"]
            rows.append({"hand": hand_name, "part": part, **row})
            print(
                f"{hand_name:22s} {part:9s} grasps {row['grasps']:3d}  truth held: "
                f"{row['held_bare']:3d} without sensing, {row['held_sensed']:3d} with; empty "
                f"{row['empty_bare']} / {row['empty_sensed']}",
                flush=True,
            )
    keys = ("grasps", "held_bare", "held_sensed", "empty_bare", "empty_sensed")
    total = {k: sum(int(r[k]) for r in rows) for k in keys}
    print(
        f"all: {total['grasps']} two-contact grasps; truth held {total['held_bare']} without "
        f"sensing, {total['held_sensed']} with; empty answers {total['empty_bare']} / "
        f"{total['empty_sensed']}"
    )
    out = {
        "what": "two-contact grasps with and without their contact sensing",
        "invocation": invocation(),
        "source": source(),
        "machine": machine("in-process solves"),
        "params": {"tries": args.tries, "seed": args.seed},
        "rows": rows,
        "total": total,
    }
    finish(out, args.out, started)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
