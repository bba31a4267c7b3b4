"""The wrench simulator: equilibrium, error models, noise, bias, tip weight."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspose.core.calibration.fit import GRAVITY, skew
from graspose.core.calibration.wrench_sim import (
    random_orientations,
    random_tip_errors,
    simulate_wrenches,
)
from graspose.core.errors import InvalidInputError
from graspose.wire_json import calibration_request_from_dict, wrench_truth_to_dict

WEIGHT = 50.0


def nominal_forces(request: dict) -> np.ndarray:
    return calibration_request_from_dict(request).forces


@pytest.mark.parametrize("n_tips", [1, 2, 3, 4, 5])
def test_true_forces_are_in_equilibrium(n_tips: int) -> None:
    _, truth = simulate_wrenches(n_tips, 40, WEIGHT, None, 0.0, 0.0, "world", 3)
    assert np.allclose(truth.forces.sum(axis=1), [0.0, 0.0, -WEIGHT], atol=1e-9)
    if n_tips >= 3:  # moments about the centre of mass cancel, in the object frame
        local = np.einsum("sba,stb->sta", truth.hand_rotations, truth.forces)
        moments = np.einsum("tab,stb->sa", skew(truth.contacts), local)
        assert np.allclose(moments, 0.0, atol=1e-9)


def test_internal_forces_squeeze_and_stay_fixed_in_the_object() -> None:
    _, loose = simulate_wrenches(3, 30, WEIGHT, None, 0.0, 0.0, "world", 5, squeeze=0.0)
    _, tight = simulate_wrenches(3, 30, WEIGHT, None, 0.0, 0.0, "world", 5, squeeze=4.0)
    to_object = lambda t: np.einsum("sba,stb->sta", t.hand_rotations, t.forces)  # noqa: E731
    internal = to_object(tight) - to_object(loose)
    assert np.allclose(internal, internal[0], atol=1e-9)  # constant in the object frame
    assert np.allclose(internal[0].sum(axis=0), 0.0, atol=1e-9)
    assert np.mean(np.linalg.norm(internal[0], axis=1)) == pytest.approx(4.0 * WEIGHT)
    outward = tight.contacts / np.linalg.norm(tight.contacts, axis=1)[:, None]
    assert np.all(np.sum(internal[0] * outward, axis=1) > 0)  # the tips squeeze the object


def test_noise_free_nominal_forces_follow_the_error_models() -> None:
    errors = random_tip_errors(3, 0.4, np.random.default_rng(0))
    C = Rotation.from_rotvec(errors).as_matrix()
    request, truth = simulate_wrenches(3, 20, WEIGHT, errors, 0.0, 0.0, "world", 1)
    expected = np.einsum("tba,stb->sta", C, truth.forces)  # nominal = E^T true
    assert np.allclose(nominal_forces(request), expected, atol=1e-9)
    request, truth = simulate_wrenches(3, 20, WEIGHT, errors, 0.0, 0.0, "hand", 1)
    H = truth.hand_rotations
    world_error = np.einsum("sab,tbc,sdc->stad", H, C, H)  # H C H^T per sample and tip
    expected = np.einsum("stba,stb->sta", world_error, truth.forces)
    assert np.allclose(nominal_forces(request), expected, atol=1e-9)
    zero, truth = simulate_wrenches(3, 20, WEIGHT, None, 0.0, 0.0, "hand", 1)
    assert np.allclose(nominal_forces(zero), truth.forces, atol=1e-9)


def test_raw_readings_and_tip_rotations_reproduce_the_nominal_forces() -> None:
    errors = random_tip_errors(3, 0.2, np.random.default_rng(1))
    plain, _ = simulate_wrenches(3, 10, WEIGHT, errors, 0.05, 0.1, "hand", 7)
    raw, _ = simulate_wrenches(3, 10, WEIGHT, errors, 0.05, 0.1, "hand", 7, raw=True)
    assert "raw_forces" in raw["samples"][0] and "tip_rotations" in raw["samples"][0]
    assert np.allclose(nominal_forces(plain), nominal_forces(raw), atol=1e-9)


def test_tip_weight_is_in_the_readings() -> None:
    masses = np.array([0.1, 0.2, 0.3])
    request, _ = simulate_wrenches(
        3, 10, WEIGHT, None, 0.0, 0.0, "world", 2, tip_masses=masses, raw=True
    )
    assert request["tip_masses"] == masses.tolist()
    sums = nominal_forces(request).sum(axis=1)
    assert np.allclose(sums, [0.0, 0.0, -(WEIGHT + GRAVITY * masses.sum())], atol=1e-9)


def test_noise_is_relative_to_the_reading() -> None:
    clean, _ = simulate_wrenches(3, 400, WEIGHT, None, 0.0, 0.0, "world", 4)
    noisy, _ = simulate_wrenches(3, 400, WEIGHT, None, 0.1, 0.0, "world", 4)
    f0, f1 = nominal_forces(clean), nominal_forces(noisy)
    relative = (f1 - f0) / np.linalg.norm(f0, axis=2, keepdims=True)
    assert np.std(relative) == pytest.approx(0.1 / np.sqrt(3.0), rel=0.05)
    assert np.sqrt(np.mean(np.sum(relative**2, axis=2))) == pytest.approx(0.1, rel=0.05)
    assert abs(np.mean(relative)) < 0.01


@pytest.mark.parametrize("squeeze", [0.0, 3.0, 8.0])
def test_weight_scale_noise_is_that_share_of_the_weight(squeeze: float) -> None:
    # the paper's scale: RMS length noise * W per tip reading, whatever the tip forces are
    args = (3, 400, WEIGHT, None, 0.0, 0.0, "world", 4)
    clean, truth = simulate_wrenches(*args, squeeze=squeeze, noise_scale="weight")
    noisy, _ = simulate_wrenches(
        3, 400, WEIGHT, None, 0.1, 0.0, "world", 4, squeeze=squeeze, noise_scale="weight"
    )
    delta = nominal_forces(noisy) - nominal_forces(clean)  # (S, T, 3), N
    rms = float(np.sqrt(np.mean(np.sum(delta**2, axis=2))))
    assert rms == pytest.approx(0.1 * WEIGHT, rel=0.05)
    assert float(np.std(delta)) == pytest.approx(0.1 * WEIGHT / np.sqrt(3.0), rel=0.05)
    assert abs(float(np.mean(delta))) < 0.01 * WEIGHT
    # not relative to the reading: the noise does not grow with the tip force
    tip_force = np.linalg.norm(truth.forces, axis=2)
    slope = np.corrcoef(tip_force.ravel(), np.linalg.norm(delta, axis=2).ravel())[0, 1]
    assert abs(slope) < 0.1
    if squeeze > 0.0:  # the tip-force scale would be several times larger
        assert rms < 0.5 * 0.1 * float(np.sqrt(np.mean(tip_force**2)))


def test_tip_force_scale_is_the_default_and_scales_with_the_squeeze() -> None:
    default, _ = simulate_wrenches(3, 20, WEIGHT, None, 0.1, 0.1, "world", 5)
    explicit, _ = simulate_wrenches(
        3, 20, WEIGHT, None, 0.1, 0.1, "world", 5, noise_scale="tip_force"
    )
    assert default == explicit
    sizes = []
    for squeeze in (1.0, 4.0):
        args = (3, 200, WEIGHT, None)
        clean, _ = simulate_wrenches(*args, 0.0, 0.0, "world", 6, squeeze=squeeze)
        noisy, _ = simulate_wrenches(*args, 0.1, 0.0, "world", 6, squeeze=squeeze)
        sizes.append(
            np.sqrt(np.mean(np.sum((nominal_forces(noisy) - nominal_forces(clean)) ** 2, axis=2)))
        )
    assert sizes[1] > 2.5 * sizes[0]  # relative to the tip force, squeeze included


def test_weight_scale_bias_is_that_share_of_the_weight() -> None:
    _, truth = simulate_wrenches(3, 10, WEIGHT, None, 0.0, 0.15, "world", 6, noise_scale="weight")
    assert np.allclose(np.linalg.norm(truth.bias, axis=1), 0.15 * WEIGHT)
    offsets = np.array([[1.0, 0.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, 3.0]])
    _, given = simulate_wrenches(
        3, 10, WEIGHT, None, 0.0, offsets, "world", 6, noise_scale="weight"
    )
    assert np.array_equal(given.bias, offsets)  # explicit offsets stay in N


def test_bias_is_a_constant_offset_in_the_tip_frame() -> None:
    offsets = np.array([[1.0, 0.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, 3.0]])
    clean, _ = simulate_wrenches(3, 10, WEIGHT, None, 0.0, 0.0, "world", 6, raw=True)
    biased, truth = simulate_wrenches(3, 10, WEIGHT, None, 0.0, offsets, "world", 6, raw=True)
    diff = np.array([s["raw_forces"] for s in biased["samples"]]) - np.array(
        [s["raw_forces"] for s in clean["samples"]]
    )
    assert np.allclose(diff, offsets[None], atol=1e-9)
    assert np.array_equal(truth.bias, offsets)
    _, relative = simulate_wrenches(3, 10, WEIGHT, None, 0.0, 0.1, "world", 6)
    tip_force = np.mean(np.linalg.norm(relative.forces, axis=2))
    assert np.allclose(np.linalg.norm(relative.bias, axis=1), 0.1 * tip_force)


def test_orientations_and_determinism() -> None:
    a, ta = simulate_wrenches(3, 10, WEIGHT, None, 0.1, 0.0, "hand", 9)
    b, _ = simulate_wrenches(3, 10, WEIGHT, None, 0.1, 0.0, "hand", 9)
    c, _ = simulate_wrenches(3, 10, WEIGHT, None, 0.1, 0.0, "hand", 10)
    assert a == b and a != c
    _, still = simulate_wrenches(3, 10, WEIGHT, None, 0.0, 0.0, "hand", 9, spread=0.0)
    assert np.allclose(still.hand_rotations, np.eye(3))
    rng = np.random.default_rng(0)
    small = random_orientations(200, 0.3, rng)
    angles = Rotation.from_matrix(small).magnitude()
    assert np.max(angles) <= 0.3 + 1e-12 and np.max(angles) > 0.25
    assert np.allclose(np.einsum("sba,sbc->sac", ta.hand_rotations, ta.hand_rotations), np.eye(3))


def test_request_shape_and_truth() -> None:
    errors = random_tip_errors(4, 0.3, np.random.default_rng(3))
    request, truth = simulate_wrenches(
        4, 12, WEIGHT, errors, 0.0, 0.0, "world", 3, weight_known=False, method="iterated"
    )
    assert request["weight"] is None and request["method"] == "iterated"
    assert len(request["samples"]) == 12 and len(request["samples"][0]["forces"]) == 4
    assert np.array_equal(truth.corrections, errors)
    assert truth.gauged_corrections[0, 2] == pytest.approx(0.0, abs=1e-12)
    assert set(wrench_truth_to_dict(truth)) >= {
        "corrections",
        "gauged_corrections",
        "weight",
        "contacts",
    }
    no_hand, _ = simulate_wrenches(
        4, 12, WEIGHT, errors, 0.0, 0.0, "world", 3, hand_rotations=False
    )
    assert "hand_rotation" not in no_hand["samples"][0]
    magnitudes = np.linalg.norm(random_tip_errors(5, 0.7, np.random.default_rng(0)), axis=1)
    assert np.allclose(magnitudes, 0.7)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_tips": 0}, "n_tips"),
        ({"n_samples": 0}, "n_samples"),
        ({"frame": "tip"}, "frame"),
        ({"weight": -1.0}, "weight"),
        ({"noise": -0.1}, "noise"),
        ({"bias": -0.1}, "bias"),
        ({"bias": [[0.0, 0.0]]}, "bias"),
        ({"tip_errors": [[0.0, 0.0, 0.0]]}, "tip_errors"),
        ({"noise_scale": "signal"}, "noise_scale"),
        ({"noise_scale": "WEIGHT"}, "noise_scale"),
        ({"noise_scale": None}, "noise_scale"),
        ({"noise_scale": ["weight"]}, "noise_scale"),
    ],
)
def test_simulator_rejects_bad_arguments(kwargs: dict, field: str) -> None:
    args = {"n_tips": 3, "n_samples": 5, "weight": WEIGHT, "frame": "world"}
    args.update(kwargs)
    with pytest.raises(InvalidInputError) as info:
        simulate_wrenches(**args)
    assert info.value.field == field
