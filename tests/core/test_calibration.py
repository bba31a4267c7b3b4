"""Fingertip frame self-calibration: recovery, uncertainty, observability, validation."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspose.core.calibration import fit as cal
from graspose.core.calibration.fit import (
    GAUGE_HAND,
    GAUGE_WORLD,
    GRAVITY,
    apply_gauge,
    calibrate,
)
from graspose.core.calibration.wrench_sim import random_tip_errors, simulate_wrenches
from graspose.core.errors import InvalidInputError
from graspose.wire_json import (
    accumulator_from_dict,
    add_sample,
    calibrate_dict,
    calibration_request_from_dict,
)
from graspose.wire_json import calibration as calibration_json
from support.thesis import THESIS

WEIGHT = 100.0


def angle_errors(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Geodesic angle (T,) between estimated and true corrections (rad)."""
    delta = Rotation.from_rotvec(estimate) * Rotation.from_rotvec(truth).inv()
    return np.asarray(delta.magnitude())


def simulate(magnitude: float = 0.3, seed: int = 0, **kwargs: Any) -> tuple[dict[str, Any], Any]:
    errors = random_tip_errors(kwargs.pop("n_tips", 3), magnitude, np.random.default_rng(seed))
    defaults: dict[str, Any] = {"noise": 0.0, "bias": 0.0, "frame": "world"}
    defaults.update(kwargs)
    noise, bias, frame = defaults.pop("noise"), defaults.pop("bias"), defaults.pop("frame")
    n_samples = defaults.pop("n_samples", 50)
    return simulate_wrenches(
        errors.shape[0], n_samples, WEIGHT, errors, noise, bias, frame, seed, **defaults
    )


# --------------------------------------------------------------------------- noise-free recovery


@pytest.mark.parametrize("frame", ["world", "hand"])
@pytest.mark.parametrize("weight_known", [True, False])
@pytest.mark.parametrize("method", ["lm", "iterated"])
def test_recovers_corrections_noise_free(frame: str, weight_known: bool, method: str) -> None:
    request, truth = simulate(0.3, seed=4, frame=frame, weight_known=weight_known, method=method)
    result = calibrate(calibration_request_from_dict(request))
    assert result.converged
    assert np.max(angle_errors(result.rotation_vectors, truth.gauged_corrections)) <= 1e-3
    assert np.max(np.abs(result.rotation_vectors - truth.gauged_corrections)) <= 1e-3
    assert result.weight == pytest.approx(WEIGHT, rel=1e-6)
    assert result.residual_rms < 1e-6
    assert result.gauge == (GAUGE_WORLD if frame == "world" else GAUGE_HAND)


def test_world_gauge_fixes_tip0_rotation_about_z() -> None:
    request, truth = simulate(0.4, seed=2, weight_known=False)
    result = calibrate(calibration_request_from_dict(request))
    assert result.rotation_vectors[0, 2] == 0.0
    assert result.rotation_vector_std[0, 2] == 0.0
    # The raw truth is NOT in the gauge, only its gauged copy is; the two differ by a z turn.
    assert abs(truth.corrections[0, 2]) > 1e-3
    assert truth.gauged_corrections[0, 2] == pytest.approx(0.0, abs=1e-12)
    turn = (
        Rotation.from_rotvec(truth.gauged_corrections)
        * Rotation.from_rotvec(truth.corrections).inv()
    )
    axes = turn.as_rotvec()
    assert np.allclose(axes[:, :2], 0.0, atol=1e-12)
    assert np.allclose(axes[:, 2], axes[0, 2])


def test_common_z_turn_is_unobservable_and_gauge_is_idempotent() -> None:
    request, truth = simulate(0.3, seed=7)
    forces = calibration_request_from_dict(request).forces
    turned = Rotation.from_rotvec([0.0, 0.0, 0.7]) * Rotation.from_rotvec(truth.corrections)
    sums_truth = np.einsum(
        "tab,stb->sa", Rotation.from_rotvec(truth.corrections).as_matrix(), forces
    )
    sums_turned = np.einsum("tab,stb->sa", turned.as_matrix(), forces)
    down = np.array([0.0, 0.0, -WEIGHT])
    assert np.allclose(sums_truth, down, atol=1e-9)
    assert np.allclose(sums_turned, down, atol=1e-9)
    assert np.allclose(apply_gauge(turned.as_rotvec()), truth.gauged_corrections, atol=1e-12)
    assert np.allclose(apply_gauge(truth.gauged_corrections), truth.gauged_corrections)


def test_analytic_jacobian_matches_finite_differences() -> None:
    request, _ = simulate(0.5, seed=3, frame="hand", weight_known=False)
    prob = cal._problem(calibration_request_from_dict(request))
    rng = np.random.default_rng(0)
    rotvecs = rng.normal(scale=0.4, size=(3, 3))
    x = cal._pack(rotvecs, 90.0, prob)

    def fun(x: np.ndarray) -> np.ndarray:
        r, w = cal._unpack(x, prob)
        q = cal._corrected(Rotation.from_rotvec(r).as_matrix(), prob)
        return cal._residual_of(q, w, prob).reshape(-1)

    q = cal._corrected(Rotation.from_rotvec(rotvecs).as_matrix(), prob)
    J = cal._design(q, prob, cal.left_jacobian(rotvecs))
    h = 1e-6
    J_fd = np.stack([(fun(x + h * e) - fun(x - h * e)) / (2 * h) for e in np.eye(x.size)], axis=1)
    assert np.allclose(J, J_fd, rtol=1e-6, atol=1e-5)


# --------------------------------------------------------------------------- uncertainty


def test_errors_lie_within_the_predicted_standard_errors() -> None:
    z_rot: list[float] = []
    z_weight: list[float] = []
    for seed in range(30):
        request, truth = simulate(0.3, seed=seed, noise=0.1, weight_known=False)
        result = calibrate(calibration_request_from_dict(request))
        assert result.converged
        diff = (result.rotation_vectors - truth.gauged_corrections).ravel()
        std = result.rotation_vector_std.ravel()
        z_rot.extend((diff[std > 0] / std[std > 0]).tolist())
        assert result.weight_std is not None
        z_weight.append((result.weight - WEIGHT) / result.weight_std)
    z = np.abs(z_rot)
    assert np.mean(z < 3.0) >= 0.95  # Gaussian: 99.7 %
    assert np.mean(z < 4.0) >= 0.99
    assert np.mean(np.abs(z_weight) < 3.0) >= 0.9
    # ... and the standard errors are not grossly inflated either (Gaussian median |z| 0.67).
    assert 0.4 < float(np.median(z)) < 1.2


def test_standard_errors_shrink_with_more_samples() -> None:
    stds = []
    for n in (20, 80):
        request, _ = simulate(0.2, seed=11, noise=0.05, n_samples=n)
        stds.append(np.max(calibrate(calibration_request_from_dict(request)).rotation_vector_std))
    assert stds[1] < 0.75 * stds[0]


# --------------------------------------------------------------------------- methods


@pytest.mark.parametrize("magnitude", [0.01, 0.05])
def test_linear_agrees_with_lm_for_small_errors(magnitude: float) -> None:
    gaps = []
    for seed in range(8):
        request, truth = simulate(magnitude, seed=seed, weight_known=False)
        lm = calibrate(calibration_request_from_dict(request))
        assert np.max(angle_errors(lm.rotation_vectors, truth.gauged_corrections)) < 1e-9
        request["method"] = "linear"
        linear = calibrate(calibration_request_from_dict(request))
        gaps.append(float(np.max(angle_errors(linear.rotation_vectors, lm.rotation_vectors))))
        assert linear.weight == pytest.approx(lm.weight, rel=1e-2)
    # the small-angle error is second order: a few percent of the correction at these sizes
    assert np.median(gaps) <= 0.05 * magnitude
    assert np.max(gaps) <= 0.5 * magnitude


def test_linear_error_is_second_order() -> None:
    gaps = []
    for magnitude in (0.002, 0.02):
        request, _ = simulate(magnitude, seed=2, weight_known=False, method="linear")
        linear = calibrate(calibration_request_from_dict(request))
        request["method"] = "lm"
        lm = calibrate(calibration_request_from_dict(request))
        gaps.append(float(np.max(angle_errors(linear.rotation_vectors, lm.rotation_vectors))))
    assert 30.0 < gaps[1] / gaps[0] < 300.0  # ten times the error, ~100 times the gap


def test_linear_breaks_down_for_large_errors_but_iterated_converges() -> None:
    request, truth = simulate(1.0, seed=5, weight_known=False, method="linear")
    linear = calibrate(calibration_request_from_dict(request))
    assert np.max(angle_errors(linear.rotation_vectors, truth.gauged_corrections)) > 0.1
    request["method"] = "iterated"
    iterated = calibrate(calibration_request_from_dict(request))
    assert iterated.converged
    assert 1 < iterated.iterations < 50
    assert np.max(angle_errors(iterated.rotation_vectors, truth.gauged_corrections)) < 1e-6


def test_iterated_and_lm_agree_with_noise() -> None:
    request, _ = simulate(0.3, seed=8, noise=0.1, frame="world", weight_known=False)
    lm = calibrate(calibration_request_from_dict(request))
    request["method"] = "iterated"
    it = calibrate(calibration_request_from_dict(request))
    assert np.max(angle_errors(lm.rotation_vectors, it.rotation_vectors)) < 1e-6
    assert lm.weight == pytest.approx(it.weight, rel=1e-8)


@pytest.mark.parametrize("loss", ["soft_l1", "huber"])
def test_robust_loss_handles_gross_outliers(loss: str) -> None:
    request, truth = simulate(0.3, seed=9, noise=0.01, weight_known=False)
    clean = calibrate(calibration_request_from_dict(request))
    clean_error = float(np.max(angle_errors(clean.rotation_vectors, truth.gauged_corrections)))
    rng = np.random.default_rng(1)
    for k in (3, 17, 30, 41):  # 4 of 50 samples get a 300 N kick on one tip
        forces = np.asarray(request["samples"][k]["forces"])
        forces[k % 3] += rng.normal(size=3) * 300.0
        request["samples"][k]["forces"] = forces.tolist()
    plain = calibrate(calibration_request_from_dict(request))
    plain_error = float(np.max(angle_errors(plain.rotation_vectors, truth.gauged_corrections)))
    request["loss"] = loss
    robust = calibrate(calibration_request_from_dict(request))
    robust_error = float(np.max(angle_errors(robust.rotation_vectors, truth.gauged_corrections)))
    assert plain_error > 0.1
    assert robust_error < 1.5 * clean_error + 0.002  # about as good as without outliers
    assert robust_error < plain_error / 5
    assert robust.weight == pytest.approx(WEIGHT, rel=0.01)
    assert np.argsort(robust.residuals)[-4:].tolist() == sorted(
        [3, 17, 30, 41], key=lambda k: robust.residuals[k]
    )


def test_initial_guess_is_used() -> None:
    request, truth = simulate(1.4, seed=3)
    parsed = calibration_request_from_dict(request)
    warm = calibrate(parsed, initial=truth.corrections + 0.01)
    cold = calibrate(parsed)
    assert np.max(angle_errors(warm.rotation_vectors, truth.gauged_corrections)) < 1e-9
    assert warm.iterations <= cold.iterations


# --------------------------------------------------------------------------- tip weight, raw


def test_raw_readings_with_tip_self_weight() -> None:
    masses = [0.02, 0.03, 0.016]
    request, truth = simulate(0.3, seed=6, raw=True, tip_masses=masses, weight_known=True)
    assert "raw_forces" in request["samples"][0] and "forces" not in request["samples"][0]
    result = calibrate(calibration_request_from_dict(request))
    assert np.max(angle_errors(result.rotation_vectors, truth.gauged_corrections)) < 1e-6
    # Without compensation the known-weight solve cannot reach a zero residual ...
    uncompensated = copy.deepcopy(request)
    del uncompensated["tip_masses"]
    bad = calibrate(calibration_request_from_dict(uncompensated))
    assert bad.residual_rms > 1e3 * max(result.residual_rms, 1e-9)
    # ... and with the weight unknown it reports the tips' weight as part of the object's.
    uncompensated["weight"] = None
    lumped = calibrate(calibration_request_from_dict(uncompensated))
    assert lumped.weight == pytest.approx(WEIGHT + GRAVITY * sum(masses), rel=1e-8)


def test_correct_applies_the_corrections() -> None:
    for frame in ("world", "hand"):
        request, _ = simulate(0.3, seed=1, frame=frame)
        parsed = calibration_request_from_dict(request)
        result = calibrate(parsed)
        hand = parsed.hand_rotations if frame == "hand" else None
        corrected = result.correct(parsed.forces, hand)
        assert np.allclose(corrected.sum(axis=1), [0.0, 0.0, -WEIGHT], atol=1e-6)


# --------------------------------------------------------------------------- observability


def test_rejects_one_orientation_in_hand_frame() -> None:
    request, _ = simulate(0.3, seed=0, frame="hand", spread=0.0, noise=0.05)
    with pytest.raises(InvalidInputError) as info:
        calibrate(calibration_request_from_dict(request))
    assert info.value.field == "samples[*].hand_rotation"


def test_rejects_hand_turned_only_about_the_vertical() -> None:
    request, _ = simulate(0.3, seed=0, frame="hand", noise=0.05)
    about_z = Rotation.from_rotvec(np.outer(np.linspace(0, 3, 50), [0, 0, 1])).as_matrix()
    base = np.asarray(request["samples"][0]["hand_rotation"])
    for k, sample in enumerate(request["samples"]):
        sample["hand_rotation"] = (about_z[k] @ base).tolist()
    with pytest.raises(InvalidInputError) as info:
        calibrate(calibration_request_from_dict(request))
    assert info.value.field == "samples[*].hand_rotation"


def test_rejects_one_orientation_in_world_frame() -> None:
    request, _ = simulate(0.3, seed=0, frame="world", spread=0.0, noise=0.05)
    with pytest.raises(InvalidInputError) as info:
        calibrate(calibration_request_from_dict(request))
    assert info.value.field == "samples[*].hand_rotation"
    # without hand rotations the rank of the Jacobian tells (exactly, for exact data) ...
    request, _ = simulate(0.3, seed=0, spread=0.0, hand_rotations=False)
    with pytest.raises(InvalidInputError) as info:
        calibrate(calibration_request_from_dict(request))
    assert info.value.field == "samples"
    assert "determine only" in info.value.message
    # ... and for noisy data the result says the weakest combination is noise
    request, _ = simulate(0.3, seed=0, spread=0.0, hand_rotations=False, noise=0.05)
    result = calibrate(calibration_request_from_dict(request))
    assert result.information_ratio < 1.0
    assert any("noise floor" in w for w in result.warnings)
    good = calibrate(calibration_request_from_dict(simulate(0.3, seed=0, noise=0.05)[0]))
    assert good.information_ratio > 1.5 and good.warnings == ()


@pytest.mark.parametrize(("weight_known", "needed"), [(True, 3), (False, 3)])
def test_rejects_too_few_samples(weight_known: bool, needed: int) -> None:
    request, _ = simulate(0.3, seed=0, weight_known=weight_known, n_samples=needed - 1)
    with pytest.raises(InvalidInputError) as info:
        calibrate(calibration_request_from_dict(request))
    assert info.value.field == "samples"
    assert f"at least {needed} samples" in info.value.message
    request, _ = simulate(0.3, seed=0, weight_known=weight_known, n_samples=needed)
    assert calibrate(calibration_request_from_dict(request)).converged


def test_rejects_a_tip_without_force() -> None:
    request, _ = simulate(0.3, seed=0)
    for sample in request["samples"]:
        sample["forces"][1] = [0.0, 0.0, 0.0]
    with pytest.raises(InvalidInputError) as info:
        calibrate(calibration_request_from_dict(request))
    assert info.value.field == "samples[*].forces[1]"


def test_hand_frame_reports_the_lever_arm_direction() -> None:
    """Forces alone cannot see tips turning about their lever arms (a finding, not a wish)."""
    request, truth = simulate(0.3, seed=12, frame="hand")
    result = calibrate(calibration_request_from_dict(request))
    lever = truth.contacts.ravel() / np.linalg.norm(truth.contacts)
    # at the solution the weak direction is every tip turning about its lever arm
    assert result.condition < 1e-6
    assert abs(float(result.weakest_direction.ravel() @ lever)) > 0.99
    assert any("lever arm" in w for w in result.warnings)
    world = calibrate(calibration_request_from_dict(simulate(0.3, seed=12)[0]))
    assert world.condition > 1e-2
    assert world.warnings == ()


# --------------------------------------------------------------------------- wire shape


def test_response_shape_and_json() -> None:
    request, _ = simulate(0.3, seed=0, noise=0.02, weight_known=False)
    response = calibrate_dict(request)
    text = json.dumps(response, allow_nan=False)
    assert json.loads(text) == response
    assert set(response) >= {
        "corrections",
        "weight",
        "residual_rms",
        "residuals",
        "standard_errors",
        "converged",
        "iterations",
        "gauge",
        "method",
        "frame",
    }
    assert len(response["corrections"]) == 3 and len(response["residuals"]) == 50
    for item in response["corrections"]:
        q = np.asarray(item["quaternion"])
        assert q.shape == (4,) and q[3] >= 0 and math.isclose(np.linalg.norm(q), 1.0)
        by_quat = Rotation.from_quat(q)
        assert np.allclose(by_quat.as_rotvec(), item["rotation_vector"], atol=1e-12)
        by_euler = Rotation.from_euler("ZYX", item["euler_zyx"])
        assert (by_euler * by_quat.inv()).magnitude() < 1e-12
    se = response["standard_errors"]
    assert np.asarray(se["rotation_vector"]).shape == (3, 3) and se["weight"] > 0


def test_exactly_determined_problem_has_null_standard_errors() -> None:
    request, _ = simulate(0.1, seed=0, weight_known=False, n_samples=3)
    response = calibrate_dict(request)  # 9 equations, 9 unknowns
    json.dumps(response, allow_nan=False)
    assert response["standard_errors"]["weight"] is None


# --------------------------------------------------------------------------- validation


def _base() -> dict[str, Any]:
    return simulate(0.2, seed=0, n_samples=6)[0]


def _set(path: list[Any], value: Any) -> Any:
    def mutate(data: dict[str, Any]) -> None:
        target: Any = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return mutate


def _rotation_sample(data: dict[str, Any]) -> None:
    data["frame"] = "hand"
    for s in data["samples"]:
        s["hand_rotation"] = np.eye(3).tolist()
    data["samples"][2]["hand_rotation"] = [[1, 0, 0], [0, 2, 0], [0, 0, 1]]


def _raw_without_rotations(data: dict[str, Any]) -> None:
    data["samples"][0]["raw_forces"] = data["samples"][0].pop("forces")


def _both_kinds(data: dict[str, Any]) -> None:
    data["samples"][0]["raw_forces"] = data["samples"][0]["forces"]


def _drop_tip(data: dict[str, Any]) -> None:
    data["samples"][2]["forces"] = data["samples"][2]["forces"][:2]


def _hand_missing(data: dict[str, Any]) -> None:
    data["frame"] = "hand"
    for sample in data["samples"]:
        del sample["hand_rotation"]


def _hand_partly_missing(data: dict[str, Any]) -> None:
    del data["samples"][3]["hand_rotation"]


def _bad_tip_rotation(data: dict[str, Any]) -> None:
    data["samples"][1]["raw_forces"] = data["samples"][1].pop("forces")
    data["samples"][1]["tip_rotations"] = [np.eye(3).tolist()] * 2 + [np.diag([1, 1, -1]).tolist()]


INVALID = [
    ("not a dict", lambda d: None, "body"),
    ("samples missing", lambda d: d.pop("samples"), "samples"),
    ("samples empty", _set(["samples"], []), "samples"),
    ("samples a string", _set(["samples"], "abc"), "samples"),
    ("sample not dict", _set(["samples", 1], [1, 2, 3]), "samples[1]"),
    ("nan force", _set(["samples", 1, "forces", 0, 2], float("nan")), "samples[1].forces"),
    ("inf force", _set(["samples", 4, "forces", 2, 0], float("inf")), "samples[4].forces"),
    ("ragged forces", _set(["samples", 0, "forces", 1], [1.0, 2.0]), "samples[0].forces"),
    ("text force", _set(["samples", 0, "forces", 1, 1], "x"), "samples[0].forces"),
    ("bool force", _set(["samples", 3, "forces"], [[True] * 3] * 3), "samples[3].forces"),
    ("2-vector forces", _set(["samples", 0, "forces"], [[1.0, 2.0]] * 3), "samples[0].forces"),
    ("tip count differs", _drop_tip, "samples[2].forces"),
    ("hand rotation missing", _hand_missing, "samples[0].hand_rotation"),
    ("hand rotation partly missing", _hand_partly_missing, "samples[3].hand_rotation"),
    ("hand rotation not orthonormal", _rotation_sample, "samples[2].hand_rotation"),
    ("raw without tip rotations", _raw_without_rotations, "samples[0].tip_rotations"),
    ("forces and raw", _both_kinds, "samples[0].forces"),
    ("reflection as tip rotation", _bad_tip_rotation, "samples[1].tip_rotations[2]"),
    ("unknown sample key", _set(["samples", 0, "torque"], [0, 0, 0]), "samples[0].torque"),
    ("unknown key", _set(["wieght"], 1.0), "wieght"),
    ("negative weight", _set(["weight"], -1.0), "weight"),
    ("zero weight", _set(["weight"], 0), "weight"),
    ("text weight", _set(["weight"], "100"), "weight"),
    ("nan weight", _set(["weight"], float("nan")), "weight"),
    ("bad method", _set(["method"], "newton"), "method"),
    ("bad frame", _set(["frame"], "tip"), "frame"),
    ("bad loss", _set(["loss"], "cauchy"), "loss"),
    ("robust linear", lambda d: d.update(loss="huber", method="linear"), "loss"),
    ("tip masses length", _set(["tip_masses"], [0.1, 0.1]), "tip_masses"),
    ("tip masses negative", _set(["tip_masses"], [0.1, -0.1, 0.1]), "tip_masses"),
    ("loss scale zero", _set(["loss_scale"], 0.0), "loss_scale"),
    ("max iterations zero", _set(["max_iterations"], 0), "max_iterations"),
    ("max iterations float", _set(["max_iterations"], 2.5), "max_iterations"),
]


@pytest.mark.parametrize(("name", "mutate", "field"), INVALID, ids=[c[0] for c in INVALID])
def test_every_validation_rule_names_its_field(name: str, mutate: Any, field: str) -> None:
    data: Any = _base()
    if name == "not a dict":
        data = [data]
    else:
        mutate(data)
    with pytest.raises(InvalidInputError) as info:
        calibrate(calibration_request_from_dict(data))
    assert info.value.field == field, str(info.value)
    assert isinstance(info.value, ValueError)


def test_too_many_samples_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(calibration_json, "MAX_SAMPLES", 5)  # the body's limit is checked there
    with pytest.raises(InvalidInputError) as info:
        calibration_request_from_dict(_base())
    assert info.value.field == "samples"


def test_defaults_are_lm_world_linear() -> None:
    data = _base()
    for key in ("method", "frame", "loss"):
        data.pop(key)
    parsed = calibration_request_from_dict(data)
    assert (parsed.settings.method, parsed.settings.frame, parsed.settings.loss) == (
        "lm",
        "world",
        "linear",
    )


# --------------------------------------------------------------------------- streaming


def test_accumulator_keeps_a_sliding_window() -> None:
    request, truth = simulate(0.3, seed=10, noise=0.02, n_samples=120, weight_known=False)
    samples = request.pop("samples")
    acc = accumulator_from_dict(request, window=40)
    for sample in samples:
        add_sample(acc, sample)
    assert acc.n_seen == 120 and acc.n_samples == 40
    assert acc._forces is not None and acc._forces.shape == (40, 3, 3)
    held = acc.request()
    expected = calibration_request_from_dict({**request, "samples": samples[-40:]})
    assert np.array_equal(held.forces, expected.forces)
    streamed = acc.estimate()
    batch = calibrate(expected)
    assert np.allclose(streamed.rotation_vectors, batch.rotation_vectors, atol=1e-7)
    assert np.max(angle_errors(streamed.rotation_vectors, truth.gauged_corrections)) < 0.05
    again = acc.estimate()  # warm start from the previous estimate
    assert again.iterations <= streamed.iterations


def test_accumulator_validates_and_names_the_stream_index() -> None:
    request, _ = simulate(0.3, seed=10, frame="hand", n_samples=5)
    acc = accumulator_from_dict(request)  # the template's samples are added first
    assert acc.n_samples == 5
    bad = copy.deepcopy(request["samples"][0])
    del bad["hand_rotation"]
    with pytest.raises(InvalidInputError) as info:
        add_sample(acc, bad)
    assert info.value.field == "samples[5].hand_rotation"
    short = copy.deepcopy(request["samples"][0])
    short["forces"] = short["forces"][:2]
    with pytest.raises(InvalidInputError) as info:
        add_sample(acc, short)
    assert info.value.field == "samples[5].forces"
    empty = accumulator_from_dict({"frame": "hand"}, window=10)
    with pytest.raises(InvalidInputError) as info:
        empty.estimate()
    assert info.value.field == "samples"
    with pytest.raises(InvalidInputError) as info:
        accumulator_from_dict({}, window=0)
    assert info.value.field == "window"


# --------------------------------------------------------------------------- the paper's scale


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], str]:
    from graspose.cli import main

    out = tmp_path_factory.mktemp("calpaper")
    assert main(["experiments", "calibration", "--quick", "--out", str(out), "--seed", "3"]) == 0
    res = json.loads((out / "calibration_paper.json").read_text())
    return out, res, (out / "calibration_paper.md").read_text()


def test_experiments_calibration_writes_the_paper_columns(
    paper_run: tuple[Path, dict[str, Any], str],
) -> None:
    out, res, md = paper_run
    for name in res["figures"]:
        assert (out / name).stat().st_size > 1000, name
    assert len(res["figures"]) == 4
    levels = [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5]
    for key, scale in (("tables", "weight"), ("tables_tip_force", "tip_force")):
        table = res[key]
        assert table["noise_scale"] == scale and table["levels"] == pytest.approx(levels)
        assert len(table["single"]["angles"]) == 11 and len(table["single"]["angles"][0]) == 8
        assert len(table["single"]["weight"]) == 11 and len(table["rows"]) == 11
    assert res["tables"]["actual"] == pytest.approx([-0.1, -0.2, -0.1, 0.1, 0.2, -0.2, 0.3, -0.2])
    # noise-free: the applied angles and the weight come back exactly
    assert res["tables"]["single"]["max_angle_deviation"][0] < 1e-9
    assert res["tables"]["single"]["weight"][0] == pytest.approx(WEIGHT, abs=1e-6)
    assert {r["noise"] for r in res["fig_5_13"]} == {0.0, 0.1, 0.2, 0.3, 0.4, 0.5}
    cells = {(r["noise"], r["bias"]) for r in res["fig_5_14_15"]}
    assert cells == {(n, b) for n in (0.1, 0.2, 0.3) for b in (0.0, 0.05, 0.1, 0.15)}
    assert all(0.0 <= r["pct_0.1"] <= r["pct_0.2"] <= 100.0 for r in res["fig_5_13"])
    assert len(res["fig_5_16"]["rows"]) >= 2
    # the markdown puts the paper's numbers next to ours and names the disagreements
    assert "| a1 | -0.1 | -0.10 / " in md
    assert "| optimized, paper | 100.0 | 100.0 | 99.8 | 99.9 | 99.3 | 98.4 |" in md
    assert "| average, paper | 100.0 | 99.8 | 99.1 | 98.8 | 98.0 | 97.0 |" in md
    assert "(caption, line 1958)" in md
    assert "its caption says 'with 20 percent noise and bias' (line 1977)" in md
    assert "its caption says 30 percent (line 1982)" in md
    assert "graspose experiments calibration --quick --seed 3" in md


def test_quoted_paper_numbers_match_the_thesis_text() -> None:
    from graspose_bench.calibration_experiments import PAPER

    if not THESIS.is_file():
        pytest.skip("the thesis text is not on this machine")
    lines = THESIS.read_text(encoding="utf-8").splitlines()
    row = lambda n: [float(v) for v in lines[n - 1].split("\t")[1:]]  # noqa: E731
    t54, t55 = PAPER["table_5_4"], PAPER["table_5_5"]
    assert [int(v) for v in lines[1916 - 1].split("\t")[1:]] == t54["levels_pct"]
    assert [int(v) for v in lines[1929 - 1].split("\t")[1:]] == t55["levels_pct"]
    for k in range(8):
        first, *rest = lines[1917 + k - 1].split("\t")
        assert float(first) == t54["actual"][k]
        assert [float(v) for v in rest] == t54["recovered"][k]
    assert row(1930) == t55["optimized"] and row(1931) == t55["average"]
    assert (
        "10 and 20 percent was added. Figure 5.14 plots the results of the experiment "
        in (lines[1964 - 1])
    )
    assert (
        "with 10 percent noise, while Figure 5.15 plots the results with 20 percent"
        in (lines[1964 - 1])
    )
    assert lines[1977 - 1].startswith("Figure 5.14: Percent convergence with 20 percent noise")
    assert lines[1982 - 1].startswith("Figure 5.15: Percent convergence with 30 percent noise")
    assert "625 trials" in lines[1948 - 1] and "10 to 50 percent of the signal" in lines[1948 - 1]
    assert "The object weight was 100N" in lines[1944 - 1]
    assert "The *signal* being extracted" in lines[1564 - 1]
    assert "under 1×10^{-2} radians" in lines[1968 - 1]
