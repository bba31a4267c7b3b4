"""``graspose calib ...``: simulate, solve and benchmark fingertip calibration.

Wire it into the main parser with :func:`add_calib_commands` (and ``experiments
calibration`` with :func:`add_calib_experiments`); every leaf command stores its handler as
``func`` (``args.func(args) -> int``, the process exit code).

- ``calib simulate``: write a simulated calibration request body (JSON) to stdout or ``--out``.
- ``calib solve FILE|-``: read a request (calibration, or orientation when it holds
  ``measured_normals``) and print the response JSON.

Invalid input raises :class:`~graspose.core.errors.InvalidInputError` (naming the field), which
the main ``graspose`` command turns into its problem document on stderr and exit code 2.
- ``calib bench``: run ``bench/calibration.py`` (``--quick``, ``--out DIR``).
- ``experiments calibration [--out DIR] [--quick] [--seed S]``: the paper's tables 5.4-5.5 and
  figures 5.13-5.16 with the noise as a share of the object's weight, next to the paper's
  numbers (``graspose_bench.calibration_experiments``; writes ``calibration_paper.*``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from graspose.core.calibration.fit import FRAMES, LOSSES, METHODS
from graspose.core.calibration.wrench_sim import (
    NOISE_SCALES,
    random_tip_errors,
    simulate_wrenches,
)
from graspose.core.errors import InvalidInputError
from graspose.wire_json import calibrate_dict, fit_orientation_dict, wrench_truth_to_dict


def add_calib_commands(subparsers: argparse._SubParsersAction[Any]) -> None:
    """Add the ``calib`` command group (``simulate``, ``solve``, ``bench``) to ``subparsers``."""
    calib = subparsers.add_parser(
        "calib", help="fingertip force-sensor calibration and orientation from normals"
    )
    commands = calib.add_subparsers(dest="calib_command", required=True, metavar="COMMAND")

    sim = commands.add_parser("simulate", help="write a simulated calibration request (JSON)")
    sim.add_argument("--tips", type=int, default=3, help="number of fingertips (default 3)")
    sim.add_argument("--samples", type=int, default=50, help="number of orientations (50)")
    sim.add_argument("--weight", type=float, default=100.0, help="object weight in N (100)")
    sim.add_argument(
        "--error",
        type=float,
        default=0.3,
        help="tip error angle in rad, random axis per tip (0.3); ignored with --errors",
    )
    sim.add_argument(
        "--errors", type=str, default=None, help="tip errors as JSON rotation vectors [[x,y,z],...]"
    )
    sim.add_argument(
        "--noise", type=float, default=0.0, help="noise, fraction of --noise-scale (0)"
    )
    sim.add_argument("--bias", type=float, default=0.0, help="bias, fraction of --noise-scale (0)")
    sim.add_argument(
        "--noise-scale",
        choices=NOISE_SCALES,
        default="tip_force",
        help="what --noise and --bias are fractions of: each tip's force (squeeze included) or "
        "the object's weight, the paper's scale (tip_force)",
    )
    sim.add_argument(
        "--frame",
        choices=FRAMES,
        default="world",
        help="error model of the tips (default: %(default)s)",
    )
    sim.add_argument(
        "--method",
        choices=METHODS,
        default="lm",
        help="the request's solve method (default: %(default)s)",
    )
    sim.add_argument(
        "--loss", choices=LOSSES, default="linear", help="the request's loss (default: %(default)s)"
    )
    sim.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    sim.add_argument(
        "--unknown-weight", action="store_true", help='write "weight": null (estimate it)'
    )
    sim.add_argument("--raw", action="store_true", help="write raw tip-frame readings")
    sim.add_argument(
        "--tip-mass", type=float, default=None, help="mass of every tip in kg (readings include it)"
    )
    sim.add_argument("--out", type=Path, default=None, help="write here instead of stdout")
    sim.add_argument("--truth", type=Path, default=None, help="also write the truth (JSON) here")
    sim.set_defaults(func=_simulate)

    solve = commands.add_parser("solve", help="solve a request JSON and print the response")
    solve.add_argument("file", help="request JSON file, or - for stdin")
    solve.add_argument("--indent", type=int, default=2, help="JSON indent (2; 0 = compact)")
    solve.set_defaults(func=_solve)

    bench = commands.add_parser("bench", help="run the calibration benchmark")
    bench.add_argument("--quick", action="store_true", help="small trial counts (< 60 s)")
    bench.add_argument("--out", type=Path, default=None, help="results dir (bench/results/)")
    bench.add_argument(
        "--script", type=Path, default=None, help="path of bench/calibration.py (auto)"
    )
    bench.set_defaults(func=_bench)


def _simulate(args: argparse.Namespace) -> int:
    if args.errors is not None:
        try:
            errors = np.asarray(json.loads(args.errors), dtype=float)
        except (json.JSONDecodeError, ValueError, TypeError) as exc:
            raise InvalidInputError(
                "--errors", "must be JSON rotation vectors [[x,y,z],...]"
            ) from exc
    else:
        errors = random_tip_errors(args.tips, args.error, np.random.default_rng(args.seed))
    request, truth = simulate_wrenches(
        args.tips,
        args.samples,
        args.weight,
        errors,
        args.noise,
        args.bias,
        args.frame,
        args.seed,
        weight_known=not args.unknown_weight,
        tip_masses=None if args.tip_mass is None else [args.tip_mass] * args.tips,
        raw=args.raw,
        method=args.method,
        loss=args.loss,
        noise_scale=args.noise_scale,
    )
    text = json.dumps(request)
    if args.out is None:
        sys.stdout.write(text + "\n")
    else:
        args.out.write_text(text + "\n")
    if args.truth is not None:
        args.truth.write_text(json.dumps(wrench_truth_to_dict(truth), indent=2) + "\n")
    return 0


def _solve(args: argparse.Namespace) -> int:
    try:
        text = sys.stdin.read() if args.file == "-" else Path(args.file).read_text()
    except OSError as exc:
        raise InvalidInputError("file", f"cannot read: {exc.strerror}", args.file) from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInputError(
            "body", f"is not valid JSON: {exc.msg} at line {exc.lineno}"
        ) from exc
    if isinstance(data, dict) and "measured_normals" in data:
        response = fit_orientation_dict(data)
    else:
        response = calibrate_dict(data)
    indent = args.indent if args.indent > 0 else None
    sys.stdout.write(json.dumps(response, indent=indent, allow_nan=False) + "\n")
    return 0


def _bench(args: argparse.Namespace) -> int:
    script = args.script if args.script is not None else _find_bench_script()
    if script is None or not script.is_file():
        sys.stderr.write(
            "bench/calibration.py not found: run from the repository or pass --script\n"
        )
        return 2
    spec = importlib.util.spec_from_file_location("graspose_bench_calibration", script)
    if spec is None or spec.loader is None:
        sys.stderr.write(f"cannot load {script}\n")
        return 2
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    argv = ["--quick"] if args.quick else []
    if args.out is not None:
        argv += ["--out", str(args.out)]
    return int(module.main(argv))


def _find_bench_script() -> Path | None:
    candidates = [
        Path.cwd() / "bench" / "calibration.py",
        Path(__file__).resolve().parents[2] / "bench" / "calibration.py",
    ]
    return next((c for c in candidates if c.is_file()), None)


def add_calib_experiments(experiments: argparse._SubParsersAction[Any]) -> None:
    """Add ``calibration`` to the ``experiments`` group's sub-commands (``experiments``)."""
    e = experiments.add_parser(
        "calibration",
        help="chapter 5: tables 5.4-5.5 and figures 5.13-5.16 on the paper's noise scale",
    )
    e.add_argument("--out", type=Path, default=Path("bench/results"), help="results folder")
    e.add_argument("--quick", action="store_true", help="tiny grids (CI, a few seconds)")
    e.add_argument("--seed", type=int, default=0, help="base seed (0)")
    e.set_defaults(func=_experiments)


def _experiments(args: argparse.Namespace) -> int:
    from graspose.cli import bench_module

    experiments = bench_module("calibration_experiments")
    config = experiments.ExperimentConfig
    cfg = config.quick_run(seed=args.seed) if args.quick else config.full(seed=args.seed)
    res = experiments.run(cfg, args.out, log=lambda s: print(s, file=sys.stderr))
    print(
        f"wrote {args.out}/calibration_paper.json, calibration_paper.md and "
        f"{len(res['figures'])} figures in {res['meta']['seconds']:.0f} s",
        file=sys.stderr,
    )
    print(experiments.markdown(res))
    return 0
