"""Solver benchmark entry point: ``python bench/solver.py [--quick] [--out DIR]``."""

import argparse
from pathlib import Path

from graspose_bench.solver import run

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default="bench/results")
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args()
    run(quick=args.quick, out_dir=Path(args.out), seed=args.seed)
