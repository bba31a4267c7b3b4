"""Parsing cost of one ``POST /v1/poses`` body, for whichever graspose is importable.

For an A/B of commits, as ``bench/solver_ab.py``::

    PYTHONPATH=/tmp/old/service:/tmp/old python bench/parse_ab.py
    python bench/parse_ab.py

The body is ``examples/requests/two_finger_two_link__pentagon.json``.  A commit whose REST
layer validated bodies with pydantic first (before the one-parser change) is timed doing
what its route did: the schema, ``model_dump``, then the core parser; a later one runs the
core parser alone; where the service caches validated hands and parts (``ParsedModels``), it
is timed with the cache too (``cached``).  Prints one JSON line: the median of 5 runs of 2,000
parses (µs each).
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import graspose.wire_json as wire
from graspose.rest.schemas import PoseRequestSchema

BODY = Path(__file__).resolve().parents[1] / "examples/requests/two_finger_two_link__pentagon.json"


def main() -> None:
    raw = BODY.read_bytes()
    one_parser = hasattr(wire, "loads_strict")

    def parse() -> None:
        data: Any = json.loads(raw)
        if not one_parser:
            data = PoseRequestSchema.model_validate(data).model_dump(exclude_unset=True)
        wire.parse_pose_request(data)

    out: dict[str, Any] = {"module": wire.__file__, "one_parser": one_parser, **_time(parse)}
    if hasattr(wire, "ParsedModels"):  # the service's cache of validated hands and parts
        models = wire.ParsedModels()

        def parse_cached() -> None:
            wire.parse_pose_request(json.loads(raw), models=models)

        out["cached"] = _time(parse_cached)
    print(json.dumps(out))


def _time(fn: Callable[[], None]) -> dict[str, Any]:
    for _ in range(200):
        fn()
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(2000):
            fn()
        runs.append((time.perf_counter() - t0) / 2000 * 1e6)
    median = round(statistics.median(runs), 1)
    return {"parse_us_p50": median, "runs_us": [round(r, 1) for r in runs]}


if __name__ == "__main__":
    main()
