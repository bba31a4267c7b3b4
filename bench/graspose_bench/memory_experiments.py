"""The paper's memory experiments (Siegel 1991, §4.4.5 and §4.5.2), measured on graspose.

- Haptic information against links per finger (its figure 4.21), against bucket width (4.22)
  and with binary link-contact sensing against without (4.23), from object-space memories of
  two-finger hands with 2-5 equal links per finger (total finger length constant).
- Interpolation accuracy: held-out predictions of an exemplar configuration (table 4.1), error
  against the number of samples (figures 4.8-4.9) and coefficient stability (4.10).
- The on-demand hand-space memory fed a stream of grasps: hit rate and size as it grows.
- Agreement of the memory modes with the exact search on held-out grasps.

Ambiguity is counted over *families*: entries of one bucket that share a contact configuration
are continuous variants of one pose (the paper merges such families too), so a bucket's
population is its number of distinct configurations.  An entry is unambiguous at threshold
``t`` when its bucket holds at most ``t`` families.

Run ``graspose experiments memory --out DIR [--quick]`` (see :mod:`graspose.memory_cli`).
"""

from __future__ import annotations

import json
import math
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import GraspSimulationError
from graspose.core.memory.answer import precomputed_answer
from graspose.core.memory.grid import GridEntry, PoseGrid, workspace_grid
from graspose.core.memory.interpolation import (
    InsufficientSamplesError,
    build_interpolation,
    configuration_arrays,
    error_vs_samples,
    fit_polynomial,
    group_by_configuration,
    held_out,
    interpolate_answer,
    lower_limits,
    n_coefficients,
)
from graspose.core.memory.precomputed import ObjectSpaceMemory, build_object_space_memory
from graspose.core.model import (
    Contact,
    Finger,
    GraspReading,
    Hand,
    Link,
    ObjectModel,
    Palm,
    Pose,
    SolveOptions,
    SolveResult,
)
from graspose.core.simulation.grasp import simulate_grasp
from graspose.core.simulation.scenarios import pose_equivalent
from graspose.core.solver.resolve import resolve
from graspose.core.solver.search import solve
from graspose.core.solver.verify import make_context, tolerances_for, verify_poses
from graspose.wire_json import contact_to_dict
from memory_store.object_space_file import memory_size_bytes

FloatArray = NDArray[np.float64]
Triple = tuple[Contact, Contact, Contact]
Log = Callable[[str], None]

#: The fixed part of the haptic-information experiments (the examples' pentagon).
PENTAGON = ObjectModel(
    id="pentagon",
    vertices=((-0.016, -0.019), (0.019, -0.015), (0.024, 0.009), (0.002, 0.024), (-0.022, 0.006)),
)


@dataclass(frozen=True)
class ExperimentConfig:
    """Sizes of one run (``quick`` for CI)."""

    step_xy: float
    step_theta: float
    interp_step_xy: float
    interp_step_theta: float
    links: tuple[int, ...]
    scales: tuple[float, ...]
    ambiguity_scale: float
    stream: int
    held_out: int
    workers: int
    seed: int

    @classmethod
    def quick(cls, workers: int = 1, seed: int = 2026) -> ExperimentConfig:
        return cls(
            0.01,
            math.pi / 6,
            0.0075,
            math.pi / 9,
            (2, 3, 4, 5),
            (0.005, 0.01, 0.02, 0.05, 0.1),
            0.02,
            40,
            12,
            workers,
            seed,
        )

    @classmethod
    def full(cls, workers: int = 2, seed: int = 2026) -> ExperimentConfig:
        return cls(
            0.005,
            math.pi / 18,
            0.005,
            math.pi / 18,
            (2, 3, 4, 5),
            (0.005, 0.01, 0.02, 0.05, 0.1),
            0.02,
            300,
            100,
            workers,
            seed,
        )


def links_hand(n_links: int, finger_length: float = 0.09, palm_width: float = 0.1) -> Hand:
    """Two opposed fingers of ``n_links`` equal links, ``finger_length`` long in total."""
    half = palm_width / 2
    fingers = []
    for side, name in ((-1, "left"), (1, "right")):
        links = tuple(Link(finger_length / n_links, 0.01) for _ in range(n_links))
        limits = ((-0.5, 1.6), *(((0.0, 1.6),) * (n_links - 1)))
        fingers.append(Finger(name, (side * half, 0.0), math.pi / 2, side, links, limits))
    return Hand(Palm((-half, 0.0), (half, 0.0), 0.02), tuple(fingers))


# --------------------------------------------------------------------------- ambiguity


def bucket_families(
    entries: Sequence[GridEntry], scale: float, sensing: bool, flags: bool = True
) -> tuple[list[int], dict[Any, set[Any]]]:
    """Per entry, the number of families in its bucket; and bucket -> families.

    The bucket holds the quantised joint angles, the torque flags (unless ``flags`` is false:
    the paper's hand shape, joint angles alone) and, with ``sensing``, the binary link / palm
    contact flags.
    """
    buckets: dict[Any, set[Any]] = {}
    keys = []
    for e in entries:
        key: Any = (
            tuple(math.floor(a / scale) for a in e.q),
            e.flags if flags else None,
            (e.link_contacts, e.palm_contact) if sensing else None,
        )
        family = (e.object_id, frozenset(e.contacts))
        buckets.setdefault(key, set()).add(family)
        keys.append(key)
    return [len(buckets[k]) for k in keys], buckets


def unambiguous_share(
    entries: Sequence[GridEntry],
    scale: float,
    threshold: int,
    sensing: bool = False,
    flags: bool = True,
) -> float:
    """Percent of entries whose bucket holds at most ``threshold`` families."""
    counts, _ = bucket_families(entries, scale, sensing, flags)
    return 100.0 * float(np.mean(np.array(counts) <= threshold)) if counts else 0.0


def population_histogram(
    entries: Sequence[GridEntry], scale: float, sensing: bool, flags: bool = True
) -> dict[int, int]:
    """Bucket population (families) -> total entries in buckets of that population (fig 4.23)."""
    counts, _ = bucket_families(entries, scale, sensing, flags)
    out: dict[int, int] = {}
    for c in counts:
        out[c] = out.get(c, 0) + 1
    return dict(sorted(out.items()))


# --------------------------------------------------------------------------- on-demand memory


@dataclass
class OnDemandMemory:
    """The on-demand hand-space memory, in process: bucket -> stored (object_id, triple).

    A query tries the scales finest first and re-solves the stored triples with ``resolve``;
    a hit is a resolve that returns a candidate.  A miss runs the search and stores its
    candidates' triples under the query's bucket at every scale.
    """

    hand: Hand
    objects: tuple[ObjectModel, ...]
    scales: tuple[float, ...]
    options: SolveOptions
    store: dict[tuple[int, tuple[int, ...], tuple[bool | None, ...]], list[tuple[str, Triple]]]

    def keys(
        self, reading: GraspReading
    ) -> list[tuple[int, tuple[int, ...], tuple[bool | None, ...]]]:
        flags = tuple(f for row in reading.torque_flags for f in row)
        q = [a for row in reading.joint_angles for a in row]
        return [(i, tuple(math.floor(a / s) for a in q), flags) for i, s in enumerate(self.scales)]

    def query(self, reading: GraspReading) -> tuple[bool, SolveResult]:
        keys = self.keys(reading)
        for key in keys:
            stored = self.store.get(key)
            if stored:
                result = resolve(self.hand, self.objects, reading, self.options, stored)
                if result.candidates:
                    return True, result
        result = solve(self.hand, self.objects, reading, self.options)
        triples = [(c.object_id, c.triple) for c in result.candidates if c.triple is not None]
        if triples:
            for key in keys:
                bucket = self.store.setdefault(key, [])
                bucket.extend(t for t in triples if t not in bucket)
        return False, result

    def size_bytes(self) -> int:
        return sum(
            len(json.dumps([o, [contact_to_dict(c) for c in t]])) + 48
            for v in self.store.values()
            for o, t in v
        )


def random_grasps(
    hand: Hand,
    obj: ObjectModel,
    grid: PoseGrid,
    n: int,
    rng: np.random.Generator,
    min_contacts: int = 1,
    nominal: int = 0,
    scatter: tuple[float, float] = (0.0002, 0.003),
) -> list[tuple[Pose, GraspReading]]:
    """``n`` grasps with at least ``min_contacts`` contacts.

    Poses are uniform inside the grid's bounds, or, with ``nominal > 0``, re-grasps: normal
    scatter ``scatter = (m, rad)`` around ``nominal`` placements drawn uniformly first.
    """
    centres: list[Pose] = []
    while len(centres) < nominal:
        c = random_grasps(hand, obj, grid, 1, rng, min_contacts)[0][0]
        centres.append(c)
    out: list[tuple[Pose, GraspReading]] = []
    while len(out) < n:
        if centres:
            c = centres[int(rng.integers(len(centres)))]
            dx, dy = rng.normal(0.0, scatter[0], 2)
            pose = Pose(c.x + dx, c.y + dy, c.theta + float(rng.normal(0.0, scatter[1])))
        else:
            pose = Pose(
                float(rng.uniform(*grid.x)),
                float(rng.uniform(*grid.y)),
                float(rng.uniform(*grid.theta)),
            )
        try:
            g = simulate_grasp(hand, obj, pose)
        except GraspSimulationError:
            continue
        if len(g.contacts) >= min_contacts:
            out.append((pose, GraspReading(g.joint_angles, g.torque_flags)))
    return out


def stream_growth(
    hand: Hand,
    obj: ObjectModel,
    grid: PoseGrid,
    n: int,
    rng: np.random.Generator,
    scales: Sequence[float] = (0.002, 0.01, 0.05),
    nominal: int = 0,
) -> tuple[OnDemandMemory, list[dict[str, float]]]:
    """Feed ``n`` grasps to an on-demand memory; cumulative hit rate and size.

    ``nominal = 0``: uniformly random poses; else re-grasps around that many placements.
    """
    memory = OnDemandMemory(hand, (obj,), tuple(scales), SolveOptions(), {})
    rows = []
    hits = 0
    correct_hits = 0
    stream = random_grasps(hand, obj, grid, n, rng, nominal=nominal)
    for i, (pose, reading) in enumerate(stream, start=1):
        hit, result = memory.query(reading)
        hits += hit
        eps = 1e-6 * hand.scale
        correct_hits += hit and any(
            pose_equivalent(obj, c.pose, pose, eps) for c in result.candidates
        )
        rows.append(
            {
                "grasps": i,
                "hit_rate": 100.0 * hits / i,
                "hits_with_truth": correct_hits,
                "keys": len(memory.store),
                "triples": sum(len(v) for v in memory.store.values()),
                "bytes": memory.size_bytes(),
            }
        )
    return memory, rows


# --------------------------------------------------------------------------- runner


def _progress_log(log: Log, label: str) -> Callable[[int, int], None]:
    def show(done: int, total: int) -> None:
        if done == total:
            log(f"  {label}: {total} chunks")

    return show


def run(cfg: ExperimentConfig, out_dir: Path, log: Log = lambda s: None) -> dict[str, Any]:
    """Run every experiment, write ``memory_experiments.{json,md}`` and PNGs into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    res: dict[str, Any] = {
        "config": cfg.__dict__,
        "machine": {
            "cpus": _cpus(),
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
    }

    # ---- haptic information: links per finger, bucket width, sensing
    memories: dict[int, ObjectSpaceMemory] = {}
    for n in cfg.links:
        hand = links_hand(n)
        grid = workspace_grid(hand, cfg.step_xy, cfg.step_theta)
        mem = build_object_space_memory(
            hand,
            [PENTAGON],
            grid,
            scales=(cfg.ambiguity_scale,),
            workers=cfg.workers,
            find_triples=False,
            progress=_progress_log(log, f"{n}-link memory"),
        )
        memories[n] = mem
        log(f"{n} links: {len(grid)} poses, {len(mem.entries)} entries, {mem.build_seconds:.1f} s")
    thresholds = [1, 2, 3, 4]
    sc = cfg.ambiguity_scale
    res["fig4_21"] = {
        "scale": sc,
        "thresholds": thresholds,
        # the paper's hand shape: joint angles alone
        "share": {
            str(n): [unambiguous_share(m.entries, sc, t, flags=False) for t in thresholds]
            for n, m in memories.items()
        },
        # graspose's key: joint angles and torque flags
        "share_flags": {
            str(n): [unambiguous_share(m.entries, sc, t) for t in thresholds]
            for n, m in memories.items()
        },
        "entries": {str(n): len(m.entries) for n, m in memories.items()},
        "build_s": {str(n): m.build_seconds for n, m in memories.items()},
    }
    res["fig4_22"] = {
        "scales": list(cfg.scales),
        "share_unique": {
            str(n): [unambiguous_share(m.entries, s, 1, flags=False) for s in cfg.scales]
            for n, m in memories.items()
        },
        "share_unique_flags": {
            str(n): [unambiguous_share(m.entries, s, 1) for s in cfg.scales]
            for n, m in memories.items()
        },
    }
    variants = {
        "angles": {"sensing": False, "flags": False},
        "angles+flags": {"sensing": False, "flags": True},
        "angles+flags+link contacts": {"sensing": True, "flags": True},
    }
    res["fig4_23"] = {
        "scale": sc,
        "hands": {
            f"{n} links": {
                name: {
                    "histogram": population_histogram(memories[n].entries, sc, **kw),
                    "unique": unambiguous_share(memories[n].entries, sc, 1, **kw),
                }
                for name, kw in variants.items()
            }
            for n in cfg.links[:2]
        },
    }

    # ---- interpolation (two-link hand, memory with triples)
    hand = links_hand(2)
    grid = workspace_grid(hand, cfg.interp_step_xy, cfg.interp_step_theta)
    mem = build_object_space_memory(
        hand, [PENTAGON], grid, workers=cfg.workers, progress=_progress_log(log, "2-link memory")
    )
    log(f"interpolation memory: {len(mem.entries)} entries, {mem.build_seconds:.1f} s")
    res["build"] = {
        "poses": len(grid),
        "entries": len(mem.entries),
        "with_triple": sum(e.triple is not None for e in mem.entries),
        "bytes": memory_size_bytes(mem),
        "seconds": mem.build_seconds,
        "workers": cfg.workers,
    }
    model = build_interpolation(mem)
    res["interpolation"] = _interpolation_results(mem, rng)
    res["interpolation"]["fitted"] = len(model.fits)
    res["interpolation"]["refused"] = len(model.refused)
    res["interpolation"]["coefficients"] = model.n_coefficients

    # ---- on-demand stream
    od, rows = stream_growth(hand, PENTAGON, grid, cfg.stream, rng)
    res["on_demand"] = rows
    _od2, rows2 = stream_growth(hand, PENTAGON, grid, cfg.stream, rng, nominal=6)
    res["on_demand_regrasp"] = rows2

    # ---- agreement with the exact search on held-out grasps
    res["agreement"] = _agreement(mem, model, od, grid, cfg.held_out, rng)
    res["seconds"] = time.perf_counter() - t_start
    (out_dir / "memory_experiments.json").write_text(json.dumps(res, indent=1, default=_json))
    (out_dir / "memory_experiments.md").write_text(markdown(res))
    _plots(res, out_dir)
    return res


def _json(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _interpolation_results(mem: ObjectSpaceMemory, rng: np.random.Generator) -> dict[str, Any]:
    groups = group_by_configuration(mem.entries)
    low = lower_limits(mem.hand)
    determinate = []
    for key, idx in groups.items():
        if len(key.contacts) < 3:
            continue
        ents = [mem.entries[i] for i in idx]
        active, _q, _p, _t = configuration_arrays(ents, key, low)
        if len(ents) >= n_coefficients(active.size) + 6:
            determinate.append((key, ents))
    out: dict[str, Any] = {
        "configurations": len(groups),
        "determinate_fittable": len(determinate),
    }
    if not determinate:
        return out
    key, ents = determinate[0]
    act0, _q0, _p0, _t0 = configuration_arrays(ents, key, low)
    ho = held_out(ents, key, max(int(0.7 * len(ents)), n_coefficients(act0.size)), rng, low)
    ho_n = min(ho.truth.shape[0], 12)
    out["table4_1"] = {
        "configuration": key.describe(),
        "samples": len(ents),
        "fit_on": ho.n_fit,
        "rows": [
            {
                "desired": ho.truth[i].tolist(),
                "actual": ho.predicted[i].tolist(),
                "percent": ho.percent[i].tolist(),
            }
            for i in range(ho_n)
        ],
        "median_percent": np.median(ho.percent, axis=0).tolist(),
        "mean_percent": ho.percent.mean(axis=0).tolist(),
    }
    # all determinate configurations: median held-out percent error
    per = []
    for k2, e2 in determinate:
        active, _q, _p, _t = configuration_arrays(e2, k2, low)
        try:
            h2 = held_out(e2, k2, max(int(0.7 * len(e2)), n_coefficients(active.size)), rng, low)
        except InsufficientSamplesError:
            continue
        per.append(np.median(h2.percent, axis=0))
    out["all_determinate_median_percent"] = np.median(np.array(per), axis=0).tolist()
    curves = []
    for k2, e2 in determinate[:1] + determinate[-1:]:
        try:
            ns, err = error_vs_samples(e2, k2, rng, lower=low)
        except InsufficientSamplesError:
            continue
        active, q, poses, _t = configuration_arrays(e2, k2, low)
        order = rng.permutation(len(e2))
        coefs = []
        for n in ns:
            c, _r = fit_polynomial(q[order[: int(n)]][:, active], poses[order[: int(n)]])
            coefs.append(c[1:4, 0].tolist())  # three linear coefficients of x
        curves.append(
            {
                "configuration": k2.describe(),
                "samples": len(e2),
                "n": ns.tolist(),
                "percent": err.tolist(),
                "coefficients_x": coefs,
            }
        )
    out["curves"] = curves
    return out


def _agreement(
    mem: ObjectSpaceMemory,
    model: Any,
    od: OnDemandMemory,
    grid: PoseGrid,
    n: int,
    rng: np.random.Generator,
) -> dict[str, Any]:
    hand, obj = mem.hand, mem.objects[0]
    opts = SolveOptions()
    eps = 1e-6 * hand.scale
    counts: dict[str, dict[str, int]] = {
        m: {"answered": 0, "truth": 0, "missed_found_by_search": 0, "unverified": 0}
        for m in ("exact", "precomputed", "interpolate", "on_demand")
    }
    hits = 0
    for pose, reading in random_grasps(hand, obj, grid, n, rng, min_contacts=3):
        ctx = make_context(hand, reading, tolerances_for(hand, 0.0))
        exact = solve(hand, [obj], reading, opts)
        hit, od_result = od.query(reading)
        hits += hit
        answers = {
            "exact": exact,
            "precomputed": precomputed_answer(mem, hand, [obj], reading, opts),
            "interpolate": interpolate_answer(model, hand, [obj], reading, opts),
            "on_demand": od_result,
        }
        exact_truth = any(pose_equivalent(obj, c.pose, pose, eps) for c in exact.candidates)
        for name, result in answers.items():
            c = counts[name]
            if result.candidates:
                c["answered"] += 1
            poses = np.array([x.pose.as_array() for x in result.candidates]).reshape(-1, 3)
            c["unverified"] += int(np.sum(~verify_poses(ctx, obj.vertex_array, poses)))
            truth = any(pose_equivalent(obj, x.pose, pose, eps) for x in result.candidates)
            c["truth"] += truth
            c["missed_found_by_search"] += exact_truth and not truth
    return {"grasps": n, "on_demand_hits": hits, "modes": counts}


# --------------------------------------------------------------------------- output


def markdown(res: dict[str, Any]) -> str:
    """The results as markdown tables."""
    lines = ["# Memory experiments (Siegel 1991, chapter 4)", ""]
    m = res["machine"]
    lines += [f"Machine: {m['cpus']} cores, Python {m['python']}; run {res['seconds']:.0f} s.", ""]
    f21 = res["fig4_21"]
    lines += [
        f"## Unambiguous entries vs links per finger (fig. 4.21; bucket {f21['scale']} rad)",
        "",
        "Key: joint angles alone (the paper's hand shape) / joint angles + torque flags.",
        "",
        "| links | entries | " + " | ".join(f"<= {t} families" for t in f21["thresholds"]) + " |",
        "|---|---|" + "---|" * len(f21["thresholds"]),
    ]
    for n, share in f21["share"].items():
        both = zip(share, f21["share_flags"][n], strict=True)
        cells = " | ".join(f"{a:.1f} / {b:.1f} %" for a, b in both)
        lines.append(f"| {n} | {f21['entries'][n]} | {cells} |")
    f22 = res["fig4_22"]
    lines += [
        "",
        "## Unique entries vs bucket width (fig. 4.22; angles alone / angles + flags)",
        "",
        "| links | " + " | ".join(f"{s} rad" for s in f22["scales"]) + " |",
        "|---|" + "---|" * len(f22["scales"]),
    ]
    for n, share in f22["share_unique"].items():
        both = zip(share, f22["share_unique_flags"][n], strict=True)
        lines.append(f"| {n} | " + " | ".join(f"{a:.1f} / {b:.1f} %" for a, b in both) + " |")
    f23 = res["fig4_23"]
    lines += [
        "",
        f"## Link-contact sensing (fig. 4.23; bucket {f23['scale']} rad)",
        "",
        "| hand | key | unique entries | entries by bucket population (families: entries) |",
        "|---|---|---|---|",
    ]
    for hand_name, variants in f23["hands"].items():
        for key_name, v in variants.items():
            lines.append(
                f"| {hand_name} | {key_name} | {v['unique']:.1f} % | {_hist(v['histogram'])} |"
            )
    b = res["build"]
    lines += [
        "",
        "## Build (two-link hand, pentagon, with generating triples)",
        "",
        f"{b['poses']} grid poses -> {b['entries']} entries ({b['with_triple']} with a "
        f"generating triple), {b['bytes'] / 1e6:.2f} MB, {b['seconds']:.1f} s on "
        f"{b['workers']} worker(s).",
    ]
    it = res["interpolation"]
    lines += [
        "",
        "## Interpolation",
        "",
        f"{it['configurations']} configurations; {it.get('fitted', 0)} fitted, "
        f"{it.get('refused', 0)} refused (fewer samples than coefficients); "
        f"{it['determinate_fittable']} with >= 3 contacts and enough samples.",
    ]
    if "table4_1" in it:
        t = it["table4_1"]
        lines += [
            "",
            f"Held-out (table 4.1 style): configuration `{t['configuration']}`, "
            f"{t['samples']} samples, fit on {t['fit_on']}; percent of each parameter's "
            "range.",
            "",
            "| x desired | x actual | % | y desired | y actual | % | θ desired | θ actual | % |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in t["rows"]:
            row: list[str] = []
            for j in range(3):
                row += [
                    f"{r['desired'][j]:.4f}",
                    f"{r['actual'][j]:.4f}",
                    f"{r['percent'][j]:.1f}",
                ]
            lines.append("| " + " | ".join(row) + " |")
        med = t["median_percent"]
        allm = it["all_determinate_median_percent"]
        lines += [
            "",
            f"Median percent error, this configuration: x {med[0]:.1f}, y {med[1]:.1f}, "
            f"θ {med[2]:.1f}; median over all {it['determinate_fittable']} determinate "
            f"configurations: x {allm[0]:.1f}, y {allm[1]:.1f}, θ {allm[2]:.1f}.",
        ]
        for c in it["curves"]:
            lines += [
                "",
                f"Error vs samples, `{c['configuration']}` ({c['samples']} samples):",
                "",
                "| n | x % | y % | θ % |",
                "|---|---|---|---|",
            ]
            for n, e in zip(c["n"], c["percent"], strict=True):
                lines.append(f"| {n} | {e[0]:.2f} | {e[1]:.2f} | {e[2]:.2f} |")
    for name, title in (
        ("on_demand", "uniformly random poses"),
        ("on_demand_regrasp", "re-grasps: 6 placements, 0.2 mm / 0.003 rad"),
    ):
        od = res[name]
        lines += [
            "",
            f"## On-demand hand-space memory fed a stream of grasps ({title})",
            "",
            "| grasps | hit rate | keys | stored triples | bytes |",
            "|---|---|---|---|---|",
        ]
        for r in od[:: max(1, len(od) // 6)] + od[-1:]:
            lines.append(
                f"| {r['grasps']} | {r['hit_rate']:.1f} % | {r['keys']} "
                f"| {r['triples']} | {r['bytes']} |"
            )
    ag = res["agreement"]
    lines += [
        "",
        f"## Agreement with the exact search ({ag['grasps']} held-out random grasps "
        "with >= 3 contacts)",
        "",
        "| mode | answered | contains the true pose | missed a pose the search found "
        "| candidates failing verification |",
        "|---|---|---|---|---|",
    ]
    for name, c in ag["modes"].items():
        lines.append(
            f"| {name} | {c['answered']} | {c['truth']} | {c['missed_found_by_search']} "
            f"| {c['unverified']} |"
        )
    lines += [
        "",
        f"On-demand hits among them: {ag['on_demand_hits']} (misses fall back to the "
        "search, so on-demand never misses what it finds).",
        "",
    ]
    return "\n".join(lines)


def _hist(h: dict[Any, int]) -> str:
    return ", ".join(f"{k}: {v}" for k, v in h.items())


def _plots(res: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f21 = res["fig4_21"]
    fig, ax = plt.subplots(figsize=(6, 4))
    n_links = list(f21["share"])
    width = 0.8 / len(n_links)
    for i, n in enumerate(n_links):
        xs = np.arange(len(f21["thresholds"])) + i * width
        ax.bar(xs, f21["share"][n], width, label=f"{n} links")
    ax.set_xticks(np.arange(len(f21["thresholds"])) + 0.4 - width / 2)
    ax.set_xticklabels([f"<= {t}" for t in f21["thresholds"]])
    ax.set_xlabel("families per bucket considered unambiguous")
    ax.set_ylabel("unambiguous entries (%)")
    ax.set_title(f"Links per finger vs ambiguity (bucket {f21['scale']} rad)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig4_21_links.png", dpi=100)
    plt.close(fig)

    f22 = res["fig4_22"]
    fig, ax = plt.subplots(figsize=(6, 4))
    for n, share in f22["share_unique"].items():
        line = ax.plot(f22["scales"], share, marker="o", label=f"{n} links, angles")[0]
        ax.plot(
            f22["scales"],
            f22["share_unique_flags"][n],
            "--",
            marker="x",
            color=line.get_color(),
            label=f"{n} links, angles + flags",
        )
    ax.set_xscale("log")
    ax.set_xlabel("bucket width (rad)")
    ax.set_ylabel("unique entries (%)")
    ax.set_title("Bucket width vs ambiguity")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig4_22_bucket.png", dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    styles = {"angles": "-", "angles+flags": "--", "angles+flags+link contacts": ":"}
    for hand_name, variants in res["fig4_23"]["hands"].items():
        for key_name, v in variants.items():
            h = v["histogram"]
            ax.plot(
                [int(x) for x in h],
                list(h.values()),
                styles.get(key_name, "-"),
                marker="o",
                label=f"{hand_name}, {key_name}",
            )
    ax.set_xlabel("families in the bucket")
    ax.set_ylabel("entries in such buckets")
    ax.set_yscale("log")
    ax.set_title("Link-contact sensing vs ambiguity")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig4_23_sensing.png", dpi=100)
    plt.close(fig)

    curves = res["interpolation"].get("curves", [])
    if curves:
        fig, axes = plt.subplots(1, len(curves) + 1, figsize=(5 * (len(curves) + 1), 4))
        for ax, c in zip(axes, curves, strict=False):
            err = np.array(c["percent"])
            for j, name in enumerate(("x", "y", "θ")):
                ax.plot(c["n"], err[:, j], marker="o", label=name)
            ax.set_xlabel("samples in the regression")
            ax.set_ylabel("held-out error (% of range)")
            ax.set_title(f"{c['samples']} samples")
            ax.legend()
        coefs = np.array(curves[0]["coefficients_x"])
        for j in range(coefs.shape[1]):
            axes[-1].plot(curves[0]["n"], coefs[:, j], marker="o", label=f"a{j + 2}")
        axes[-1].set_xlabel("samples in the regression")
        axes[-1].set_title("x coefficients")
        axes[-1].legend()
        fig.tight_layout()
        fig.savefig(out / "fig4_8_interpolation.png", dpi=100)
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    ax2 = ax.twinx()
    for name, label in (("on_demand", "random"), ("on_demand_regrasp", "re-grasps")):
        od = res[name]
        ax.plot([r["grasps"] for r in od], [r["hit_rate"] for r in od], label=f"hit rate, {label}")
        ax2.plot([r["grasps"] for r in od], [r["keys"] for r in od], ":", label=f"keys, {label}")
    ax.legend(loc="center right")
    ax.set_xlabel("grasps")
    ax.set_ylabel("cumulative hit rate (%)")
    ax2.set_ylabel("keys stored")
    ax.set_title("On-demand memory fed random grasps")
    fig.tight_layout()
    fig.savefig(out / "on_demand_growth.png", dpi=100)
    plt.close(fig)
