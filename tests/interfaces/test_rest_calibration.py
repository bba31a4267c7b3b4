"""POST /v1/calibrations and /v1/orientations in process (httpx + ASGITransport)."""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Any

import httpx
import numpy as np
import pytest

from graspose.app.settings import Settings
from graspose.core.calibration.wrench_sim import simulate_wrenches
from graspose.rest import create_app
from graspose.wire_json import calibrate_dict, fit_orientation_dict

pytestmark = pytest.mark.anyio
PROBLEM = "application/problem+json"
ERRORS = np.array([[0.1, -0.05, 0.0], [0.02, 0.08, -0.03], [-0.06, 0.01, 0.04]])


@pytest.fixture(scope="module")
async def client() -> AsyncIterator[httpx.AsyncClient]:
    app = create_app(Settings(), warm_pool=False)
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://graspose") as c:
            yield c


def problem(r: httpx.Response, status: int, field: str) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body: dict[str, Any] = r.json()
    assert body["field"] == field, body
    return body


async def test_calibration_recovers_the_errors_and_equals_the_core(
    client: httpx.AsyncClient,
) -> None:
    request, truth = simulate_wrenches(3, 30, tip_errors=ERRORS, weight_known=False, seed=3)
    r = await client.post("/v1/calibrations", json=request)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body == calibrate_dict(request)
    assert body["converged"] is True
    assert body["weight"] == pytest.approx(truth.weight, rel=1e-9)
    got = np.array([c["rotation_vector"] for c in body["corrections"]])
    np.testing.assert_allclose(got, truth.gauged_corrections, atol=1e-6)
    for c in body["corrections"]:
        assert len(c["quaternion"]) == 4 and len(c["euler_zyx"]) == 3


@pytest.mark.parametrize("method", ["linear", "iterated"])
async def test_other_methods_and_known_weight(client: httpx.AsyncClient, method: str) -> None:
    request, _ = simulate_wrenches(3, 20, tip_errors=ERRORS * 0.1, seed=5)
    request = {**request, "method": method, "weight": 100.0}
    r = await client.post("/v1/calibrations", json=request)
    assert r.status_code == 200, r.text
    assert r.json()["method"] == method
    assert r.json()["weight"] == 100.0


async def test_bad_samples_name_the_field(client: httpx.AsyncClient) -> None:
    request, _ = simulate_wrenches(3, 6, seed=1)
    bad = [dict(s) for s in request["samples"]]
    bad[2] = {"forces": [[1.0, 2.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]}
    r = await client.post("/v1/calibrations", json={"samples": bad})
    assert "non-ragged" in problem(r, 422, "samples[2].forces")["detail"]
    # tip count changing mid-batch
    bad[2] = {"forces": [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]}
    r = await client.post("/v1/calibrations", json={"samples": bad})
    assert problem(r, 422, "samples[2].forces")["type"].endswith("invalid-input")
    r = await client.post("/v1/calibrations", json={"samples": []})
    problem(r, 422, "samples")
    r = await client.post("/v1/calibrations", json={**request, "method": "newton"})
    problem(r, 422, "method")
    r = await client.post("/v1/calibrations", json={**request, "weight": -1.0})
    problem(r, 422, "weight")
    one_orientation = {"samples": [request["samples"][0]] * 5, "frame": "world"}
    r = await client.post("/v1/calibrations", json=one_orientation)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith(PROBLEM)


async def test_orientation(client: httpx.AsyncClient) -> None:
    from scipy.spatial.transform import Rotation

    model = [*np.eye(3).tolist(), [0.6, 0.8, 0.0]]
    rot = Rotation.from_rotvec([0.2, -0.1, 0.3])
    measured = rot.apply(model).tolist()
    body = {"measured_normals": measured, "model_normals": model}
    r = await client.post("/v1/orientations", json=body)
    assert r.status_code == 200, r.text
    assert r.json() == fit_orientation_dict(body)
    np.testing.assert_allclose(r.json()["rotation_vector"], [0.2, -0.1, 0.3], atol=1e-9)
    r = await client.post("/v1/orientations", json={**body, "model_normals": model[:2]})
    problem(r, 422, "model_normals")
    planar = {"measured_normals": measured[:3], "model_normals": [[1, 0, 0], [0, 1, 0], [1, 1, 0]]}
    r = await client.post("/v1/orientations", json=planar)
    problem(r, 422, "model_normals")
