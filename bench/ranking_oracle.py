"""How far top-1 under noise is from what the reading allows: the solver's ranking against an
importance-sampled posterior over the same candidates.

``python bench/ranking_oracle.py [--n 100] [--samples 150] [--seed 2026]``

The grasps are ``bench/ranking.py``'s noisy set (reference-simulator grasps of VE contacts,
sequential closing, every joint read with Gaussian noise sigma = 0.003) with its honest
prior (1 cm / 15 deg around the true pose, the prior's mean a draw from it).

The posterior over the part's pose is sampled without the solver's measurement model:

    posterior(x) ~ prior(x) * p(reading | x)

``p(reading | x)``: the hand closed on the part at ``x`` (move-until-contact, sequential,
:func:`graspose.core.simulation.grasp.simulate_grasp`) gives the angles ``q(x)`` and flags; 0
when the flags differ from the reading's, else the Gaussian ``N(reading; q(x), sigma^2)``.  For
sequential closing the part does not move, so the prior on the pre-grasp pose is the prior on
``x``.  The samples are drawn from a mixture of Gaussians, one around each of the answer's
first ``--max-candidates`` candidates (its own ``covariance`` times ``--widen`` squared), and
weighed by ``posterior / mixture`` (importance sampling).

Each candidate's share is the posterior probability that the truth is one it stands for
(``bench/ranking.py``'s rule under noise: within 2 mm / 2 deg, or the same point set within
2 mm).  The **oracle** takes the candidate of largest share: the Bayes decision for top-1
over these candidates, with the exact likelihood of this simulator.  No ranking of them can
expect more.  The figures: the solver's top-1 and mean first probability, the oracle's
top-1 and its mean largest share (its own expected top-1).  The share of grasps whose truth is
not listed bounds both.

Results: ``bench/results/ranking_oracle.json``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

import ranking  # noqa: E402
from physics_recall import matches  # noqa: E402
from report import finish, invocation, machine, source  # noqa: E402

from graspose.core.errors import GraspSimulationError  # noqa: E402
from graspose.core.model import Hand, ObjectModel, Pose  # noqa: E402
from graspose.core.simulation.grasp import simulate_grasp  # noqa: E402
from graspose.wire_json import hand_from_dict, object_from_dict  # noqa: E402
from support import refsim  # type: ignore[import-not-found]  # noqa: E402


def log_gaussian(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Log density of ``N(mean, cov)`` at the rows of ``x`` (N, 3); theta differences wrapped."""
    d = x - mean
    d[:, 2] = (d[:, 2] + math.pi) % (2 * math.pi) - math.pi
    inv = np.linalg.inv(cov)
    _, logdet = np.linalg.slogdet(2 * math.pi * cov)
    return np.asarray(-0.5 * np.einsum("ni,ij,nj->n", d, inv, d) - 0.5 * logdet)


def log_likelihood(
    hand: Hand, part: ObjectModel, poses: np.ndarray, angles: np.ndarray, flags: list[Any]
) -> np.ndarray:
    """``log p(reading | x)`` for each pose row (N, 3): -inf where the flags differ."""
    out = np.full(poses.shape[0], -math.inf)
    for i, x in enumerate(poses):
        try:
            g = simulate_grasp(hand, part, Pose(*map(float, x)))
        except GraspSimulationError:
            continue  # the open hand overlaps the part there
        if [list(r) for r in g.torque_flags] != flags:
            continue
        q = np.concatenate([np.asarray(r, dtype=float) for r in g.joint_angles])
        r = (q - angles) / ranking.SIGMA
        out[i] = -0.5 * float(r @ r) - r.size * math.log(math.sqrt(2 * math.pi) * ranking.SIGMA)
    return out


def posterior_shares(
    case: Any, body: dict[str, Any], out: dict[str, Any], prior: dict[str, Any], args: Any,
    rng: np.random.Generator,
) -> list[float] | None:  # fmt: skip
    """For each of the first ``args.max_candidates`` candidates, the posterior probability
    that the truth is one it stands for (the bench's match rule); None when no sampled pose
    explains the reading."""
    hand = hand_from_dict(case.hand, "hand")
    part = object_from_dict(case.obj, "object")
    angles = np.concatenate([np.asarray(r, dtype=float) for r in body["joint_angles"]])
    flags = [list(r) for r in body["torque_flags"]]
    m = prior["mean"]
    p_mean = np.array([m["x"], m["y"], m["theta"]])
    p_cov = np.array(prior["covariance"], dtype=float)
    cands = out["candidates"][: args.max_candidates]
    means, covs = [], []
    for c in cands:
        means.append(np.array([c["pose"]["x"], c["pose"]["y"], c["pose"]["theta"]]))
        cov = np.array(c["covariance"], dtype=float) * args.widen**2
        covs.append(cov + np.diag([1e-8, 1e-8, 1e-6]))  # never narrower than 0.1 mm / 1 mrad
    x = np.concatenate(
        [
            rng.multivariate_normal(mu, cov, size=args.samples)
            for mu, cov in zip(means, covs, strict=True)
        ]
    )
    # the samples of every candidate's proposal, weighed against their mixture
    log_q = np.logaddexp.reduce(
        np.stack([log_gaussian(x, mu, cov) for mu, cov in zip(means, covs, strict=True)]), axis=0
    ) - math.log(len(cands))
    w = log_gaussian(x, p_mean, p_cov) + log_likelihood(hand, part, x, angles, flags) - log_q
    top = float(np.max(w))
    if not math.isfinite(top):
        return None
    weight = np.exp(w - top)
    keep = weight > 1e-12 * weight.sum()  # the samples that carry the posterior
    shares = []
    for c in cands:
        exact, samples = ranking.poses_of(c)
        inside = np.array(
            [
                k and any(matches(part, Pose(*map(float, x[i])), p) for p in exact + samples)
                for i, k in enumerate(keep)
            ]
        )
        shares.append(float(weight[inside].sum() / weight.sum()))
    return shares


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="noisy grasps")
    ap.add_argument("--samples", type=int, default=150, help="poses sampled per candidate")
    ap.add_argument("--max-candidates", type=int, default=6)
    ap.add_argument("--widen", type=float, default=2.0, help="proposal sd / candidate's sd")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "ranking_oracle.json"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    cases = refsim.random_grasps(np.random.default_rng(args.seed), args.n, ve_only=True)
    noise = np.random.default_rng(args.seed + 3)
    priors = np.random.default_rng(args.seed + 2)
    draws = np.random.default_rng(args.seed + 8)
    rows: list[dict[str, Any]] = []
    for case in cases:
        body = ranking.noisy_body(case, noise)
        prior = ranking.honest_prior(priors, case.pose)
        out, _ = ranking.answer(
            ranking.with_options(body, prior=prior, family_samples=50, disambiguation="none")
        )
        if out is None or not out["candidates"]:
            rows.append({"listed": False, "solver_top1": False, "oracle_top1": False})
            continue
        true = [ranking.stands_for(case.obj, case.pose, c, True) for c in out["candidates"]]
        shares = posterior_shares(case, body, out, prior, args, draws)
        best = int(np.argmax(shares)) if shares else 0
        rows.append(
            {
                "listed": any(true),
                "solver_top1": true[0],
                "solver_first_p": float(out["candidates"][0]["score"]),
                "oracle_top1": true[best],
                "oracle_first_p": max(shares) if shares else 0.0,
                "oracle_no_mass": shares is None,
                # the first candidates: which stand for the truth, the solver's probability,
                # the oracle's share
                "true": true[: args.max_candidates],
                "solver_p": [float(c["score"]) for c in out["candidates"][: args.max_candidates]],
                "oracle_shares": shares,
            }
        )
    n = len(rows)
    summary = {
        "grasps": n,
        "truth_listed": sum(r["listed"] for r in rows) / n,
        "solver_top1": sum(r["solver_top1"] for r in rows) / n,
        "solver_first_probability_mean": float(np.mean([r.get("solver_first_p", 0) for r in rows])),
        "oracle_top1": sum(r["oracle_top1"] for r in rows) / n,
        "oracle_first_mass_mean": float(np.mean([r.get("oracle_first_p", 0) for r in rows])),
        "oracle_no_mass": sum(bool(r.get("oracle_no_mass")) for r in rows),
        "oracle_right_solver_wrong": sum(r["oracle_top1"] and not r["solver_top1"] for r in rows),
        "solver_right_oracle_wrong": sum(r["solver_top1"] and not r["oracle_top1"] for r in rows),
    }
    for k, v in summary.items():
        print(f"{k}: {v}")
    result = {
        "invocation": invocation(),
        "machine": machine("2 cores shared with other work"),
        "source": source(),
        "settings": vars(args) | {"sigma": ranking.SIGMA},
        "summary": summary,
        "grasps": rows,
    }
    finish(result, Path(args.out), t0)


if __name__ == "__main__":
    main()
