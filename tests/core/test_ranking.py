"""Answers a cell can act on: probabilities, the prior, determinacy, families and advice.

The grasps come from the independent reference simulator (``tests/support/refsim.py``) and
from the example cell's hand; ``bench/ranking.py`` measures the same on larger sets.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from graspose_client.errors import GrasposeClientError

from graspose.cli import solve_request
from graspose.core.errors import InvalidInputError
from graspose.core.model import Advice, BoxPrior, GaussianPrior, Pose
from graspose.core.solver import likelihood
from graspose.core.solver.disambiguation import AUTO_NARROWING, advise, narrowing_chance
from graspose.core.solver.likelihood import (
    SLIDE_COVARIANCE,
    SLIDE_MEAN,
    effective_prior,
    rank_candidates,
    ranking_context,
)
from graspose.core.solver.resolve import resolve
from graspose.core.solver.search import request_state, solve
from graspose.wire_json import (
    hand_from_dict,
    object_from_dict,
    options_from_dict,
    parse_pose_request,
)
from support import refsim
from support.neighbours import stands_for
from support.service_fixtures import Stack, rest_and_grpc

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "clients" / "python" / "examples"))

import ranking as bench  # noqa: E402

PROBLEM = "application/problem+json"


@pytest.fixture(scope="module")
def cases() -> list[refsim.RefCase]:
    return list(refsim.random_grasps(np.random.default_rng(2026), 40, ve_only=True))


def _answer(body: dict[str, Any], **options: Any) -> dict[str, Any]:
    b = copy.deepcopy(body)
    b["options"] = {**b.get("options", {}), **options}
    return solve_request(b)


def test_scores_are_probabilities_best_first(cases: list[refsim.RefCase]) -> None:
    for case in cases[:20]:
        out = _answer(case.request)
        scores = [c["score"] for c in out["candidates"]]
        assert scores == sorted(scores, reverse=True)
        assert all(0.0 <= p <= 1.0 for p in scores)
        assert math.isclose(sum(scores), 1.0, abs_tol=1e-5), scores
        assert out["determinate"] in (True, False)
        assert all(c["constraints"] in (0, 1, 2, 3) for c in out["candidates"])


def test_one_touch_listed_many_times_counts_once(cases: list[refsim.RefCase]) -> None:
    """Listing a candidate's contacts twice changes no probability (the old score counted
    contacts, so a vertex at a knuckle seen as nine contacts came first)."""
    checked = 0
    for case in cases:
        req = parse_pose_request(case.request)
        found = solve(req.hand, req.objects, req.reading, req.options)
        if len(found.candidates) < 2:
            continue
        state = request_state(req.hand, req.reading, 0.0, "sequential")
        rc = ranking_context(req.hand, req.reading, state.tol, state.geo, state.ctx, "sequential")
        plain, _, _ = rank_candidates(rc, req.objects, found.candidates)
        doubled = [
            dataclasses.replace(c, contacts=c.contacts + c.contacts) if k == 1 else c
            for k, c in enumerate(found.candidates)
        ]
        again, _, _ = rank_candidates(rc, req.objects, doubled)
        assert [(c.pose, c.score) for c in plain] == [(c.pose, c.score) for c in again]
        checked += 1
    assert checked >= 5


def test_a_memory_hit_ranks_as_a_fresh_solve(cases: list[refsim.RefCase]) -> None:
    for case in cases[:15]:
        req = parse_pose_request(case.request)
        options = dataclasses.replace(req.options, mode="memory")
        fresh = solve(req.hand, req.objects, req.reading, options)
        assert fresh.basis is not None
        hit = resolve(req.hand, req.objects, req.reading, options, fresh.basis.triples())
        # the same poses and scores; a hit places few triples, through the plain-float
        # placement, which agrees with the batched one to float rounding
        assert len(hit.candidates) == len(fresh.candidates)
        for h, f in zip(hit.candidates, fresh.candidates, strict=True):
            assert np.allclose(h.pose.as_array(), f.pose.as_array(), rtol=0.0, atol=1e-12)
            assert h.score == pytest.approx(f.score, abs=1e-9)
            assert h.constraints == f.constraints
        assert hit.determinate == fresh.determinate


def test_the_answer_does_not_depend_on_the_order_of_the_triples(
    cases: list[refsim.RefCase],
) -> None:
    """Under noise, poses of one touch seen through several triples are grouped and refined:
    a re-solve of the stored triples, in their order or reversed, answers what the search
    answered (before the canonical order of the placements it did not, for 0.4 % of noisy
    repeats, docs/memory.md)."""
    rng = np.random.default_rng(4)
    grouped = 0
    for case in cases[:14]:
        body = copy.deepcopy(case.request)
        body["joint_angles"] = [
            [float(a + rng.normal(0.0, 1e-3)) for a in row] for row in body["joint_angles"]
        ]
        body["options"] = {"joint_noise": 1e-3, "mode": "memory"}
        req = parse_pose_request(body)
        fresh = solve(req.hand, req.objects, req.reading, req.options)
        if fresh.basis is None:
            continue
        triples = fresh.basis.triples()
        grouped += sum(len(i.triples) > 1 for i in fresh.basis.verified)
        for order in (triples, triples[::-1]):
            hit = resolve(req.hand, req.objects, req.reading, req.options, order)
            assert len(hit.candidates) == len(fresh.candidates)
            for h, f in zip(hit.candidates, fresh.candidates, strict=True):
                assert np.allclose(h.pose.as_array(), f.pose.as_array(), rtol=0.0, atol=1e-12)
                assert h.score == pytest.approx(f.score, abs=1e-9)
    assert grouped >= 6  # poses found through several triples: the case in question


def test_top1_without_and_with_an_honest_prior(cases: list[refsim.RefCase]) -> None:
    """Noise-free reference grasps: the first candidate is the truth in most grasps with no
    prior (the contact-counting score managed 73 % of these 40, measured at 36b4caf), and in
    at least 90 % with a prior of 1 cm / 15 deg whose mean is itself a draw around the truth.

    Exact ties are shared (``bench/ranking.shared_top1``): a grasp whose truth ties with one
    other candidate at p = 0.5 counts a half, whichever of the two the float rounding lists
    first.  Measured 2026-12-25: 33.5 of 40 (83.8 %) without a prior, 39 with one."""
    rng = np.random.default_rng(11)
    top = top_prior = 0.0
    for case in cases:
        out = _answer(case.request)
        top += bench.shared_top1(out, _rank(case, out))
        prior = bench.honest_prior(rng, case.pose)
        out = _answer(case.request, prior=prior)
        top_prior += bench.shared_top1(out, _rank(case, out))
    assert top / len(cases) >= 0.75, top
    assert top_prior / len(cases) >= 0.9, top_prior


def _rank(case: refsim.RefCase, out: dict[str, Any]) -> int | None:
    """The index of the first candidate that stands for the truth (noise-free rule)."""
    for i, c in enumerate(out["candidates"]):
        if stands_for(case.obj, c, case.pose, 1e-6):
            return i
    return None


def _noisy_context(case: refsim.RefCase, sigma: float) -> likelihood.RankingContext:
    req = parse_pose_request(case.request)
    state = request_state(req.hand, req.reading, sigma, "sequential")
    return ranking_context(req.hand, req.reading, state.tol, state.geo, state.ctx, "sequential")


def test_the_readings_misfit_is_taken_where_the_pose_fits_them_best(
    cases: list[refsim.RefCase],
) -> None:
    """Four joints each stopped by one contact, and a pose offset ``dw`` within the
    tolerance that closes all four: the readings fit a pose the candidate stands for, so
    their misfit is small (the candidate's own pose, placed from three of them, leaves the
    fourth open: charging that made the truth's own interpretation lose to worse fits under
    noise).  The fit is a damped least squares, the offset's prior as wide as the distance
    tolerance: an offset ten tolerances away is charged about a hundred in chi^2."""
    rc = _noisy_context(cases[0], 0.003)
    sigma, tol = rc.tol.sigma, rc.tol.distance
    rng = np.random.default_rng(3)
    pose = rng.normal(size=(4, 3))
    joint = np.diag([0.05, 0.04, 0.03, 0.06])
    rates = np.diag(joint)

    def damped(gaps: np.ndarray) -> tuple[float, np.ndarray]:
        a = np.concatenate([pose / rates[:, None] / sigma, np.eye(3) / tol])
        b = np.concatenate([-gaps / rates / sigma, np.zeros(3)])
        step = np.linalg.lstsq(a, b, rcond=None)[0]
        return float(np.sum((a @ step - b) ** 2)), step

    for scale, small in ((0.2, True), (10.0, False)):
        dw = scale * tol * np.array([0.3, -0.5, 0.8])
        rows = likelihood._Rows(-(pose @ dw), pose, joint)
        fitted = likelihood._explaining(rc, rows, [0, 1, 2, 3])
        assert sorted(fitted.chosen) == [0, 1, 2, 3]
        at_the_pose = float(np.sum((rows.gaps / rates) ** 2)) / sigma**2
        chi2, step = damped(rows.gaps)
        assert math.isclose(fitted.chi2, chi2, rel_tol=1e-9)
        np.testing.assert_allclose(fitted.step, step, rtol=1e-9)
        if small:
            assert at_the_pose > 1.0
            assert fitted.chi2 < 0.1 * at_the_pose
        else:  # charged about (10 tolerances)^2, as the offset's prior says
            assert fitted.chi2 > 0.8 * float(dw @ dw) / tol**2 > 50.0


def test_a_contact_no_reading_explains_is_paid_for_under_noise(
    cases: list[refsim.RefCase],
) -> None:
    """Three joints set the pose; a fourth contact, on the palm, is listed too.  The
    readings fit a pose about ``dw`` away; the candidate keeps the share of the pose posterior
    in which that contact's gap (its mean at the fitted pose) is within the tolerance: nearly
    all when it holds exactly there, half when the fit leaves it at the tolerance's edge,
    almost none when the fit opens it three tolerances, and all when the hand's sensing
    reports the palm touching."""
    rc = _noisy_context(cases[0], 0.003)
    tol, sigma = rc.tol.distance, rc.tol.sigma
    rate = tol / (3.0 * sigma)  # the palm contact's gap sd is then a third of the tolerance
    pose = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.6, 0.8, 0.0]])
    joint = np.zeros((4, 3))
    joint[[0, 1, 2], [0, 1, 2]] = rate
    dw = np.array([2e-4, -1e-4, 3e-4])
    features = likelihood._Features(
        np.ones(4, dtype=bool),
        np.array([1, 2, 3, 0], dtype=np.int64),  # the fourth on the palm (body 0)
        np.zeros(4, dtype=np.int64),
        np.arange(4, dtype=np.int64),
    )
    candidate = _a_candidate(cases[0])
    shares = []
    for offset in (0.0, tol, 3.0 * tol):
        gaps = -(pose @ dw) + np.array([0.0, 0.0, 0.0, offset])
        rows = likelihood._Rows(gaps, pose, joint)
        a = likelihood._Analysis(candidate, features, rows, [0, 1, 2, 3], [])
        explained = likelihood._explaining(rc, rows, a.keep)
        assert sorted(explained.chosen) == [0, 1, 2]
        # the damped fit: each direction's offset is 0.9 of dw (data weight 9, prior 1)
        np.testing.assert_allclose(explained.step, 0.9 * dw, rtol=1e-9)
        mean = gaps[3] + pose[3] @ explained.step
        cov = likelihood._pose_covariance(rc, rows, np.eye(3), explained.chosen)
        sd = math.sqrt(float(pose[3] @ cov @ pose[3])) * math.sqrt(2.0)
        expected = 0.5 * (math.erf((tol - mean) / sd) - math.erf((-tol - mean) / sd))
        share = math.exp(likelihood._coincidences(rc, a, explained, cov))
        assert math.isclose(share, expected, rel_tol=1e-6), (share, expected)
        shares.append(share)
        sensed = dataclasses.replace(rc, reading=dataclasses.replace(rc.reading, palm_contact=True))
        assert likelihood._coincidences(sensed, a, explained, cov) == 0.0
    assert shares[0] > 0.99
    assert 0.45 < shares[1] < 0.55
    assert shares[2] < 1e-6


def test_one_peak_placed_twice_is_weighed_once(cases: list[refsim.RefCase]) -> None:
    """Two candidates with the same contacts whose fitted poses lie within one standard
    deviation are one peak: the heavier carries it, the other stays with no mass.  One of
    the same contacts three standard deviations away, and one of other contacts at the same
    pose, keep theirs."""
    candidate = _a_candidate(cases[0])
    obj = parse_pose_request(cases[0].request).objects[0]
    other = dataclasses.replace(candidate, contacts=candidate.contacts[:-1])
    L = parse_pose_request(cases[0].request).hand.scale
    cov = np.diag([1e-6, 4e-6, 9e-6])  # sd 1, 2, 3 mm (metric w)
    base = candidate.pose.as_array()
    empty = likelihood._Features(
        np.zeros(0, dtype=bool), *(np.zeros(0, dtype=np.int64) for _ in range(3))
    )
    rows = likelihood._Rows(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 0)))

    def analysis(c: Any, offset_sd: float, log_mass: float) -> likelihood._Analysis:
        configuration = likelihood._configuration_key(obj, c)[0]
        a = likelihood._Analysis(
            c, empty, rows, [], [], log_mass=log_mass, configuration=configuration
        )
        a.fitted = base + np.array([offset_sd * 1e-3, 0.0, 0.0])
        a.fitted_covariance = cov
        return a

    heavy, near, far = (
        analysis(candidate, 0.0, -1.0),
        analysis(candidate, 0.5, -2.0),
        analysis(candidate, 3.0, -3.0),
    )
    elsewhere = analysis(other, 0.0, -4.0)
    likelihood._weigh_each_peak_once(obj, [near, far, heavy, elsewhere], L)
    assert heavy.log_mass == -1.0
    assert near.log_mass == -math.inf
    assert far.log_mass == -3.0
    assert elsewhere.log_mass == -4.0


def _a_candidate(case: refsim.RefCase) -> Any:
    req = parse_pose_request(case.request)
    return solve(req.hand, req.objects, req.reading, req.options).candidates[0]


def test_noisy_grasps_given_p_over_0_9_are_true_that_often(cases: list[refsim.RefCase]) -> None:
    """Calibration under noise (sigma = 0.003 on every joint, 80 reference grasps): of the
    candidates given p >= 0.9, at least 90 % are the truth.  Measured 2026-12-25: 22 of 22;
    with the misfit taken at the candidate's own pose and coincident contacts free (the
    ranking before), 30 of 36 (83 %)."""
    grasps = refsim.random_grasps(np.random.default_rng(2026), 80, ve_only=True)
    noise = np.random.default_rng(5)
    confident = []
    for case in grasps:
        out = solve_request(bench.noisy_body(case, noise))
        rank = bench.rank_of(case.obj, case.pose, out, True)
        confident += [i == rank for i, c in enumerate(out["candidates"]) if c["score"] >= 0.9]
    assert len(confident) >= 10, confident
    assert sum(confident) / len(confident) >= 0.9, confident


def test_two_contact_grasps_are_not_determinate_and_their_family_holds_the_truth() -> None:
    items = bench.two_contact_grasps(np.random.default_rng(2030), 8)
    assert len(items) == 8
    for body, obj, truth in items:
        out = _answer(body, family_samples=100)
        assert out["determinate"] is False
        families = [c for c in out["candidates"] if c["family"]]
        assert families and all(c["constraints"] < 3 for c in families)
        assert any(bench.stands_for(obj, truth, c, False) for c in families), truth
        for c in families:
            for branch in c["family"]["branches"]:
                assert branch["length"] > 0
                assert math.isclose(float(np.linalg.norm(branch["direction"])), 1.0, rel_tol=1e-6)


def test_a_determinate_grasp_says_so(cases: list[refsim.RefCase]) -> None:
    determinate = [c for c in cases if not c.resting][:10]
    said = sum(_answer(c.request)["determinate"] for c in determinate)
    assert said >= 8  # floating parts held by three stopped contacts


def test_the_best_advice_splits_the_candidates(cases: list[refsim.RefCase]) -> None:
    """Ambiguous grasps: the advice ranked first, applied with the reference simulator,
    leaves fewer candidates in most of them.  The benchmark (bench/ranking.py) measures the
    issue's 90 % target on 77 grasps: 98.7 % with the default ``auto`` and with ``regrasp``;
    here >= 85 % of the few in 40.  Sensing alone cannot split a family whose poses differ
    in what they touch: 83.7 % of 43 in the benchmark, below the target; here >= 60 %."""
    for kind, share in (("auto", 0.85), ("sensing", 0.6), ("regrasp", 0.85)):
        applied = []
        for case in cases:
            out = _answer(case.request, family_samples=20, disambiguation=kind)
            if not out["ambiguous"]:
                assert out["disambiguation"] == []
                continue
            result = bench.apply_advice(case, out)
            if result is not None:
                applied.append(result)
        assert len(applied) >= 5, kind
        fewer = sum(1 <= after < before for _, before, after in applied)
        assert fewer >= share * len(applied), (kind, applied)


def test_auto_advice_simulates_regrasps_only_when_no_sensing_is_likely_to_narrow(
    cases: list[refsim.RefCase],
) -> None:
    """``auto`` (the default) adds the re-grasps exactly when every sensing action's chance
    of leaving fewer candidates is under AUTO_NARROWING, and then ranks as ``regrasp``."""
    seen = {"regrasps added": 0, "sensing kept": 0}
    for case in cases:
        sensing = solve(*_parsed(case, "sensing")).disambiguation
        auto = solve(*_parsed(case, "auto")).disambiguation
        regrasp = solve(*_parsed(case, "regrasp")).disambiguation
        assert not any(a.action == "regrasp_rotated" for a in sensing)
        if sensing and max(narrowing_chance(a) for a in sensing) >= AUTO_NARROWING:
            assert auto == sensing
            seen["sensing kept"] += 1
        else:
            assert auto == regrasp
            seen["regrasps added"] += any(a.action == "regrasp_rotated" for a in auto)
    assert seen["regrasps added"] >= 3 and seen["sensing kept"] >= 3, seen


def test_no_regrasp_is_simulated_past_the_deadline(cases: list[refsim.RefCase]) -> None:
    for case in cases:
        hand, objects, reading, options = _parsed(case, "regrasp")
        answer = solve(hand, objects, reading, options)
        if any(a.action == "regrasp_rotated" for a in answer.disambiguation):
            break
    else:
        pytest.fail("no grasp of the set is advised a re-grasp")
    state = request_state(hand, reading, options.joint_noise, "sequential")
    advice = {
        when: advise(
            hand, objects, reading, state.tol, state.geo, answer.candidates, "regrasp", when
        )
        for when in (math.inf, 0.0)
    }
    assert advice[math.inf] == answer.disambiguation
    assert advice[0.0] and not any(a.action == "regrasp_rotated" for a in advice[0.0])


def test_narrowing_chance_sums_the_outcomes_that_drop_a_candidate() -> None:
    def advice(*outcomes: tuple[str, float, tuple[int, ...]]) -> Advice:
        return Advice("sense_palm_contact", {}, outcomes, 0.0, 0.0)

    assert narrowing_chance(advice(("none", 0.7, (0, 1, 2)), ("touch", 0.3, (0,)))) == 0.3
    assert narrowing_chance(advice(("none", 0.6, (0, 1)), ("touch", 0.4, (2,)))) == 1.0
    assert narrowing_chance(advice(("none", 0.5, (0, 1)), ("touch", 0.5, (0, 1)))) == 0.0


def _parsed(case: refsim.RefCase, kind: str) -> tuple[Any, ...]:
    body = copy.deepcopy(case.request)
    body["options"] = {**body.get("options", {}), "family_samples": 20, "disambiguation": kind}
    req = parse_pose_request(body)
    return req.hand, req.objects, req.reading, req.options


def test_advice_can_be_turned_off(cases: list[refsim.RefCase]) -> None:
    case = next(c for c in cases if _answer(c.request)["ambiguous"])
    assert _answer(case.request)["disambiguation"]
    assert _answer(case.request, disambiguation="none")["disambiguation"] == []


def test_simultaneous_closing_widens_the_prior_by_the_measured_slide() -> None:
    g = GaussianPrior(Pose(0.0, 0.05, 0.2), ((1e-4, 0, 0), (0, 1e-4, 0), (0, 0, 0.07)))
    assert effective_prior(g, "sequential") is g
    wide = effective_prior(g, "simultaneous")
    assert isinstance(wide, GaussianPrior)
    assert np.allclose(wide.mean.as_array(), g.mean.as_array() + SLIDE_MEAN)
    assert np.allclose(np.array(wide.covariance), np.array(g.covariance) + SLIDE_COVARIANCE)
    box = effective_prior(BoxPrior(Pose(-0.01, 0.04, -0.3), Pose(0.01, 0.06, 0.3)), "simultaneous")
    assert isinstance(box, BoxPrior) and box.low.x < -0.01 and box.high.theta > 0.3


GOOD_MEAN = {"x": 0.0, "y": 0.05, "theta": 0.2}
GOOD_COV = [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 0.07]]
BAD_PRIORS = [
    ({"mean": GOOD_MEAN, "covariance": [[1e-4, 0, 0], [0, -1e-4, 0], [0, 0, 0.07]]}, "covariance"),
    (
        {"mean": GOOD_MEAN, "covariance": [[1e-4, 1e-5, 0], [0, 1e-4, 0], [0, 0, 0.07]]},
        "covariance",
    ),
    ({"mean": GOOD_MEAN, "covariance": [[1e-4, 0], [0, 1e-4]]}, "covariance"),
    ({"mean": {"x": 0.0, "y": 0.05}, "covariance": GOOD_COV}, "mean"),
    ({"low": {"x": 0.01, "y": 0.0, "theta": 0.0}, "high": {"x": 0.0, "y": 0.1, "theta": 1.0}}, "x"),
    ({"kind": "cauchy", "mean": GOOD_MEAN}, "prior"),
]


@pytest.mark.parametrize(("prior", "where"), BAD_PRIORS)
def test_a_bad_prior_is_refused_naming_the_field(prior: dict[str, Any], where: str) -> None:
    with pytest.raises(InvalidInputError) as err:
        options_from_dict({"prior": prior})
    assert err.value.field.startswith("options.prior") and where in err.value.field, err.value


def test_a_prior_with_nan_is_refused() -> None:
    with pytest.raises(InvalidInputError) as err:
        options_from_dict({"prior": {"mean": {**GOOD_MEAN, "x": math.nan}, "covariance": GOOD_COV}})
    assert err.value.field == "options.prior.mean.x"


@pytest.fixture(scope="module")
async def stack() -> AsyncIterator[Stack]:
    async with rest_and_grpc() as both:
        yield both


@pytest.mark.anyio
async def test_rest_and_grpc_carry_the_prior_and_refuse_a_bad_one(
    stack: Stack, cases: list[refsim.RefCase]
) -> None:
    case = next(c for c in cases if _answer(c.request)["ambiguous"])
    prior = {"mean": GOOD_MEAN, "covariance": GOOD_COV}
    body = copy.deepcopy(case.request)
    body["options"] = {**body["options"], "prior": prior, "family_samples": 3}
    expected = solve_request(body)
    r = await stack.rest.post("/v1/poses", json=body)
    assert r.status_code == 200, r.text
    rest = r.json()
    via_grpc = await stack.grpc.poses(body)
    for got in (rest, via_grpc):
        assert [c["score"] for c in got["candidates"]] == [
            c["score"] for c in expected["candidates"]
        ]
        assert got["determinate"] == expected["determinate"]
        assert [a["action"] for a in got["disambiguation"]] == [
            a["action"] for a in expected["disambiguation"]
        ]
    bad = copy.deepcopy(body)
    bad["options"]["prior"] = {"mean": GOOD_MEAN, "covariance": [[1, 2, 3], [2, 1, 0], [3, 0, 1]]}
    r = await stack.rest.post("/v1/poses", json=bad)
    assert r.status_code == 422 and r.headers["content-type"].startswith(PROBLEM), r.text
    assert r.json()["field"] == "options.prior.covariance"
    with pytest.raises(GrasposeClientError) as err:
        await stack.grpc.poses(bad)
    assert err.value.code == "INVALID_ARGUMENT" and "options.prior.covariance" in str(err.value)
    bad["options"]["prior"] = {"mean": {**GOOD_MEAN, "x": math.nan}, "covariance": GOOD_COV}
    with pytest.raises(GrasposeClientError) as err:
        await stack.grpc.poses(bad)
    assert err.value.code == "INVALID_ARGUMENT" and "options.prior.mean.x" in str(err.value)


def test_the_client_and_the_cli_say_when_not_to_act(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from graspose_client import act_on, summary

    from graspose.cli import main as cli_main

    body, _obj, _truth = bench.two_contact_grasps(np.random.default_rng(2030), 1)[0]
    loose = solve_request(body)
    assert act_on(loose) is None and "does NOT fix the pose" in summary(loose)
    case = next(iter(refsim.random_grasps(np.random.default_rng(3), 1, ve_only=True)))
    fixed = solve_request(case.request)
    if fixed["determinate"] and fixed["candidates"][0]["score"] >= 0.9:
        assert act_on(fixed) == fixed["candidates"][0]
    assert act_on({**fixed, "determinate": True, "candidates": []}) is None
    path = tmp_path / "req.json"
    path.write_text(json.dumps(body))
    assert cli_main(["solve", str(path), "--summary"]) == 0
    out = capsys.readouterr().out
    assert "does NOT fix the pose" in out and "family:" in out and "p=" in out


def test_a_family_ends_at_the_truth_and_its_samples_reproduce_the_reading() -> None:
    """A noise-free reference grasp whose true pose ends a family of consistent poses: the
    answer holds the truth as a branch end, and every pose sampled along a family keeps the
    reading (the samples once lay on chords between traced points, off the curve: 6 of 8 were
    refuted).  The solver's zero-noise verification accepts every sample, and the reference
    simulator each one that the part does not press into the hand by more than the solver's
    float floor (the reference allows 1e-9 m, the floor here is 4.4e-9 m)."""
    from graspose.core.solver.verify import verify_poses

    data = json.loads((ROOT / "tests" / "data" / "family_end_truth.json").read_text())
    body, truth = data["request"], tuple(data["truth"])
    obj = body["objects"][0]
    out = _answer(body, family_samples=12)
    assert any(stands_for(obj, c, truth, 1e-6) for c in out["candidates"])
    request = parse_pose_request(body)
    state = request_state(request.hand, request.reading, 0.0, "sequential")
    vertices = request.objects[0].vertex_array
    families = [c for c in out["candidates"] if c["family"]]
    assert len(families) >= 3
    refuted = 0
    for c in families:
        samples = np.array([(s["x"], s["y"], s["theta"]) for s in c["family"]["samples"]])
        assert samples.shape == (12, 3)
        assert verify_poses(state.ctx, vertices, samples).all()
        for s in samples:
            if refsim.consistent(
                body["hand"], obj, tuple(s), body["joint_angles"], body["torque_flags"]
            ):
                continue
            refuted += 1
            depth = refsim.max_penetration(body["hand"], obj, tuple(s), body["joint_angles"])
            assert depth <= state.tol.distance, (s, depth)
    assert refuted <= 2


def test_the_oracle_benchmark_weighs_readings_by_the_simulator(
    cases: list[refsim.RefCase],
) -> None:
    """``bench/ranking_oracle.py``'s likelihood: the true pose explains its own noise-free
    reading with the Gaussian's peak density, a pose 2 mm off far less, and a reading with
    a flag flipped not at all; its posterior puts a clear grasp's truth first."""
    import ranking_oracle as oracle

    case = next(c for c in cases if not c.resting)
    hand, part = hand_from_dict(case.hand, "hand"), object_from_dict(case.obj, "object")
    angles = np.concatenate([np.asarray(r, dtype=float) for r in case.grasp.joint_angles])
    flags = [list(r) for r in case.grasp.torque_flags]
    x, y, theta = case.pose
    poses = np.array([[x, y, theta], [x + 0.002, y, theta]])
    peak = -angles.size * math.log(math.sqrt(2 * math.pi) * bench.SIGMA)
    here, off = oracle.log_likelihood(hand, part, poses, angles, flags)
    assert here == pytest.approx(peak, abs=1e-3) and off < peak - 10
    flipped = [list(r) for r in flags]
    flipped[0][0] = not flipped[0][0]
    assert oracle.log_likelihood(hand, part, poses[:1], angles, flipped)[0] == -math.inf

    body = bench.noisy_body(case, np.random.default_rng(3))
    prior = bench.honest_prior(np.random.default_rng(4), case.pose)
    out = _answer(body, prior=prior, disambiguation="none")
    args = argparse.Namespace(max_candidates=6, samples=60, widen=2.0)
    shares = oracle.posterior_shares(case, body, out, prior, args, np.random.default_rng(5))
    assert shares is not None and all(0.0 <= s <= 1.0 for s in shares)
    best = int(np.argmax(shares))
    assert bench.stands_for(case.obj, case.pose, out["candidates"][best], True), shares
