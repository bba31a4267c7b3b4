"""How far parts slide and turn while the physics engine closes a grasp (prior widths).

Run ``python bench/physics_slide.py [--n 200] [--seed 2026] [--noise 0.003] [--out FILE]``
(needs ``graspose[physics]``).  Writes ``bench/results/physics_slide.json`` by default and
prints a summary.

The grasps are those of ``bench/physics_recall.py`` (same seed, n and joint noise, hence the
same random stream): :func:`graspose.physics.scenarios.random_physics_grasps` with
``np.random.default_rng(seed)``, where MuJoCo closes every joint of a random 2-3 finger hand at
once under a torque limit and the part slides and turns (friction 0.2-0.8) before it settles.
The joint noise does not change any pose; it is drawn from the same generator, so it is kept
at ``physics_recall``'s sigma to reproduce its grasps.

For each kept grasp the slide is ``d = final - start`` in the palm frame: ``dx``, ``dy`` (m)
from ``PhysicsScenario.start`` to ``PhysicsGrasp.final_pose``, and ``dtheta`` (rad) wrapped to
[-pi, pi) (the engine's final angle is unwrapped along the hinge's travel; grasps that turned
by pi or more are counted, since wrapping folds them).  Reported: the mean and sample
standard deviation of each component, the 3x3 sample covariance and correlation of ``d``
(ddof 1), the 50/90/99th percentiles and maximum of ``|(dx, dy)|`` (mm) and ``|dtheta|``
(deg), and the share of grasps that end more than 1 cm or more than 15 deg from the start.
These are the figures a Gaussian prior on the pre-grasp pose is widened by when the hand
closes ``"simultaneous"``-ly: the solver's prior is about the start, the truth is the final
pose.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from report import finish, fmt, invocation, machine, mujoco_version, pc, source

from graspose.physics.scenarios import random_physics_grasps

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "physics_slide.json"
#: Joint noise of ``bench/physics_recall.py`` (rad); it only keeps the random stream the same.
SIGMA = 0.003
#: A grasp "moved far" beyond either threshold.
FAR_M = 0.01
FAR_RAD = math.radians(15.0)
PERCENTILES = (50, 90, 99)
COMPONENTS = ("dx", "dy", "dtheta")

FloatArray = NDArray[np.float64]


def wrap(angle: float) -> float:
    """``angle`` wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def slides(n: int, seed: int, sigma: float) -> tuple[FloatArray, dict[str, Any], float]:
    """Per grasp ``[dx, dy, dtheta, unwrapped dtheta]`` (n, 4), the generator's counts, seconds."""
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    gen = random_physics_grasps(rng, n, joint_noise=sigma)
    gen_s = time.perf_counter() - t0
    rows = []
    for sc in gen.scenarios:
        start, final = sc.start, sc.grasp.final_pose
        turn = final.theta - start.theta
        rows.append((final.x - start.x, final.y - start.y, wrap(turn), turn))
    counts = {"grasps": len(rows), "attempts": gen.attempts, "rejected": dict(gen.rejected)}
    return np.array(rows, dtype=float).reshape(-1, 4), counts, gen_s


def summarise(d: FloatArray) -> dict[str, Any]:
    """The statistics of the slides ``d`` (n, 4) as :func:`slides` returns them."""
    n = len(d)
    dd = d[:, :3]
    dist = np.hypot(dd[:, 0], dd[:, 1])
    turn = np.abs(dd[:, 2])
    out: dict[str, Any] = {"count": n}
    if n == 0:
        return out
    mean = dd.mean(axis=0)
    std = dd.std(axis=0, ddof=1) if n > 1 else np.full(3, math.nan)
    out["units"] = {"dx": "m", "dy": "m", "dtheta": "rad"}
    out["mean"] = dict(zip(COMPONENTS, map(float, mean), strict=True))
    out["std"] = dict(zip(COMPONENTS, map(float, std), strict=True))
    if n > 1:
        cov = np.cov(dd, rowvar=False, ddof=1)
        scale = np.sqrt(np.diag(cov))
        corr = cov / np.outer(scale, scale)
        out["covariance"] = {"order": list(COMPONENTS), "matrix": cov.tolist()}
        out["correlation"] = corr.tolist()
    out["distance_mm"] = {
        **{f"p{q}": float(np.percentile(dist, q)) * 1e3 for q in PERCENTILES},
        "max": float(dist.max()) * 1e3,
    }
    out["turn_deg"] = {
        **{f"p{q}": math.degrees(float(np.percentile(turn, q))) for q in PERCENTILES},
        "max": math.degrees(float(turn.max())),
    }
    far_d = dist > FAR_M
    far_t = turn > FAR_RAD
    out["share_far"] = {
        "distance_over_1cm": float(far_d.mean()),
        "turn_over_15deg": float(far_t.mean()),
        "either": float((far_d | far_t).mean()),
        "both": float((far_d & far_t).mean()),
    }
    out["turned_pi_or_more"] = int(np.sum(np.abs(d[:, 3]) >= math.pi))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=200, help="grasps to keep")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument(
        "--noise", type=float, default=SIGMA, help="joint noise sigma (rad; random stream only)"
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args()

    t_all = time.perf_counter()
    out: dict[str, Any] = {
        **invocation(),
        "seed": args.seed,
        "sigma": args.noise,
        "machine": machine(
            "2 cores shared with other work; only the generation time depends on the load",
            mujoco=mujoco_version(),
        ),
        "source": source(),
        "rules": {
            "slide": "d = final_pose - start in the palm frame; dtheta wrapped to [-pi, pi)",
            "statistics": "sample mean, std and covariance (ddof 1) over the kept grasps",
            "far": f"|(dx, dy)| > {FAR_M * 1e3:g} mm, |dtheta| > {math.degrees(FAR_RAD):g} deg",
        },
    }
    d, counts, gen_s = slides(args.n, args.seed, args.noise)
    out.update(counts)
    out["generate_s"] = gen_s
    out["slide"] = summarise(d)
    out["per_grasp"] = [dict(zip(COMPONENTS, map(float, row[:3]), strict=True)) for row in d]
    finish(out, args.out, t_all)
    print_summary(out)
    print(f"wrote {args.out}")


def print_summary(out: dict[str, Any]) -> None:
    s = out["slide"]
    print(
        f"physics grasps {out['grasps']} (of {out['attempts']} attempts; rejected "
        f"{out['rejected']}), seed {out['seed']}, generated in {out['generate_s']:.1f} s"
    )
    if s["count"] == 0:
        return
    mean, std = s["mean"], s["std"]
    print(
        f"mean  dx {fmt(mean['dx'], 1e3)} mm  dy {fmt(mean['dy'], 1e3)} mm  dtheta "
        f"{fmt(math.degrees(mean['dtheta']))} deg"
    )
    print(
        f"std   dx {fmt(std['dx'], 1e3)} mm  dy {fmt(std['dy'], 1e3)} mm  dtheta "
        f"{fmt(math.degrees(std['dtheta']))} deg ({fmt(std['dtheta'])} rad)"
    )
    if "covariance" in s:
        print("covariance of (dx [m], dy [m], dtheta [rad]):")
        for row in s["covariance"]["matrix"]:
            print("  [" + "  ".join(f"{v:+.3e}" for v in row) + "]")
        print("correlation:")
        for row in s["correlation"]:
            print("  [" + "  ".join(f"{v:+.3f}" for v in row) + "]")
    dm, td = s["distance_mm"], s["turn_deg"]
    print(
        f"|dx,dy| p50 {fmt(dm['p50'])} p90 {fmt(dm['p90'])} p99 {fmt(dm['p99'])} max "
        f"{fmt(dm['max'])} mm;  |dtheta| p50 {fmt(td['p50'])} p90 {fmt(td['p90'])} p99 "
        f"{fmt(td['p99'])} max {fmt(td['max'])} deg"
    )
    far = s["share_far"]
    print(
        f"moved > 1 cm {pc(far['distance_over_1cm'])}, > 15 deg {pc(far['turn_over_15deg'])}, "
        f"either {pc(far['either'])}, both {pc(far['both'])}; turned >= pi "
        f"{s['turned_pi_or_more']}"
    )
    print(f"wall {out['wall_s']:.1f} s")


if __name__ == "__main__":
    main()
