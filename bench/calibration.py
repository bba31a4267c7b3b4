"""Benchmark of fingertip frame self-calibration (the studies of chapter 5 of Siegel 1991).

Run ``python bench/calibration.py [--quick] [--out DIR]`` (default ``bench/results/``).  Writes
``calibration_results.json``, ``calibration_summary.md`` and ``calibration_*.png`` and prints a
summary table.  Every trial is simulated with :func:`~.wrench_sim.simulate_wrenches`
(3 tips, 100 N object, internal squeeze 3x the weight, orientations uniform over SO(3), weight
unknown unless stated) and solved through the public wire path
(``calibration_request_from_dict`` + ``calibrate``).

Error of a trial: the largest, over the tips, geodesic angle between the estimated and the true
correction, both in the solver's gauge.  Success: the solver converged and that error is below
the threshold (0.1 rad and 0.2 rad, as in the paper's figure 5.13).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from graspose.core.calibration.fit import CalibrationResult, calibrate
from graspose.core.calibration.wrench_sim import random_tip_errors, simulate_wrenches
from graspose.wire_json import calibration_request_from_dict

FloatArray = NDArray[np.float64]

WEIGHT = 100.0
N_TIPS = 3
N_SAMPLES = 50
#: The paper's table 5.4 applies these eight recoverable angles; here they are rotation-vector
#: components in our gauge (tip 0 has no z component).
PAPER_ERRORS = np.array([[-0.1, -0.2, 0.0], [-0.1, 0.1, 0.2], [-0.2, 0.3, -0.2]])
THRESHOLDS = (0.1, 0.2)
DEFAULT_OUT = Path(__file__).resolve().parent / "results"


# --------------------------------------------------------------------------- one trial


def angle_error(result: CalibrationResult, truth: FloatArray) -> float:
    """Largest geodesic angle (rad) between estimated and true corrections over the tips."""
    delta = Rotation.from_rotvec(result.rotation_vectors) * Rotation.from_rotvec(truth).inv()
    return float(np.max(delta.magnitude()))


def trial(
    seed: int,
    *,
    errors: FloatArray | None = None,
    magnitude: float = 0.3,
    noise: float = 0.0,
    bias: float = 0.0,
    frame: str = "world",
    method: str = "lm",
    n_samples: int = N_SAMPLES,
    weight_known: bool = False,
) -> dict[str, Any]:
    """Simulate and solve one calibration; return its figures."""
    rng = np.random.default_rng(10_000 + seed)
    tip_errors = random_tip_errors(N_TIPS, magnitude, rng) if errors is None else errors
    request, truth = simulate_wrenches(
        N_TIPS,
        n_samples,
        WEIGHT,
        tip_errors,
        noise,
        bias,
        frame,
        seed,
        weight_known=weight_known,
        method=method,
    )
    parsed = calibration_request_from_dict(request)
    result = calibrate(parsed)
    err = angle_error(result, truth.gauged_corrections)
    diff = (result.rotation_vectors - truth.gauged_corrections).ravel()
    std = result.rotation_vector_std.ravel()
    informative = np.all(np.isfinite(std)) and result.sigma > 1e-9 * WEIGHT
    z = np.abs(diff[std > 0] / std[std > 0]) if informative else None
    corrected = result.correct(parsed.forces, parsed.hand_rotations)
    return {
        "error": err,
        "converged": result.converged,
        "weight": result.weight,
        # the paper's "average" weight: mean magnitude of the corrected force sums
        "average_weight": float(np.mean(np.linalg.norm(corrected.sum(axis=1), axis=1))),
        "predicted": float(np.max(np.sqrt(np.sum(result.rotation_vector_std**2, axis=1)))),
        "z_within_3": None if z is None else float(np.mean(z < 3.0)),
        "rotation_vectors": result.rotation_vectors,
        "iterations": result.iterations,
    }


def coverage(runs: Sequence[dict[str, Any]]) -> float | None:
    """Fraction of rotation components within 3 standard errors (None without noise)."""
    values = [r["z_within_3"] for r in runs if r["z_within_3"] is not None]
    return float(np.mean(values)) if values else None


def success_rate(rows: Sequence[dict[str, Any]], threshold: float) -> float:
    return float(np.mean([r["converged"] and r["error"] < threshold for r in rows]))


def percentile(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q))


# --------------------------------------------------------------------------- studies


def noise_study(trials: int) -> dict[str, Any]:
    """Tables 5.4-5.5: recovered angles and weight against noise 0-50 %."""
    levels = [round(0.05 * k, 2) for k in range(11)]
    single = [trial(0, errors=PAPER_ERRORS, noise=n) for n in levels]
    free = np.ones(3 * N_TIPS, dtype=bool)
    free[2] = False
    rows = []
    for noise in levels:
        runs = [trial(s, errors=PAPER_ERRORS, noise=noise) for s in range(trials)]
        rows.append(
            {
                "noise": noise,
                "error_median": percentile([r["error"] for r in runs], 50),
                "error_p90": percentile([r["error"] for r in runs], 90),
                "predicted_median": percentile([r["predicted"] for r in runs], 50),
                "weight_error_median_n": percentile([abs(r["weight"] - WEIGHT) for r in runs], 50),
                "average_weight_error_median_n": percentile(
                    [abs(r["average_weight"] - WEIGHT) for r in runs], 50
                ),
                "z_within_3": coverage(runs),
                "converged": float(np.mean([r["converged"] for r in runs])),
            }
        )
    return {
        "levels": levels,
        "true_angles": PAPER_ERRORS.ravel()[free].tolist(),
        "single_trial_angles": [r["rotation_vectors"].ravel()[free].tolist() for r in single],
        "single_trial_weight": [r["weight"] for r in single],
        "single_trial_average_weight": [r["average_weight"] for r in single],
        "trials": trials,
        "rows": rows,
    }


MAGNITUDES = [round(0.1 * k, 1) for k in range(1, 15)]
MAGNITUDE_NOISES = (0.0, 0.05, 0.1, 0.3, 0.5)


def magnitude_study(trials: int, methods: Sequence[str]) -> dict[str, Any]:
    """Figure 5.13: success rate against error magnitude, random directions, several noises."""
    rows = []
    for method in methods:
        for noise in MAGNITUDE_NOISES:
            for magnitude in MAGNITUDES:
                runs = [
                    trial(s, magnitude=magnitude, noise=noise, method=method) for s in range(trials)
                ]
                rows.append(
                    {
                        "method": method,
                        "noise": noise,
                        "magnitude": magnitude,
                        **{f"success_{t}": success_rate(runs, t) for t in THRESHOLDS},
                        "error_median": percentile([r["error"] for r in runs], 50),
                    }
                )
    return {"trials": trials, "rows": rows}


def bias_study(trials: int) -> dict[str, Any]:
    """Figures 5.14-5.15: success rate against error magnitude with sensor bias.

    Noise 10 and 20 % as the thesis text has them (line 1964); the figures' captions say 20 and
    30 % (lines 1977, 1982).  Tip-force scale: ``graspose experiments calibration`` runs all
    three levels on the paper's weight scale.
    """
    rows = []
    for noise in (0.1, 0.2):
        for bias in (0.0, 0.05, 0.10, 0.15):
            for magnitude in MAGNITUDES:
                runs = [
                    trial(s, magnitude=magnitude, noise=noise, bias=bias) for s in range(trials)
                ]
                rows.append(
                    {
                        "noise": noise,
                        "bias": bias,
                        "magnitude": magnitude,
                        **{f"success_{t}": success_rate(runs, t) for t in THRESHOLDS},
                        "error_median": percentile([r["error"] for r in runs], 50),
                    }
                )
    return {"trials": trials, "rows": rows}


def linear_study(trials: int) -> dict[str, Any]:
    """Figure 5.16: percent deviation of the small-angle solve against the error magnitude."""
    magnitudes = np.logspace(-4, math.log10(1.4), 13).tolist()
    rows = []
    for method in ("linear", "iterated", "lm"):
        for magnitude in magnitudes:
            runs = [trial(s, magnitude=magnitude, method=method) for s in range(trials)]
            deviations = [100.0 * r["error"] / magnitude for r in runs]
            rows.append(
                {
                    "method": method,
                    "magnitude": magnitude,
                    "deviation_median_pct": percentile(deviations, 50),
                    "deviation_p90_pct": percentile(deviations, 90),
                }
            )
    linear = [r for r in rows if r["method"] == "linear"]

    def first_above(limit: float) -> float | None:
        """Magnitude where the median deviation crosses ``limit`` (log-log interpolation)."""
        for lo, hi in itertools.pairwise(linear):
            if lo["deviation_median_pct"] <= limit < hi["deviation_median_pct"]:
                x0, x1 = math.log(lo["magnitude"]), math.log(hi["magnitude"])
                y0 = math.log(lo["deviation_median_pct"])
                y1 = math.log(hi["deviation_median_pct"])
                return math.exp(x0 + (math.log(limit) - y0) * (x1 - x0) / (y1 - y0))
        return None

    return {
        "trials": trials,
        "rows": rows,
        "linear_deviation_above_1pct_at": first_above(1.0),
        "linear_deviation_above_10pct_at": first_above(10.0),
    }


def samples_study(trials: int) -> dict[str, Any]:
    """Angle and weight error against the number of samples."""
    rows = []
    for noise in (0.1, 0.2):
        for n in (5, 10, 15, 20, 30, 50, 100, 200):
            runs = [trial(s, noise=noise, n_samples=n) for s in range(trials)]
            rows.append(
                {
                    "noise": noise,
                    "n_samples": n,
                    "error_median": percentile([r["error"] for r in runs], 50),
                    "error_p90": percentile([r["error"] for r in runs], 90),
                    "predicted_median": percentile([r["predicted"] for r in runs], 50),
                    "weight_error_median_n": percentile(
                        [abs(r["weight"] - WEIGHT) for r in runs], 50
                    ),
                    "success_0.1": success_rate(runs, 0.1),
                }
            )
    return {"trials": trials, "rows": rows}


def frame_study(trials: int) -> dict[str, Any]:
    """World- versus hand-frame error model at the same noise (the lever-arm weakness)."""
    rows = []
    for frame in ("world", "hand"):
        for noise in (0.0, 0.001, 0.01, 0.05, 0.1):
            runs = [trial(s, noise=noise, frame=frame) for s in range(trials)]
            rows.append(
                {
                    "frame": frame,
                    "noise": noise,
                    "error_median": percentile([r["error"] for r in runs], 50),
                    "error_p90": percentile([r["error"] for r in runs], 90),
                    "z_within_3": coverage(runs),
                    "weight_error_median_n": percentile(
                        [abs(r["weight"] - WEIGHT) for r in runs], 50
                    ),
                }
            )
    return {"trials": trials, "rows": rows}


def timing_study(repeats: int) -> dict[str, Any]:
    """Solve time of 3 tips x 50 samples (10 % noise, 0.3 rad errors, weight unknown)."""
    rows = []
    cases: list[tuple[str, str, str, bool]] = [
        ("lm", "world", "linear", False),
        ("lm", "world", "linear", True),
        ("iterated", "world", "linear", False),
        ("linear", "world", "linear", False),
        ("lm", "world", "soft_l1", False),
        ("lm", "hand", "linear", False),
    ]
    for method, frame, loss, with_parse in cases:
        request, _ = simulate_wrenches(
            N_TIPS,
            N_SAMPLES,
            WEIGHT,
            random_tip_errors(N_TIPS, 0.3, np.random.default_rng(1)),
            0.1,
            0.0,
            frame,
            1,
            weight_known=False,
            method=method,
            loss=loss,
        )
        parsed = calibration_request_from_dict(request)
        run = _runner(request, parsed, with_parse)
        for _ in range(5):
            run()
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            result = run()
            times.append(1e3 * (time.perf_counter() - start))
        rows.append(
            {
                "method": method,
                "frame": frame,
                "loss": loss,
                "includes_parse": with_parse,
                "p50_ms": percentile(times, 50),
                "p99_ms": percentile(times, 99),
                "iterations": result.iterations,
            }
        )
    return {"repeats": repeats, "rows": rows}


def _runner(
    request: dict[str, Any], parsed: Any, with_parse: bool
) -> Callable[[], CalibrationResult]:
    def solve_dict() -> CalibrationResult:
        return calibrate(calibration_request_from_dict(request))

    def solve_parsed() -> CalibrationResult:
        return calibrate(parsed)

    return solve_dict if with_parse else solve_parsed


# --------------------------------------------------------------------------- output


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def plots(results: dict[str, Any], out: Path) -> list[str]:
    written = []

    noise = results["noise"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    levels = [100 * n for n in noise["levels"]]
    angles = np.array(noise["single_trial_angles"])
    for k in range(angles.shape[1]):
        line = axes[0].plot(levels, angles[:, k], marker="o", ms=3)[0]
        axes[0].axhline(noise["true_angles"][k], color=line.get_color(), ls=":", lw=0.8)
    axes[0].set(xlabel="noise (%)", ylabel="recovered component (rad)", title="one trial (5.4)")
    rows = noise["rows"]
    axes[1].plot(levels, [r["error_median"] for r in rows], "o-", label="median")
    axes[1].plot(levels, [r["error_p90"] for r in rows], "s--", label="p90")
    axes[1].plot(levels, [r["predicted_median"] for r in rows], "k:", label="predicted (SE)")
    axes[1].set(xlabel="noise (%)", ylabel="max tip angle error (rad)", title="angle error")
    axes[1].legend()
    axes[2].plot(levels, [r["weight_error_median_n"] for r in rows], "o-", label="optimized")
    axes[2].plot(levels, [r["average_weight_error_median_n"] for r in rows], "s--", label="average")
    axes[2].set(xlabel="noise (%)", ylabel="|weight error| (% of 100 N)", title="weight (5.5)")
    axes[2].legend()
    fig.tight_layout()
    written.append(_save(fig, out / "calibration_noise.png"))

    mag = results["magnitude"]["rows"]
    methods = sorted({r["method"] for r in mag})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, t in zip(axes, THRESHOLDS, strict=True):
        for method in methods:
            for k, n in enumerate(MAGNITUDE_NOISES):
                sel = [r for r in mag if r["method"] == method and r["noise"] == n]
                ax.plot(
                    [r["magnitude"] for r in sel],
                    [100 * r[f"success_{t}"] for r in sel],
                    "o-" if method == "lm" else "x--",
                    color=f"C{k}",
                    ms=3,
                    label=f"{method}, noise {int(100 * n)} %",
                )
        ax.set(xlabel="error magnitude (rad)", ylabel="success (%)", title=f"threshold {t} rad")
        ax.legend(fontsize=7)
    fig.tight_layout()
    written.append(_save(fig, out / "calibration_magnitude.png"))

    bias = results["bias"]["rows"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, n in zip(axes, (0.1, 0.2), strict=True):
        for b in (0.0, 0.05, 0.10, 0.15):
            sel = [r for r in bias if r["noise"] == n and r["bias"] == b]
            ax.plot(
                [r["magnitude"] for r in sel],
                [100 * r["success_0.1"] for r in sel],
                "o-",
                ms=3,
                label=f"bias {round(100 * b)} %",
            )
        ax.set(
            xlabel="error magnitude (rad)",
            ylabel="success, threshold 0.1 rad (%)",
            title=f"noise {int(100 * n)} %",
        )
        ax.legend(fontsize=8)
    fig.tight_layout()
    written.append(_save(fig, out / "calibration_bias.png"))

    lin = results["linear"]["rows"]
    fig, ax = plt.subplots(figsize=(6, 4))
    for method in ("linear", "iterated", "lm"):
        sel = [r for r in lin if r["method"] == method]
        ax.loglog(
            [r["magnitude"] for r in sel],
            [max(r["deviation_median_pct"], 1e-12) for r in sel],
            "o-",
            ms=3,
            label=method,
        )
    ax.axhline(1.0, color="grey", ls=":", lw=0.8)
    ax.set(xlabel="error magnitude (rad)", ylabel="deviation (% of the error)", title="5.16")
    ax.legend()
    fig.tight_layout()
    written.append(_save(fig, out / "calibration_linear.png"))

    smp = results["samples"]["rows"]
    fig, ax = plt.subplots(figsize=(6, 4))
    for n in (0.1, 0.2):
        sel = [r for r in smp if r["noise"] == n]
        xs = [r["n_samples"] for r in sel]
        ax.loglog(xs, [r["error_median"] for r in sel], "o-", label=f"median, noise {n:.0%}")
        ax.loglog(xs, [r["predicted_median"] for r in sel], "k:", lw=0.8)
    ax.set(xlabel="samples", ylabel="max tip angle error (rad)", title="error vs samples")
    ax.legend()
    fig.tight_layout()
    written.append(_save(fig, out / "calibration_samples.png"))
    return written


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}"


def _save(fig: Any, path: Path) -> str:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def summary_markdown(results: dict[str, Any]) -> str:
    meta = results["meta"]
    parts = [
        "# Calibration benchmark",
        "",
        f"Command: `{meta['command']}`  ",
        f"Machine: {meta['machine']}; Python {meta['python']}; numpy {meta['numpy']}, "
        f"scipy {meta['scipy']}; wall time {meta['seconds']:.0f} s.",
        "",
        "Setup: 3 tips, 100 N object, internal squeeze 3x the weight, orientations uniform over "
        "SO(3), 50 samples, weight unknown, `lm` unless stated.  Error = largest geodesic angle "
        "over the tips between estimated and true correction (solver's gauge).  Success = "
        "converged and error below the threshold.",
        "",
        "## Timing (3 tips x 50 samples)",
        "",
        md_table(
            ["method", "frame", "loss", "parse incl.", "p50 ms", "p99 ms", "iterations"],
            [
                [
                    r["method"],
                    r["frame"],
                    r["loss"],
                    r["includes_parse"],
                    r["p50_ms"],
                    r["p99_ms"],
                    r["iterations"],
                ]
                for r in results["timing"]["rows"]
            ],
        ),
        "",
        "## Noise (tables 5.4-5.5)",
        "",
        "One trial, the recovered rotation-vector components (truth in the first column):",
        "",
    ]
    noise = results["noise"]
    header = ["truth"] + [f"{round(100 * n)} %" for n in noise["levels"]]
    angles = np.array(noise["single_trial_angles"])
    table = [[noise["true_angles"][k], *angles[:, k].tolist()] for k in range(angles.shape[1])]
    table.append(["weight (opt.)", *noise["single_trial_weight"]])
    table.append(["weight (avg.)", *noise["single_trial_average_weight"]])
    parts += [md_table(header, table), ""]
    parts += [
        f"Over {noise['trials']} trials per level:",
        "",
        md_table(
            [
                "noise",
                "err median",
                "err p90",
                "predicted SE",
                "|W err| opt. (N = %)",
                "|W err| avg. (N = %)",
                "3-sigma coverage",
            ],
            [
                [
                    r["noise"],
                    r["error_median"],
                    r["error_p90"],
                    r["predicted_median"],
                    r["weight_error_median_n"],
                    r["average_weight_error_median_n"],
                    r["z_within_3"],
                ]
                for r in noise["rows"]
            ],
        ),
        "",
        "## Success against error magnitude (figure 5.13)",
        "",
    ]
    mag = results["magnitude"]
    parts.append(f"{mag['trials']} trials per cell, random directions; success % at 0.1 / 0.2 rad.")
    parts.append("")
    methods = sorted({r["method"] for r in mag["rows"]})
    header = ["magnitude"] + [f"{m} {int(100 * n)} %" for m in methods for n in MAGNITUDE_NOISES]
    table = []
    for magnitude in MAGNITUDES:
        row: list[Any] = [magnitude]
        for m in methods:
            for n in MAGNITUDE_NOISES:
                r = next(
                    x
                    for x in mag["rows"]
                    if x["method"] == m and x["noise"] == n and x["magnitude"] == magnitude
                )
                row.append(f"{100 * r['success_0.1']:.0f} / {100 * r['success_0.2']:.0f}")
        table.append(row)
    parts += [md_table(header, table), "", "## Sensor bias (figures 5.14-5.15)", ""]
    bias = results["bias"]
    parts.append(f"{bias['trials']} trials per cell; success % at 0.1 rad.")
    parts.append("")
    header = ["magnitude"] + [
        f"noise {int(100 * n)} % bias {round(100 * b)} %"
        for n in (0.1, 0.2)
        for b in (0.0, 0.05, 0.10, 0.15)
    ]
    table = []
    for magnitude in MAGNITUDES:
        row = [magnitude]
        for n in (0.1, 0.2):
            for b in (0.0, 0.05, 0.10, 0.15):
                r = next(
                    x
                    for x in bias["rows"]
                    if x["noise"] == n and x["bias"] == b and x["magnitude"] == magnitude
                )
                row.append(f"{100 * r['success_0.1']:.0f}")
        table.append(row)
    parts += [md_table(header, table), "", "## Small-angle solve (figure 5.16)", ""]
    lin = results["linear"]
    parts.append(
        f"Noise-free, {lin['trials']} trials per point; median deviation = error / magnitude. "
        f"`linear` exceeds 1 % at {_fmt(lin['linear_deviation_above_1pct_at'])} rad and 10 % "
        f"at {_fmt(lin['linear_deviation_above_10pct_at'])} rad (interpolated)."
    )
    parts.append("")
    mags = sorted({r["magnitude"] for r in lin["rows"]})
    table = []
    for magnitude in mags:
        row = [magnitude]
        for m in ("linear", "iterated", "lm"):
            r = next(x for x in lin["rows"] if x["method"] == m and x["magnitude"] == magnitude)
            row.append(r["deviation_median_pct"])
        table.append(row)
    parts += [
        md_table(["magnitude (rad)", "linear %", "iterated %", "lm %"], table),
        "",
        "## Number of samples",
        "",
    ]
    smp = results["samples"]
    parts += [
        md_table(
            ["noise", "samples", "err median", "err p90", "predicted SE", "|W err| (N)", "success"],
            [
                [
                    r["noise"],
                    r["n_samples"],
                    r["error_median"],
                    r["error_p90"],
                    r["predicted_median"],
                    r["weight_error_median_n"],
                    r["success_0.1"],
                ]
                for r in smp["rows"]
            ],
        ),
        "",
        "## World- versus hand-frame error model",
        "",
        md_table(
            ["frame", "noise", "err median", "err p90", "3-sigma coverage", "|W err| (N)"],
            [
                [
                    r["frame"],
                    r["noise"],
                    r["error_median"],
                    r["error_p90"],
                    r["z_within_3"],
                    r["weight_error_median_n"],
                ]
                for r in results["frame"]["rows"]
            ],
        ),
        "",
        "Figures: " + ", ".join(f"`{name}`" for name in results["figures"]),
        "",
    ]
    return "\n".join(parts)


def stdout_summary(results: dict[str, Any]) -> str:
    lines = ["calibration benchmark summary", ""]
    t = results["timing"]["rows"]
    lines.append(f"{'case':38s} {'p50 ms':>8s} {'p99 ms':>8s}")
    for r in t:
        name = f"{r['method']}/{r['frame']}/{r['loss']}" + (
            " +parse" if r["includes_parse"] else ""
        )
        lines.append(f"{name:38s} {r['p50_ms']:8.2f} {r['p99_ms']:8.2f}")
    lines.append("")
    lines.append(
        f"{'noise':>6s} {'err median':>11s} {'err p90':>9s} {'|W err| N':>10s} {'cover3':>7s}"
    )
    for r in results["noise"]["rows"]:
        lines.append(
            f"{r['noise']:6.2f} {r['error_median']:11.4f} {r['error_p90']:9.4f} "
            f"{r['weight_error_median_n']:10.2f} {_fmt(r['z_within_3']):>7s}"
        )
    lin = results["linear"]
    lines.append("")
    lines.append(
        f"linear (small-angle) deviation > 1 % from {_fmt(lin['linear_deviation_above_1pct_at'])} "
        f"rad, > 10 % from {_fmt(lin['linear_deviation_above_10pct_at'])} rad"
    )
    mag = [r for r in results["magnitude"]["rows"] if r["method"] == "lm" and r["noise"] == 0.1]
    lines.append(
        "lm success (0.1 rad, 10 % noise) by magnitude: "
        + ", ".join(f"{r['magnitude']}:{100 * r['success_0.1']:.0f}%" for r in mag)
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small trial counts (< 60 s)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="results directory")
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    q = args.quick
    started = time.perf_counter()
    results: dict[str, Any] = {
        "timing": timing_study(60 if q else 300),
        "noise": noise_study(8 if q else 50),
        "magnitude": magnitude_study(10 if q else 100, ("lm",) if q else ("lm", "iterated")),
        "bias": bias_study(6 if q else 50),
        "linear": linear_study(5 if q else 20),
        "samples": samples_study(8 if q else 50),
        "frame": frame_study(5 if q else 20),
    }
    seconds = time.perf_counter() - started
    results["meta"] = {
        "command": "python bench/calibration.py" + (" --quick" if q else ""),
        "quick": q,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores ({platform.platform()})",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": __import__("scipy").__version__,
        "seconds": seconds,
    }
    results["figures"] = plots(results, out)
    (out / "calibration_results.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "calibration_summary.md").write_text(summary_markdown(results))
    print(stdout_summary(results))
    print(
        f"\nwrote {out}/calibration_results.json, calibration_summary.md and "
        f"{len(results['figures'])} figures in {seconds:.0f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
