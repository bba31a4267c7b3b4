"""Memory hits, and re-grasps a little off, against a fresh solve of the same reading.

An entry is the answer of one exact reading: a hit re-solves its triples (every triple of
every verified pose) for that reading and is served only when exactly the stored contact
configurations verify again (``docs/memory.md``, "The on-demand memory").  A re-grasp a
little off is another reading: it is solved, never answered from a neighbour's entry.  Here
the re-grasps come from the independent reference simulator (:mod:`support.refsim`); each is
sent twice in ``mode: memory`` and the second answer, a hit, is compared with the first, a
fresh solve.  The rule itself is tested on its own.

``bench/memory_equivalence.py`` runs the same comparison at full size, under noise too.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from typing import Any

import httpx
import numpy as np
import pytest

from graspose.app.memory import hand_fingerprint, holds
from graspose.app.settings import Settings
from graspose.core.model import (
    AnswerBasis,
    Contact,
    Interpretation,
    SolveResult,
    SolveStats,
    canonical_contacts,
)
from graspose.core.solver.search import solve
from graspose.rest import create_app
from graspose.wire_json import object_from_dict, parse_pose_request
from support import refsim
from support.neighbours import body_for, check_hit, neighbour_grasps, pose_tolerance

STRATEGIES = ("sequential", "simultaneous")
SHIFTS = (0.0001, 0.0003)
NOISE = 1e-6


@pytest.fixture(scope="module")
def cases() -> list[refsim.RefCase]:
    return list(refsim.random_grasps(np.random.default_rng(20261219), 32))


# ------------------------------------------------------------------ the rule, on its own

A = Contact("vertex_on_link", vertex=0, finger=0, link=1, face="inner")
B = Contact("vertex_on_link", vertex=1, finger=1, link=1, face="inner")
C = Contact("vertex_on_palm", vertex=2, face="inner")
D = Contact("vertex_on_link", vertex=3, finger=1, link=0, face="inner")


def _basis(*configurations: frozenset[Contact]) -> AnswerBasis:
    return AnswerBasis(tuple(Interpretation("part", k, ((A, B, C),)) for k in configurations))


def _result(basis: AnswerBasis | None, n: int = 1) -> SolveResult:
    return SolveResult(candidates=[object()] * n, complete=True, stats=SolveStats(), basis=basis)  # type: ignore[list-item]


@pytest.mark.parametrize(
    ("now", "served"),
    [
        ((frozenset({A, B, C}), frozenset({A, B, D})), True),  # the same configurations
        ((frozenset({A, B, C}),), False),  # a stored pose no longer verifies
        ((frozenset({A, B, C}), frozenset({A, B, D}), frozenset({B, C, D})), False),  # a new one
        ((frozenset({A, B, C}), frozenset({A, B, C, D})), False),  # a pose gained a contact
        ((frozenset({A, B, D}), frozenset({A, B, D})), False),  # counted as a multiset
    ],
)
def test_a_hit_is_served_only_when_the_same_configurations_verify(
    now: tuple[frozenset[Contact], ...], served: bool
) -> None:
    stored = _basis(frozenset({A, B, C}), frozenset({A, B, D}))
    assert holds(stored, _result(_basis(*now), len(now))) is served


@pytest.mark.parametrize(
    ("vertices", "shift"),
    [
        ([[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]], 1),  # square
        ([[0.0, 0.0], [0.04, 0.0], [0.04, 0.02], [0.0, 0.02]], 2),  # rectangle
        ([[0.0, 0.0], [0.03, 0.0], [0.0, 0.02]], 3),  # no symmetry
    ],
)
def test_symmetric_images_of_a_pose_are_one_configuration(
    vertices: list[list[float]], shift: int
) -> None:
    part = object_from_dict({"id": "part", "vertices": vertices})
    assert part.symmetry_shift == shift
    n = len(vertices)
    touch = frozenset(
        {
            Contact("vertex_on_link", vertex=0, finger=0, link=1, face="inner"),
            Contact("link_point_on_edge", edge=1, finger=1, link=1, end="distal"),
        }
    )
    for k in range(n):  # the same touch through vertices k further on
        image = frozenset(
            dataclasses.replace(
                c,
                vertex=None if c.vertex is None else (c.vertex + k) % n,
                edge=None if c.edge is None else (c.edge + k) % n,
            )
            for c in touch
        )
        same = canonical_contacts(image, n, shift) == canonical_contacts(touch, n, shift)
        assert same is (k % shift == 0)


def test_an_empty_answer_is_served_only_for_an_empty_entry() -> None:
    stored = _basis(frozenset({A, B, C}))
    assert not holds(stored, _result(_basis(), 0))
    assert not holds(stored, _result(None))
    assert holds(_basis(), _result(_basis(), 0))  # a proven empty answer, re-solved
    assert not holds(_basis(), _result(_basis(frozenset({A, B, C}))))


def test_memory_mode_answers_as_exact_and_keeps_the_basis(cases: list[refsim.RefCase]) -> None:
    for case in cases[:12]:
        req = parse_pose_request(case.request)
        exact = solve(
            req.hand, req.objects, req.reading, dataclasses.replace(req.options, mode="exact")
        )
        memory = solve(
            req.hand, req.objects, req.reading, dataclasses.replace(req.options, mode="memory")
        )
        assert [c.pose for c in memory.candidates] == [c.pose for c in exact.candidates]
        assert exact.basis is None and memory.basis is not None
        # every answered pose rests on the basis (which also holds the poses that ranking
        # merged into another candidate's family: the same family reached from its other end)
        configs = Counter((c.object_id, frozenset(c.contacts)) for c in memory.candidates)
        assert not configs - memory.basis.configurations()
        assert len(memory.basis.verified) >= len(memory.candidates)
        assert all(c.triple in c.members for c in memory.candidates)


# ------------------------------------------------------------------ neighbours, end to end


async def post(client: httpx.AsyncClient, body: dict[str, Any]) -> dict[str, Any]:
    r = await client.post("/v1/poses", json=body)
    assert r.status_code == 200, r.text
    out: dict[str, Any] = r.json()
    return out


@pytest.mark.anyio
async def test_re_grasps_a_little_off_answer_as_a_fresh_solve(cases: list[refsim.RefCase]) -> None:
    """Issue 17: 300 and more neighbour pairs.  The neighbour's reading is solved (never
    answered from the stored grasp's entry); sent again, it is a hit, and the hit's
    candidates are that fresh solve's, the truth among them whenever the fresh solve has it."""
    rng = np.random.default_rng(7)
    pairs = hits = 0
    # no answers kept in process: every repeat is the shared store's entry, re-solved
    app = create_app(Settings(memory_local_answers=0))
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as client:
            for i, case in enumerate(cases):
                fp = hand_fingerprint(parse_pose_request(case.request).hand)
                tol = pose_tolerance(case.request, NOISE)
                for closing in STRATEGIES:
                    for shift in SHIFTS:
                        assert (await client.delete(f"/v1/memory/hands/{fp}")).status_code == 200
                        q0, f0 = case.grasp.joint_angles, case.grasp.torque_flags
                        await post(client, body_for(case.request, q0, f0, "memory", closing, NOISE))
                        for npose, ng in neighbour_grasps(rng, case, shift, 3):
                            pairs += 1
                            where = f"case {i}, {closing}, shift {shift}"
                            body = body_for(
                                case.request,
                                ng.joint_angles,
                                ng.torque_flags,
                                "memory",
                                closing,
                                NOISE,
                            )
                            first = await post(client, body)
                            assert first["source"] == "solver", where
                            again = await post(client, body)
                            assert again["source"] == "memory", where
                            hits += 1
                            # ``first`` is the fresh solve (in mode memory, which answers as
                            # exact does: test_memory_mode_answers_as_exact_and_keeps_the_basis)
                            assert again["complete"] == first["complete"], where
                            check_hit(
                                case.obj,
                                again["candidates"],
                                first["candidates"],
                                npose,
                                tol,
                                where,
                            )
    print(f"pairs {pairs}, hits {hits}")
    assert pairs >= 300, pairs  # issue 17: at least 300 neighbour pairs in the suite
    assert hits == pairs
