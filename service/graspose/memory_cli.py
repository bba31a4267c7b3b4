"""``graspose memory build|query`` and ``graspose experiments memory``.

Wire it into the main parser with :func:`add_memory_commands`; every leaf command stores its
handler as ``func`` (``args.func(args) -> int``, the process exit code).

- ``memory build``: tessellate the object's pose space over the hand's workspace, simulate a
  grasp at every pose and write the object-space memory (JSON lines) to ``--out``; resumable
  with ``--resume`` (completed chunks are kept and skipped).  A text progress bar goes to
  stderr; time, entries and size are printed at the end.
- ``memory query FILE --memory MEM``: answer a ``POST /v1/poses`` body from a built memory
  (``options.mode`` ``precomputed``, the default here, or ``interpolate``) and print the
  response JSON.
- ``experiments memory --out DIR [--quick] [--paper-assumptions]``: the paper's chapter-4
  experiments, tables and PNG plots; figures 4.21-4.23 over every entry and over the equilibrium
  grasps only, side by side (only the latter with ``--paper-assumptions``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from graspose.core.errors import InvalidInputError
from graspose.core.memory.answer import precomputed_answer
from graspose.core.memory.grid import workspace_grid
from graspose.core.memory.precomputed import (
    DEFAULT_SCALES,
    build_object_space_memory,
)
from graspose.wire_json import hand_from_dict, object_from_dict
from memory_store.object_space_file import CheckpointFile, read_memory_file


def add_memory_commands(subparsers: argparse._SubParsersAction[Any]) -> Any:
    """Add the ``memory`` (``build``, ``query``) and ``experiments`` (``memory``) groups.

    Returns the ``experiments`` group's sub-commands (its ``argparse._SubParsersAction``), so
    that other command groups can add their experiments to it.
    """
    memory = subparsers.add_parser("memory", help="the precomputed object-space pose memory")
    commands = memory.add_subparsers(dest="memory_command", required=True, metavar="COMMAND")

    b = commands.add_parser(
        "build",
        help="tessellate pose space, simulate grasps, store shapes",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    b.add_argument("--hand", required=True, help="hand model JSON file")
    b.add_argument("--object", required=True, action="append", help="object JSON (repeatable)")
    b.add_argument("--step-xy", type=float, default=0.005, help="grid step in x and y (m)")
    b.add_argument("--step-theta", type=float, default=10.0, help="grid step in theta (deg)")
    b.add_argument("--x", type=float, nargs=2, metavar=("LO", "HI"), help="x bounds (m)")
    b.add_argument("--y", type=float, nargs=2, metavar=("LO", "HI"), help="y bounds (m)")
    b.add_argument(
        "--theta",
        type=float,
        nargs=2,
        default=(-180.0, 180.0),
        metavar=("LO", "HI"),
        help="theta bounds (deg, upper excluded)",
    )
    b.add_argument(
        "--scales",
        type=float,
        nargs="+",
        default=list(DEFAULT_SCALES),
        help="bucket widths (rad), finest first",
    )
    b.add_argument("--workers", type=int, default=1, help="worker processes (spawn)")
    b.add_argument("--chunk-size", type=int, default=256, help="grid poses per chunk")
    b.add_argument("--out", required=True, help="memory file (JSON lines)")
    b.add_argument("--resume", action="store_true", help="continue an interrupted build of --out")
    b.add_argument(
        "--redis",
        metavar="URL#NAME",
        help="also store the built memory in Redis (e.g. redis://host:6379/0#gripper-a)",
    )
    b.set_defaults(func=cmd_build)

    q = commands.add_parser("query", help="answer a request body from a built memory")
    q.add_argument("file", help="POST /v1/poses body (JSON), - for standard input")
    q.add_argument("--memory", required=True, help="memory file written by memory build")
    q.add_argument(
        "--mode",
        choices=("precomputed", "interpolate"),
        default=None,
        help="override options.mode (default: the body's, else precomputed)",
    )
    q.add_argument(
        "--indent", type=int, default=0, help="indent the JSON by this many spaces (0: one line)"
    )
    q.set_defaults(func=cmd_query)

    exp = subparsers.add_parser("experiments", help="the paper's experiments")
    exp_sub = exp.add_subparsers(dest="experiments_command", required=True, metavar="WHAT")
    e = exp_sub.add_parser("memory", help="chapter 4: haptic information, interpolation, memory")
    e.add_argument("--out", default="bench/results/memory", help="results folder")
    e.add_argument("--quick", action="store_true", help="small grid (CI, < 60 s)")
    e.add_argument("--workers", type=int, default=None, help="worker processes")
    e.add_argument("--seed", type=int, default=2026, help="random seed (default: %(default)s)")
    e.add_argument(
        "--paper-assumptions",
        action="store_true",
        help="figures 4.21-4.23 over equilibrium grasps only (>= 3 independent contacts, every "
        "finger touching; the paper's section 4.3); default: with and without, side by side",
    )
    e.set_defaults(func=cmd_experiments)
    return exp_sub


def _load(path: str, what: str) -> Any:
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise InvalidInputError(what, f"cannot read {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise InvalidInputError(what, f"{path} is not JSON ({exc.msg})") from None


class ProgressBar:
    """The build's progress on stderr (tqdm): chunks done of all, rate, elapsed and ETA.

    A resumed build starts the bar at the chunks its checkpoint already holds.
    """

    def __init__(self) -> None:
        self._bar: tqdm[Any] | None = None

    def __call__(self, done: int, total: int) -> None:
        bar = self._bar
        if bar is None:
            bar = self._bar = tqdm(
                total=total, initial=done, unit="chunk", file=sys.stderr, dynamic_ncols=True
            )
        else:
            bar.update(done - bar.n)
        if done >= total:
            bar.close()


def cmd_build(args: argparse.Namespace) -> int:
    hand = hand_from_dict(_load(args.hand, "hand"))
    objects = [
        object_from_dict(_load(p, f"objects[{i}]"), f"objects[{i}]")
        for i, p in enumerate(args.object)
    ]
    grid = workspace_grid(
        hand,
        args.step_xy,
        math.radians(args.step_theta),
        x=tuple(args.x) if args.x else None,
        y=tuple(args.y) if args.y else None,
        theta=(math.radians(args.theta[0]), math.radians(args.theta[1])),
    )
    out = Path(args.out)
    if out.exists() and not args.resume:
        raise InvalidInputError("--out", f"{out} exists: pass --resume to continue it")
    t0 = time.perf_counter()
    with CheckpointFile(out) as checkpoint:
        memory = build_object_space_memory(
            hand,
            objects,
            grid,
            scales=args.scales,
            workers=args.workers,
            progress=ProgressBar(),
            chunk_size=args.chunk_size,
            checkpoint=checkpoint,
        )
    seconds = time.perf_counter() - t0
    summary = {
        "file": str(out),
        "grid_poses": len(grid) * len(objects),
        "entries": len(memory.entries),
        "with_triple": sum(e.triple is not None for e in memory.entries),
        "buckets": [len(memory.buckets(i)) for i in range(len(memory.scales))],
        "scales": list(memory.scales),
        "bytes": out.stat().st_size,
        "seconds": round(seconds, 3),
        "workers": args.workers,
    }
    if args.redis:
        from graspose.app.settings import Settings
        from graspose.app.stores import redis_options
        from memory_store.object_space import save_to_redis
        from memory_store.redis_store import redact_url

        url, sep, name = str(args.redis).partition("#")
        if not sep or not name:
            raise InvalidInputError("--redis", "needs URL#NAME", redact_url(str(args.redis)))
        # The password, TLS files and cluster flag come from GRASPOSE_* as for the service.
        options = redis_options(Settings())
        summary["redis"] = {"name": name, "bytes": save_to_redis(memory, url, name, options)}
    print(json.dumps(summary))
    return 0


def cmd_query(args: argparse.Namespace) -> int:
    from graspose.core.memory.interpolation import build_interpolation, interpolate_answer
    from graspose.wire_json import (
        json_error_reason,
        loads_strict,
        parse_pose_request,
        result_to_dict,
    )

    text = sys.stdin.read() if args.file == "-" else Path(args.file).read_text(encoding="utf-8")
    try:
        body = loads_strict(text)
    except ValueError as exc:
        raise InvalidInputError("body", f"is not JSON ({json_error_reason(exc)})") from None
    if not isinstance(body, dict):
        raise InvalidInputError("body", "must be a JSON object", type(body).__name__)
    options = dict(body.get("options") or {})
    mode = args.mode or options.get("mode") or "precomputed"
    if mode not in ("precomputed", "interpolate"):
        raise InvalidInputError("options.mode", "memory query answers precomputed or interpolate")
    options["mode"] = mode
    req = parse_pose_request({**body, "options": options})
    memory = read_memory_file(args.memory)
    if mode == "precomputed":
        result = precomputed_answer(memory, req.hand, req.objects, req.reading, req.options)
    else:
        model = build_interpolation(memory)
        result = interpolate_answer(model, req.hand, req.objects, req.reading, req.options)
    print(json.dumps(result_to_dict(result), indent=args.indent or None))
    return 0


def cmd_experiments(args: argparse.Namespace) -> int:
    from graspose.cli import bench_module

    experiments = bench_module("memory_experiments")
    ExperimentConfig, markdown, run = (
        experiments.ExperimentConfig,
        experiments.markdown,
        experiments.run,
    )

    only = bool(args.paper_assumptions)
    if args.quick:
        cfg = ExperimentConfig.quick(
            workers=args.workers or 1, seed=args.seed, equilibrium_only=only
        )
    else:
        cfg = ExperimentConfig.full(
            workers=args.workers or 2, seed=args.seed, equilibrium_only=only
        )
    res = run(cfg, Path(args.out), log=lambda s: print(s, file=sys.stderr))
    print(markdown(res))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (``python -m graspose.memory_cli ...``) until the CLI wires it."""
    parser = argparse.ArgumentParser(prog="graspose")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_memory_commands(sub)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except InvalidInputError as exc:
        print(
            json.dumps({"error": "invalid_input", "field": exc.field, "message": exc.message}),
            file=sys.stderr,
        )
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
