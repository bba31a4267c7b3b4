"""The paper's calibration simulations (Siegel 1991, §5.6.3-§5.6.6) on the paper's noise scale.

Reproduces tables 5.4 and 5.5 and figures 5.13-5.16 of the thesis with
:func:`graspose.core.calibration.wrench_sim.simulate_wrenches` and ``noise_scale="weight"``:
the noise and bias percentages are of the object's weight, as the thesis states its levels
(``percent of the signal``, §5.6.4, the signal being the object's weight, §5.1.2), not of the
whole tip force with the squeeze in it (the simulator's default scale).  Tables 5.4-5.5 are
also run on that default scale, to show how far apart the two scales are.

Every number quoted from the thesis sits in :data:`PAPER` with the line of the thesis text
(``siegel-1991-pose-determination-of-a-grasped-object.txt``) it comes from.  The figures'
curves are images that the text does not carry, so for figures 5.13-5.16 the paper side is
what the text says about them.  Where the thesis leaves a setting open the choice made here is
in :data:`GUESSES`; where its captions and its text disagree, in :data:`DISAGREEMENTS`.

Run ``graspose experiments calibration [--out DIR] [--quick] [--seed S]`` (see
:mod:`graspose.calib_cli`); it writes ``calibration_paper.json``, ``calibration_paper.md`` and
``calibration_paper_*.png`` into ``DIR`` (default ``bench/results``).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import platform
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from graspose.core.calibration.fit import calibrate
from graspose.core.calibration.wrench_sim import NoiseScale, simulate_wrenches
from graspose.wire_json import calibration_request_from_dict

FloatArray = NDArray[np.float64]

#: Object weight (N): "The object weight was 100N" (line 1944); table 5.5 recovers 100.0 at 0 %.
WEIGHT = 100.0
#: Three fingertips: the sums of eqs. 5.4-5.7 run over i = 1..3 (lines 1636-1653).
N_TIPS = 3
#: Samples per trial: "50 samples were used" (line 1944); "50 samples proved to be necessary"
#: (line 2005).
N_SAMPLES = 50
#: Internal force per tip in multiples of the weight: a guess ("several times", line 1566).
SQUEEZE = 3.0
#: Success thresholds of figures 5.13-5.15 (rad): captions lines 1958, 1977, 1982; line 1960.
THRESHOLDS = (0.1, 0.2)
#: Table 5.4's applied errors as zyx Euler angles per tip, (alpha about z, beta about y, gamma
#: about x) of eq. 5.11; tip 3's alpha is the angle the method cannot find (eq. 5.15) and is 0.
TABLE_ERRORS_ZYX = np.array([[-0.1, -0.2, -0.1], [0.1, 0.2, -0.2], [0.0, 0.3, -0.2]])
#: Flattened (tip, angle) positions of the eight listed angles (all but tip 3's alpha).
LISTED = (0, 1, 2, 3, 4, 5, 7, 8)
ANGLE_NAMES = ("a1", "b1", "g1", "a2", "b2", "g2", "b3", "g3")

PAPER: dict[str, Any] = {
    "source": "Siegel (1991), thesis text siegel-1991-pose-determination-of-a-grasped-object.txt",
    "table_5_4": {
        "lines": "1915-1924 (caption 1926, text 1913)",
        "levels_pct": [0, 5, 10, 15, 20, 25, 30, 35, 40, 45, 50],
        "actual": [-0.1, -0.2, -0.1, 0.1, 0.2, -0.2, 0.3, -0.2],
        "recovered": [
            [-0.10, -0.10, -0.10, -0.11, -0.11, -0.11, -0.11, -0.12, -0.13, -0.14, -0.20],
            [-0.20, -0.18, -0.15, -0.12, -0.10, -0.09, -0.07, -0.03, -0.00, 0.05, 0.32],
            [-0.10, -0.10, -0.11, -0.13, -0.12, -0.14, -0.14, -0.13, -0.13, -0.13, -0.08],
            [0.12, 0.12, 0.10, 0.09, 0.10, 0.09, 0.09, 0.11, 0.11, 0.12, 0.09],
            [0.19, 0.20, 0.19, 0.20, 0.20, 0.19, 0.19, 0.20, 0.21, 0.22, 0.29],
            [-0.18, -0.18, -0.20, -0.22, -0.22, -0.24, -0.25, -0.23, -0.23, -0.21, -0.09],
            [0.27, 0.27, 0.26, 0.25, 0.27, 0.26, 0.27, 0.30, 0.31, 0.33, 0.28],
            [-0.24, -0.21, -0.20, -0.16, -0.15, -0.14, -0.13, -0.09, -0.05, 0.02, 0.44],
        ],
        "claim": (
            "the method is able to recover the correction accurately, even with levels of "
            "random noise exceeding 25 percent (line 1913)"
        ),
    },
    "table_5_5": {
        "lines": "1928-1931 (caption 1933, text 1937)",
        "levels_pct": [0, 5, 10, 15, 20, 25, 30, 35, 40, 45, 50],
        "optimized": [100.0, 100.0, 99.8, 99.9, 99.3, 98.4, 97.9, 98.0, 98.0, 99.4, 114.2],
        "average": [100.0, 99.8, 99.1, 98.8, 98.0, 97.0, 96.4, 96.0, 95.7, 96.2, 107.3],
        "initial_weight_guess": "zero (line 1937)",
        "claim": "for even a large 45 percent noise, the weight is reliably recovered (line 1937)",
    },
    "fig_5_13": {
        "lines": "1948, 1958 (caption), 1960",
        "magnitudes_rad": "0.1 to 1.4 (line 1948)",
        "trials": "625 (line 1948), the error varied across all possible directions",
        "noise_pct": "10 to 50 percent of the signal (line 1948)",
        "thresholds_rad": [0.1, 0.2],
    },
    "fig_5_14_15": {
        "lines": "1964 (text), 1977 and 1982 (captions)",
        "bias_pct": [5, 10, 15],
        "noise_pct_text": {"5.14": 10, "5.15": 20},
        "noise_pct_caption": {"5.14": 20, "5.15": 30},
        "claim": "even small biases dramatically reduce the performance of the method (line 1964)",
    },
    "fig_5_16": {
        "lines": "1968 (text), 1987 (caption)",
        "claim": (
            "an acceptable correction deviation is obtained for errors under 1x10^-2 radians; "
            "above that the small angle approximation fails (line 1968)"
        ),
        "deviation": "ratio of the correction error to the applied error (line 1968)",
    },
}

NOISE_DEFINITION = (
    "The thesis adds 'random noise and bias offsets' to the simulated fingertip readings "
    "(§5.6.1, line 1884) and gives the noise as a 'percent of the signal' (§5.6.4, line 1948). "
    "The signal is 'the total external force applied to the object due to gravity', and the "
    "internal grasping force is the 'noise that must be overcome' (§5.1.2, lines 1564-1566): "
    "a level of p percent is p percent of the object's weight mg, not of the tip force. "
    "§5.7 (lines 1970-2011) discusses the results but does not define the noise. The thesis "
    "does not say the distribution, whether p bounds each component or the vector, or whether "
    "it is drawn per tip reading or per force sum."
)

OUR_NOISE = (
    "noise_scale='weight': every tip reading (tip frame, every sample) gets independent "
    "isotropic Gaussian noise with RMS length p*W (each component's standard deviation "
    "p*W/sqrt(3)); a bias of b is a constant offset of length b*W per tip, in a random fixed "
    "direction in the tip frame. noise_scale='tip_force' (the simulator's default) takes the "
    "noise relative to each reading's own magnitude and the bias relative to the mean reading "
    "magnitude, squeeze included."
)

GUESSES: tuple[str, ...] = (
    "Squeeze: a constant internal force of 3x the weight per tip ('several times', line 1566); "
    "contact points about 5 cm from the centre of mass with a random twist of each sensor "
    "frame about its normal. The thesis gives no contact geometry.",
    "Orientations: uniform over SO(3), 50 per trial. The thesis says only that the object is "
    "rotated (line 1873).",
    "Noise: per tip reading, isotropic Gaussian, RMS length p*W (the thesis gives neither the "
    "distribution nor per-component versus per-vector).",
    "Table 5.4's eight angles: zyx Euler angles (alpha about z, beta about y, gamma about x; "
    "eq. 5.11, line 1913) listed as tip 1 (a, b, g), tip 2 (a, b, g), tip 3 (b, g); tip 3's "
    "alpha is the one eq. 5.15 drops, set to 0. The applied alphas then sum to zero, so the "
    "truth already sits in the gauge of line 1679 (a common turn about z that minimises the "
    "sum of squared correction angles, i.e. makes the alphas sum to zero). Recovered angles "
    "are reported in that gauge.",
    "Tables 5.4-5.5: one trial per noise level with the same seed, so that one noise "
    "realisation is scaled with the level (the paper's rows drift smoothly with the level, "
    "which this matches); the weight is unknown (line 1937); medians over further seeds are "
    "given as well.",
    "Initial weight: the solver starts from the mean magnitude of the uncorrected sums, not "
    "from zero as the paper (line 1937); the tip corrections start from zero in both.",
    "Average weight: the mean over samples of the magnitude of the corrected force sum "
    "(line 1791); the mean of the corrected z sums equals the optimized weight at a "
    "least-squares optimum and is not reported separately.",
    "Figures 5.13-5.15: the error is put on tip 1 only ('a fixed single tip error', §5.6.2, "
    "line 1902), as zyx Euler angles rho*(sin phi cos theta, sin phi sin theta, cos phi) "
    "(eq. 5.22) with phi and theta on a 25 x 25 grid over [0, 2 pi) (625 = 25 x 25 trials "
    "per magnitude, line 1948); magnitudes 0.1, 0.2, 0.4, ..., 1.4 rad (the paper's range; "
    "its step is not given, and 0.2 keeps the run near a quarter of an hour); noise 0 "
    "(reference), 10, 20, 30, 40, 50 %; weight unknown; the minimisation (lm, MINPACK like "
    "the paper's LMDIF).",
    "Success: converged and the largest, over the three tips, geodesic angle between "
    "estimated and true correction (both in the gauge of line 1679) below 0.1 or 0.2 rad. "
    "That angle bounds the error of every corrected normal direction (line 1960).",
    "Figures 5.14-5.15: noise 10, 20 and 30 % so that both the text's and the captions' "
    "levels are covered; biases 5, 10, 15 % of W; the magnitudes of figure 5.13 on a 10 x 10 "
    "direction grid (100 trials per cell; the paper gives no count); the bias-0 curves are "
    "figure 5.13's (625 trials).",
    "Figure 5.16: the small-angle solve (method linear, eq. 5.15) with the weight known, "
    "noise-free, 13 magnitudes log-spaced over 1e-4..1.4 rad, a 5 x 5 direction grid "
    "('a number of trials ... in different directions', line 1968); deviation = geodesic "
    "error / applied magnitude.",
)

DISAGREEMENTS: tuple[str, ...] = (
    "Figure 5.14: the text says it plots the experiment with 10 percent noise (line 1964); "
    "its caption says 'with 20 percent noise and bias' (line 1977).",
    "Figure 5.15: the text says 20 percent noise (line 1964); its caption says 30 percent "
    "(line 1982).",
    "Euler angles: the text calls the representation zyz (lines 1672, 1687), but the matrix of "
    "eq. 5.11 (line 1676) is the Z-Y-X one, Rz(alpha) Ry(beta) Rx(gamma), and line 1913 lists "
    "table 5.4's angles as 'the zyx corrections for each finger'.",
    "The angle that cannot be found: line 1679 zeroes 'the last rotation about the z-axis' of "
    "one tip and eq. 5.15 (line 1704) drops tip 3's alpha (z) column, but line 1718 says "
    "gamma_3 (about x in eq. 5.12) cannot be found.",
    "Average weight: line 1791 (table 5.2) defines it as the mean magnitude of the corrected "
    "force sums; figures 5.11-5.12 plot the sum of the z forces (line 1944). Table 5.5's "
    "average (line 1931) lies below its optimized weight (line 1930) at every level from 5 %; "
    "at an exact least-squares optimum neither definition can do that (the mean z sum equals "
    "the optimized weight, the mean magnitude is at least as large).",
    "Table 5.4's own 0 % column departs from its applied errors by up to 0.04 rad "
    "(0.12 for 0.1, 0.27 for 0.3, -0.24 for -0.2; lines 1920, 1923, 1924); the text does not "
    "explain it.",
    "Eq. 5.7 as printed (line 1653) sums the squared components of each tip's force, not of "
    "the force sum that eq. 5.6 constrains; we (like eq. 5.8's intent) square the sums' "
    "components.",
)


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class ExperimentConfig:
    """Trial counts and grids.

    Attributes
    ----------
    seed : int
        Base seed: table 5.4-5.5's single trials use it, every other trial ``seed + k``.
    quick : bool
        The CI-sized run.
    table_trials : int
        Further trials per noise level for the medians of tables 5.4-5.5.
    directions : int
        Error directions per axis of the (phi, theta) grid of figure 5.13 (``directions**2``
        trials per cell; 25 gives the paper's 625).
    bias_directions : int
        The same for figures 5.14-5.15 (their bias-0 curves are figure 5.13's).
    linear_directions : int
        The same for figure 5.16.
    magnitudes : tuple of float
        Error magnitudes of figures 5.13-5.15 (rad).
    noise_levels : tuple of float
        Noise levels of figure 5.13 (fractions of the weight).
    bias_noises, biases : tuple of float
        Noise levels and biases of figures 5.14-5.15 (fractions of the weight).
    linear_magnitudes : tuple of float
        Error magnitudes of figure 5.16 (rad).
    """

    seed: int = 0
    quick: bool = False
    table_trials: int = 100
    directions: int = 25
    bias_directions: int = 10
    linear_directions: int = 5
    magnitudes: tuple[float, ...] = (0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4)
    noise_levels: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
    bias_noises: tuple[float, ...] = (0.1, 0.2, 0.3)
    biases: tuple[float, ...] = (0.05, 0.10, 0.15)
    linear_magnitudes: tuple[float, ...] = tuple(
        float(x) for x in np.logspace(-4.0, math.log10(1.4), 13)
    )

    @classmethod
    def full(cls, seed: int = 0) -> ExperimentConfig:
        """The paper's trial counts where it gives them (about 15 minutes on one core)."""
        return cls(seed=seed)

    @classmethod
    def quick_run(cls, seed: int = 0) -> ExperimentConfig:
        """Every table and figure on tiny grids (a few seconds; CI)."""
        return cls(
            seed=seed,
            quick=True,
            table_trials=1,
            directions=1,
            bias_directions=1,
            linear_directions=1,
            magnitudes=(0.1, 1.4),
            linear_magnitudes=(1e-3, 1e-2, 1e-1, 1.0),
        )


# --------------------------------------------------------------------------- one trial


def zyx_to_rotvec(angles: Any) -> FloatArray:
    """zyx Euler angles (alpha, beta, gamma) per tip, shape (T, 3) -> rotation vectors (T, 3)."""
    return np.asarray(Rotation.from_euler("ZYX", np.asarray(angles, dtype=float)).as_rotvec())


def paper_gauge(rotvecs: Any) -> FloatArray:
    """Corrections as zyx Euler angles in the gauge of line 1679, shape (T, 3) -> (T, 3).

    A common turn about world z adds the same angle to every tip's alpha and leaves beta and
    gamma alone; the paper applies the one that minimises the sum of squared correction
    angles, i.e. the one after which the alphas sum to zero.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: the angles are still valid
        angles = np.asarray(Rotation.from_rotvec(np.asarray(rotvecs, dtype=float)).as_euler("ZYX"))
    alpha = angles[:, 0] - float(np.mean(angles[:, 0]))
    angles[:, 0] = (alpha + math.pi) % (2.0 * math.pi) - math.pi
    return angles


def geodesic_error(estimate_zyx: FloatArray, truth_zyx: FloatArray) -> float:
    """Largest, over the tips, angle (rad) of the rotation between estimate and truth."""
    delta = Rotation.from_euler("ZYX", estimate_zyx) * Rotation.from_euler("ZYX", truth_zyx).inv()
    return float(np.max(delta.magnitude()))


def run_trial(
    errors_zyx: FloatArray,
    noise: float,
    seed: int,
    *,
    bias: float = 0.0,
    noise_scale: NoiseScale = "weight",
    method: str = "lm",
    weight_known: bool = False,
) -> dict[str, Any]:
    """Simulate the paper's setup once and solve it.

    Parameters
    ----------
    errors_zyx : ndarray, shape (3, 3)
        Applied corrections as zyx Euler angles per tip (rad).
    noise, bias : float
        Fractions of the reference named by ``noise_scale``.
    seed : int
        Simulator seed.

    Returns
    -------
    dict
        ``angles`` (3, 3) recovered zyx angles in the paper's gauge, ``error`` (rad, largest
        geodesic angle over the tips against the truth in the same gauge), ``weight`` (the
        optimized weight, N), ``average_weight`` (mean magnitude of the corrected sums, N) and
        ``converged``.
    """
    request, _ = simulate_wrenches(
        N_TIPS,
        N_SAMPLES,
        WEIGHT,
        zyx_to_rotvec(errors_zyx),
        noise,
        bias,
        "world",
        seed,
        weight_known=weight_known,
        squeeze=SQUEEZE,
        method=method,
        hand_rotations=False,
        noise_scale=noise_scale,
    )
    parsed = calibration_request_from_dict(request)
    result = calibrate(parsed)
    angles = paper_gauge(result.rotation_vectors)
    truth = paper_gauge(zyx_to_rotvec(errors_zyx))
    corrected = result.correct(parsed.forces)
    return {
        "angles": angles,
        "error": geodesic_error(angles, truth),
        "weight": float(result.weight),
        "average_weight": float(np.mean(np.linalg.norm(corrected.sum(axis=1), axis=1))),
        "converged": bool(result.converged),
    }


def _listed(angles: FloatArray) -> list[float]:
    return [float(v) for v in angles.reshape(-1)[list(LISTED)]]


def _pct(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q))


def direction_grid(n: int) -> FloatArray:
    """Unit vectors of eq. 5.22 on an n x n grid of (phi, theta) over [0, 2 pi), (n*n, 3)."""
    steps = 2.0 * math.pi * np.arange(n) / n
    grid_phi, grid_theta = np.meshgrid(steps, steps, indexing="ij")
    phi, theta = grid_phi.ravel(), grid_theta.ravel()
    return np.stack([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)], axis=1)


def single_tip_error(direction: FloatArray, magnitude: float) -> FloatArray:
    """The error of figures 5.13-5.16: zyx angles ``magnitude * direction`` on tip 1 only."""
    errors = np.zeros((N_TIPS, 3))
    errors[0] = magnitude * direction
    return errors


# --------------------------------------------------------------------------- experiments


def tables_5_4_5_5(cfg: ExperimentConfig, noise_scale: NoiseScale) -> dict[str, Any]:
    """Tables 5.4 and 5.5: the eight angles and the weight against the noise level."""
    levels = [p / 100.0 for p in PAPER["table_5_4"]["levels_pct"]]
    truth = paper_gauge(zyx_to_rotvec(TABLE_ERRORS_ZYX))
    actual = np.asarray(_listed(truth))
    single = [run_trial(TABLE_ERRORS_ZYX, p, cfg.seed, noise_scale=noise_scale) for p in levels]
    rows = []
    for p in levels:
        runs = [
            run_trial(TABLE_ERRORS_ZYX, p, cfg.seed + 1 + k, noise_scale=noise_scale)
            for k in range(cfg.table_trials)
        ]
        deviation = [float(np.max(np.abs(_listed(r["angles"]) - actual))) for r in runs]
        rows.append(
            {
                "noise": p,
                "max_angle_deviation_median": _pct(deviation, 50),
                "max_angle_deviation_p90": _pct(deviation, 90),
                "error_median": _pct([r["error"] for r in runs], 50),
                "weight_median": _pct([r["weight"] for r in runs], 50),
                "weight_p10": _pct([r["weight"] for r in runs], 10),
                "weight_p90": _pct([r["weight"] for r in runs], 90),
                "average_weight_median": _pct([r["average_weight"] for r in runs], 50),
                "converged": float(np.mean([r["converged"] for r in runs])),
            }
        )
    return {
        "noise_scale": noise_scale,
        "levels": levels,
        "actual": actual.tolist(),
        "single": {
            "seed": cfg.seed,
            "angles": [_listed(r["angles"]) for r in single],
            "max_angle_deviation": [
                float(np.max(np.abs(_listed(r["angles"]) - actual))) for r in single
            ],
            "weight": [r["weight"] for r in single],
            "average_weight": [r["average_weight"] for r in single],
            "converged": [r["converged"] for r in single],
        },
        "trials": cfg.table_trials,
        "rows": rows,
    }


def _success(runs: Sequence[dict[str, Any]], threshold: float) -> float:
    return float(np.mean([r["converged"] and r["error"] < threshold for r in runs]))


def convergence_curves(
    cfg: ExperimentConfig,
    noises: Sequence[float],
    bias: float,
    n_directions: int,
    log: Callable[[str], None],
) -> list[dict[str, Any]]:
    """Percent corrected within each threshold against the error magnitude (5.13-5.15)."""
    directions = direction_grid(n_directions)
    rows = []
    for noise in noises:
        for magnitude in cfg.magnitudes:
            runs = [
                run_trial(single_tip_error(d, magnitude), noise, cfg.seed + 1000 + k, bias=bias)
                for k, d in enumerate(directions)
            ]
            rows.append(
                {
                    "noise": noise,
                    "bias": bias,
                    "magnitude": magnitude,
                    "trials": len(runs),
                    **{f"pct_{t}": 100.0 * _success(runs, t) for t in THRESHOLDS},
                    "error_median": _pct([r["error"] for r in runs], 50),
                    "converged": float(np.mean([r["converged"] for r in runs])),
                }
            )
        log(f"  noise {noise:.0%} bias {bias:.0%}: done")
    return rows


def figure_5_16(cfg: ExperimentConfig) -> dict[str, Any]:
    """Percent deviation of the small-angle (linear) correction against the error magnitude."""
    directions = direction_grid(cfg.linear_directions)
    rows = []
    for magnitude in cfg.linear_magnitudes:
        deviations = []
        for k, d in enumerate(directions):
            r = run_trial(
                single_tip_error(d, magnitude),
                0.0,
                cfg.seed + 2000 + k,
                method="linear",
                weight_known=True,
            )
            deviations.append(100.0 * r["error"] / magnitude)
        rows.append(
            {
                "magnitude": magnitude,
                "trials": len(deviations),
                "deviation_median_pct": _pct(deviations, 50),
                "deviation_p90_pct": _pct(deviations, 90),
            }
        )

    def crossing(limit: float) -> float | None:
        """Magnitude where the median deviation first passes ``limit`` (log-log interpolation)."""
        for lo, hi in itertools.pairwise(rows):
            a, b = lo["deviation_median_pct"], hi["deviation_median_pct"]
            if a <= limit < b and a > 0.0:
                x0, x1 = math.log(lo["magnitude"]), math.log(hi["magnitude"])
                t = (math.log(limit) - math.log(a)) / (math.log(b) - math.log(a))
                return math.exp(x0 + t * (x1 - x0))
        return None

    return {
        "rows": rows,
        "crosses_1pct_at": crossing(1.0),
        "crosses_5pct_at": crossing(5.0),
        "crosses_10pct_at": crossing(10.0),
        "deviation_at_1e-2_pct": deviation_at(rows, 1e-2),
    }


def deviation_at(rows: Sequence[dict[str, Any]], magnitude: float) -> float | None:
    """Median deviation (%) at ``magnitude``, log-log interpolated between measured points."""
    for lo, hi in itertools.pairwise(rows):
        if lo["magnitude"] <= magnitude <= hi["magnitude"]:
            a, b = lo["deviation_median_pct"], hi["deviation_median_pct"]
            if a <= 0.0 or b <= 0.0:
                return None
            x0, x1 = math.log(lo["magnitude"]), math.log(hi["magnitude"])
            t = (math.log(magnitude) - x0) / (x1 - x0)
            return math.exp(math.log(a) + t * (math.log(b) - math.log(a)))
    return None


def run(
    cfg: ExperimentConfig, out: Path, log: Callable[[str], None] = lambda _: None
) -> dict[str, Any]:
    """Run every experiment, write JSON, markdown and PNGs into ``out``; return the results."""
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    seconds: dict[str, float] = {}

    def timed(name: str, thunk: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        log(f"{name} ...")
        value = thunk()
        seconds[name] = time.perf_counter() - t0
        log(f"{name}: {seconds[name]:.0f} s")
        return value

    res: dict[str, Any] = {
        "tables": timed("tables 5.4-5.5 (weight scale)", lambda: tables_5_4_5_5(cfg, "weight")),
        "tables_tip_force": timed(
            "tables 5.4-5.5 (tip-force scale)", lambda: tables_5_4_5_5(cfg, "tip_force")
        ),
        "fig_5_13": timed(
            "figure 5.13",
            lambda: convergence_curves(cfg, cfg.noise_levels, 0.0, cfg.directions, log),
        ),
    }
    res["fig_5_14_15"] = timed(
        "figures 5.14-5.15",
        lambda: [
            row
            for b in cfg.biases
            for row in convergence_curves(cfg, cfg.bias_noises, b, cfg.bias_directions, log)
        ],
    )
    # the bias-0 reference curves are figure 5.13's (its own, finer direction grid)
    res["fig_5_14_15"] += [r for r in res["fig_5_13"] if r["noise"] in cfg.bias_noises]
    res["fig_5_16"] = timed("figure 5.16", lambda: figure_5_16(cfg))
    total = time.perf_counter() - started
    quick = " --quick" if cfg.quick else ""
    res["meta"] = {
        "command": f"graspose experiments calibration{quick} --seed {cfg.seed}",
        "config": asdict(cfg),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores ({platform.platform()})",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": __import__("scipy").__version__,
        "seconds": total,
        "section_seconds": seconds,
        "date": time.strftime("%Y-%m-%d"),
    }
    res["paper"] = PAPER
    res["noise_definition"] = NOISE_DEFINITION
    res["our_noise"] = OUR_NOISE
    res["guesses"] = list(GUESSES)
    res["disagreements"] = list(DISAGREEMENTS)
    res["figures"] = plots(res, out)
    (out / "calibration_paper.json").write_text(json.dumps(res, indent=1) + "\n")
    (out / "calibration_paper.md").write_text(markdown(res))
    return res


# --------------------------------------------------------------------------- output


def paper_max_deviation() -> list[float]:
    """Per level, the largest |recovered - actual| over table 5.4's eight rows (derived)."""
    table = PAPER["table_5_4"]
    rec = np.asarray(table["recovered"], dtype=float)
    act = np.asarray(table["actual"], dtype=float)[:, None]
    return [float(v) for v in np.max(np.abs(rec - act), axis=0)]


def _f(value: Any, digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        if value != 0.0 and abs(value) < 10.0 ** (-digits):
            return f"{value:.1e}"
        return f"{value:.{digits}f}"
    return str(value)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return lines


def _curve(
    rows: Sequence[dict[str, Any]], noise: float, bias: float, magnitude: float
) -> dict[str, Any]:
    return next(
        r for r in rows if r["noise"] == noise and r["bias"] == bias and r["magnitude"] == magnitude
    )


def markdown(res: dict[str, Any]) -> str:
    """The report: the paper's numbers next to ours, row by row."""
    meta, cfg = res["meta"], res["meta"]["config"]
    tab, tip = res["tables"], res["tables_tip_force"]
    p54, p55 = PAPER["table_5_4"], PAPER["table_5_5"]
    levels = p54["levels_pct"]
    lines = [
        "# The paper's calibration simulations on the paper's noise scale",
        "",
        f"Command: `{meta['command']}`  ",
        f"Date {meta['date']}; machine {meta['machine']}; Python {meta['python']}, numpy "
        f"{meta['numpy']}, scipy {meta['scipy']}; wall time {meta['seconds']:.0f} s.",
        "",
        "Paper: Siegel (1991), chapter 5; line numbers are those of the thesis text "
        "(`siegel-1991-pose-determination-of-a-grasped-object.txt`).",
        "",
        "## Noise scale",
        "",
        "**The paper's definition.** " + res["noise_definition"],
        "",
        "**Ours.** " + res["our_noise"],
        "",
        f"Setup: {N_TIPS} tips, {WEIGHT:.0f} N, {N_SAMPLES} samples, squeeze {SQUEEZE:g}x the "
        "weight, world-frame error model, weight unknown unless stated.",
        "",
        "## Table 5.4: recovered angles against noise (rad)",
        "",
        "Each cell: paper / ours (one trial, seed "
        f"{tab['single']['seed']}, noise as a share of the weight). Rows: zyx Euler angles "
        "alpha (z), beta (y), gamma (x) of tips 1-3 in the gauge of line 1679; the paper's "
        "numbers are lines 1917-1924.",
        "",
    ]
    ours = np.asarray(tab["single"]["angles"])  # (levels, 8)
    body = []
    for k, name in enumerate(ANGLE_NAMES):
        cells = [f"{p54['recovered'][k][j]:.2f} / {ours[j, k]:.2f}" for j in range(len(levels))]
        body.append([name, f"{p54['actual'][k]:g}", *cells])
    lines += _table(["angle", "actual", *[f"{p} %" for p in levels]], body)
    paper_dev = paper_max_deviation()
    lines += [
        "",
        "Largest |recovered - actual| over the eight angles (rad). Paper: derived from lines "
        "1916-1924. Ours: the trial above, and the median and 90th percentile over "
        f"{tab['trials']} further seeds; last row the same median on the simulator's default "
        "tip-force scale.",
        "",
    ]
    lines += _table(
        ["", *[f"{p} %" for p in levels]],
        [
            ["paper (one trial)", *[_f(v) for v in paper_dev]],
            ["ours, one trial", *[_f(v) for v in tab["single"]["max_angle_deviation"]]],
            ["ours, median", *[_f(r["max_angle_deviation_median"]) for r in tab["rows"]]],
            ["ours, p90", *[_f(r["max_angle_deviation_p90"]) for r in tab["rows"]]],
            [
                "ours, median, tip-force scale",
                *[_f(r["max_angle_deviation_median"]) for r in tip["rows"]],
            ],
        ],
    )
    lines += [
        "",
        f"Paper: {p54['claim']}.",
        "",
        "## Table 5.5: recovered weight against noise (N)",
        "",
        "Paper: lines 1930-1931 (initial weight guess zero). Ours: the optimized weight and "
        "the average (mean magnitude of the corrected force sums, line 1791) of the same "
        f"trial, then the median [p10, p90] over {tab['trials']} further seeds.",
        "",
    ]
    lines += _table(
        ["", *[f"{p} %" for p in levels]],
        [
            ["optimized, paper", *[f"{v:.1f}" for v in p55["optimized"]]],
            ["optimized, ours (one trial)", *[f"{v:.1f}" for v in tab["single"]["weight"]]],
            [
                "optimized, ours (median [p10, p90])",
                *[
                    f"{r['weight_median']:.1f} [{r['weight_p10']:.1f}, {r['weight_p90']:.1f}]"
                    for r in tab["rows"]
                ],
            ],
            ["average, paper", *[f"{v:.1f}" for v in p55["average"]]],
            [
                "average, ours (one trial)",
                *[f"{v:.1f}" for v in tab["single"]["average_weight"]],
            ],
            [
                "average, ours (median)",
                *[f"{r['average_weight_median']:.1f}" for r in tab["rows"]],
            ],
            [
                "optimized, ours, tip-force scale (median)",
                *[f"{r['weight_median']:.1f}" for r in tip["rows"]],
            ],
            [
                "average, ours, tip-force scale (median)",
                *[f"{r['average_weight_median']:.1f}" for r in tip["rows"]],
            ],
        ],
    )
    lines += ["", f"Paper: {p55['claim']}.", ""]

    f13 = res["fig_5_13"]
    n13 = f13[0]["trials"]
    lines += [
        "## Figure 5.13: percent corrected against error magnitude, with noise",
        "",
        f"Paper (line 1948): magnitudes 0.1-1.4 rad, 625 trials in all directions, noise 10-50 % "
        f"of the signal; thresholds 0.1 and 0.2 rad (caption, line 1958). The curves are an "
        f"image the text does not carry. Ours: {n13} trials per cell (error on tip 1, "
        "zyx angles over a (phi, theta) grid); cells: percent within 0.1 / 0.2 rad.",
        "",
    ]
    header = ["magnitude (rad)", *[f"noise {round(100 * n)} %" for n in cfg["noise_levels"]]]
    body = []
    for m in cfg["magnitudes"]:
        row: list[Any] = [f"{m:g}"]
        for n in cfg["noise_levels"]:
            r = _curve(f13, n, 0.0, m)
            row.append(f"{r['pct_0.1']:.0f} / {r['pct_0.2']:.0f}")
        body.append(row)
    lines += _table(header, body)

    f14 = res["fig_5_14_15"]
    n14 = f14[0]["trials"]
    lines += [
        "",
        "## Figures 5.14 and 5.15: percent corrected with noise and sensor bias",
        "",
        "The text (line 1964) says figure 5.14 is the 10 % noise run and figure 5.15 the 20 % "
        "run; the captions (lines 1977, 1982) say 20 % and 30 %. Both readings are measured: "
        "5.14 is the 10 % (text) or 20 % (caption) column group, 5.15 the 20 % (text) or 30 % "
        f"(caption) group. Biases 5, 10, 15 % (line 1964), {n14} trials per cell; bias 0 is "
        "figure 5.13's row for reference. Cells: percent within 0.1 / 0.2 rad.",
        "",
        f"Paper: {PAPER['fig_5_14_15']['claim']}.",
        "",
    ]
    biases = [0.0, *cfg["biases"]]
    header = ["magnitude (rad)"] + [
        f"noise {round(100 * n)} %, bias {round(100 * b)} %"
        for n in cfg["bias_noises"]
        for b in biases
    ]
    body = []
    for m in cfg["magnitudes"]:
        row = [f"{m:g}"]
        for n in cfg["bias_noises"]:
            for b in biases:
                r = _curve(f14, n, b, m)
                row.append(f"{r['pct_0.1']:.0f} / {r['pct_0.2']:.0f}")
        body.append(row)
    lines += _table(header, body)

    f16 = res["fig_5_16"]
    lines += [
        "",
        "## Figure 5.16: percent deviation of the small-angle correction",
        "",
        f"Paper: {PAPER['fig_5_16']['claim']}. Ours: the `linear` solve (eq. 5.15, weight "
        f"known, noise-free), {f16['rows'][0]['trials']} directions per magnitude; its median "
        f"deviation passes 1 % at {_f(f16['crosses_1pct_at'], 3)} rad, 5 % at "
        f"{_f(f16['crosses_5pct_at'], 3)} rad and 10 % at {_f(f16['crosses_10pct_at'], 3)} rad "
        f"(log-log interpolation between the measured points, as the value at 1e-2 rad: "
        f"{_f(deviation_at(f16['rows'], 1e-2), 3)} %).",
        "",
    ]
    lines += _table(
        ["magnitude (rad)", "median deviation (%)", "p90 deviation (%)"],
        [
            [
                f"{r['magnitude']:.3g}",
                _f(r["deviation_median_pct"], 3),
                _f(r["deviation_p90_pct"], 3),
            ]
            for r in f16["rows"]
        ],
    )
    lines += ["", "## Where the paper's captions and text disagree", ""]
    lines += [f"- {d}" for d in res["disagreements"]]
    lines += ["", "## Settings the paper leaves open (our guesses)", ""]
    lines += [f"- {g}" for g in res["guesses"]]
    lines += ["", "Figures: " + ", ".join(f"`{name}`" for name in res["figures"]), ""]
    return "\n".join(lines)


def plots(res: dict[str, Any], out: Path) -> list[str]:
    """Write the PNGs; return their file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[str] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(name)

    tab = res["tables"]
    levels = PAPER["table_5_4"]["levels_pct"]
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    ours = np.asarray(tab["single"]["angles"])
    for k, name in enumerate(ANGLE_NAMES):
        colour = f"C{k}"
        axes[0].plot(levels, PAPER["table_5_4"]["recovered"][k], "x--", color=colour, lw=0.8)
        axes[0].plot(levels, ours[:, k], "o-", color=colour, ms=3, label=name)
        axes[0].axhline(PAPER["table_5_4"]["actual"][k], color=colour, ls=":", lw=0.6)
    axes[0].set(
        xlabel="noise (% of the weight)",
        ylabel="recovered angle (rad)",
        title="table 5.4: paper (x, dashed) and ours (o)",
    )
    axes[0].legend(fontsize=7, ncol=4)
    p55 = PAPER["table_5_5"]
    axes[1].plot(levels, p55["optimized"], "x--", color="C0", label="optimized, paper")
    axes[1].plot(levels, p55["average"], "x--", color="C1", label="average, paper")
    axes[1].plot(levels, tab["single"]["weight"], "o-", color="C0", label="optimized, ours")
    axes[1].plot(levels, tab["single"]["average_weight"], "o-", color="C1", label="average, ours")
    axes[1].fill_between(
        levels,
        [r["weight_p10"] for r in tab["rows"]],
        [r["weight_p90"] for r in tab["rows"]],
        color="C0",
        alpha=0.15,
        label="optimized, ours p10-p90",
    )
    axes[1].set(xlabel="noise (% of the weight)", ylabel="weight (N)", title="table 5.5")
    axes[1].legend(fontsize=7)
    save(fig, "calibration_paper_tables_5_4_5_5.png")

    cfg = res["meta"]["config"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, t in zip(axes, THRESHOLDS, strict=True):
        for k, n in enumerate(cfg["noise_levels"]):
            sel = [r for r in res["fig_5_13"] if r["noise"] == n]
            ax.plot(
                [r["magnitude"] for r in sel],
                [r[f"pct_{t}"] for r in sel],
                "o-",
                ms=3,
                color=f"C{k}",
                label=f"noise {round(100 * n)} %",
            )
        ax.set(xlabel="error magnitude (rad)", ylabel="percent corrected", title=f"5.13, {t} rad")
        ax.legend(fontsize=7)
    save(fig, "calibration_paper_fig5_13.png")

    noises = cfg["bias_noises"]
    fig, axes = plt.subplots(2, len(noises), figsize=(4.5 * len(noises), 7), sharey=True)
    axes = np.asarray(axes).reshape(2, len(noises))
    for j, n in enumerate(noises):
        for i, t in enumerate(THRESHOLDS):
            ax = axes[i, j]
            for k, b in enumerate([0.0, *cfg["biases"]]):
                sel = [r for r in res["fig_5_14_15"] if r["noise"] == n and r["bias"] == b]
                sel.sort(key=lambda r: r["magnitude"])
                ax.plot(
                    [r["magnitude"] for r in sel],
                    [r[f"pct_{t}"] for r in sel],
                    "o-",
                    ms=3,
                    color=f"C{k}",
                    label=f"bias {round(100 * b)} %",
                )
            ax.set(
                xlabel="error magnitude (rad)",
                ylabel="percent corrected",
                title=f"noise {round(100 * n)} %, {t} rad",
            )
            ax.legend(fontsize=7)
    save(fig, "calibration_paper_fig5_14_15.png")

    f16 = res["fig_5_16"]["rows"]
    fig, ax = plt.subplots(figsize=(6, 4))
    xs = [r["magnitude"] for r in f16]
    ax.loglog(xs, [max(r["deviation_median_pct"], 1e-12) for r in f16], "o-", label="median")
    ax.loglog(xs, [max(r["deviation_p90_pct"], 1e-12) for r in f16], "s--", label="p90")
    ax.axvline(1e-2, color="grey", ls=":", lw=0.8, label="paper: acceptable below 1e-2 rad")
    ax.set(xlabel="error magnitude (rad)", ylabel="deviation (% of the error)", title="5.16")
    ax.legend(fontsize=8)
    save(fig, "calibration_paper_fig5_16.png")
    return written
