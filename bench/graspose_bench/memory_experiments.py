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

The paper assumes every memory entry is a grasp in static equilibrium (its §4.3); a simulated
move-until-contact grasp need not be one (one contact, one finger short of the part, a part
free to slide).  Figures 4.21-4.23 are therefore computed twice, side by side: over every
entry (``all``) and over the *equilibrium* entries only (:func:`equilibrium_entries`: at
least three contacts whose constraints are independent, rank 3, and every finger touching).
``ExperimentConfig.equilibrium_only`` (``--paper-assumptions``) keeps only the second.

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
from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.memory.answer import precomputed_answer
from graspose.core.memory.grid import GridEntry, PoseGrid, workspace_grid
from graspose.core.memory.interpolation import (
    ConfigurationKey,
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
from graspose.core.solver.covariance import contact_jacobians
from graspose.core.solver.resolve import resolve
from graspose.core.solver.search import solve
from graspose.core.solver.verify import make_context, tolerances_for, verify_poses
from graspose.wire_json import contact_to_dict
from memory_store.object_space_file import memory_size_bytes

FloatArray = NDArray[np.float64]
Triple = tuple[Contact, Contact, Contact]
Log = Callable[[str], None]

#: The values the thesis's text states for figure 4.21 (§4.5.2; the bar chart has no printed
#: numbers): (links per finger, most families in a bucket still "unique") -> percent of the
#: memory's entries.  "even in the worst case, with a two link hand, 68 percent"; "Adding three
#: links ... 84 percent of the entries unique"; "If up to three entries in a bucket are
#: considered unique, 94 percent ... for a four linked finger".  Figures 4.22 and 4.23 are
#: described in words only.
PAPER_FIG4_21: dict[tuple[int, int], float] = {(2, 1): 68.0, (3, 1): 84.0, (4, 3): 94.0}

#: The ambiguity experiments' two memories: every entry, and the equilibrium entries only.
VARIANTS = ("all", "equilibrium")
VARIANT_TITLES = {
    "all": "all entries",
    "equilibrium": "equilibrium only (>= 3 independent contacts, every finger touching)",
}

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
    #: Figures 4.21-4.23 over the equilibrium entries only (the paper's §4.3 assumption);
    #: ``False`` computes them over every entry *and* over the equilibrium ones, side by side.
    equilibrium_only: bool = False

    @property
    def variants(self) -> tuple[str, ...]:
        """The entry sets the ambiguity figures are computed over (see :data:`VARIANTS`)."""
        return ("equilibrium",) if self.equilibrium_only else VARIANTS

    @classmethod
    def quick(
        cls, workers: int = 1, seed: int = 2026, equilibrium_only: bool = False
    ) -> ExperimentConfig:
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
            equilibrium_only,
        )

    @classmethod
    def full(
        cls, workers: int = 2, seed: int = 2026, equilibrium_only: bool = False
    ) -> ExperimentConfig:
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
            equilibrium_only,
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


def contact_rank(hand: Hand, obj: ObjectModel, entry: GridEntry) -> int:
    """The number of independent contact constraints of a simulated grasp (0 to 3).

    The rank of the contacts' pose Jacobian at the entry's pose and joint angles
    (:func:`graspose.core.solver.covariance.contact_jacobians`: a touch seen from two hand
    features counted once, the rotation column scaled to metres).
    """
    geo = hand_geometry(hand, entry.joint_angles)
    pose = entry.pose.as_array()
    return contact_jacobians(hand, geo, obj.vertex_array, pose, entry.contacts).rank


def fingers_touching(entry: GridEntry) -> frozenset[int]:
    """The fingers with at least one contact (a link of theirs touches the part)."""
    return frozenset(c.finger for c in entry.contacts if c.finger is not None)


def equilibrium_entries(
    hand: Hand, objects: Sequence[ObjectModel], entries: Sequence[GridEntry]
) -> tuple[list[GridEntry], dict[str, int]]:
    """The entries that are determinate grasps with every finger touching, and a census.

    The paper's memory holds grasps in static equilibrium (§4.3).  A simulated grasp is kept
    when its contacts fix the part (at least three contacts, :func:`contact_rank` 3) and every
    finger presses on it.  This is the kinematic half of equilibrium; friction and forces are not
    modelled.  The census counts the entries, those with one contact, with fewer than
    three, with a finger not touching, with three or more dependent contacts (rank < 3) and
    those kept.  One entry can fall under several counts.
    """
    by_id = {o.id: o for o in objects}
    every = frozenset(range(len(hand.fingers)))
    kept: list[GridEntry] = []
    census = {
        "entries": len(entries),
        "one_contact": 0,
        "under_3_contacts": 0,
        "finger_not_touching": 0,
        "dependent_contacts": 0,
        "kept": 0,
    }
    for e in entries:
        n = len(set(e.contacts))
        census["one_contact"] += n == 1
        census["under_3_contacts"] += n < 3
        all_fingers = fingers_touching(e) == every
        census["finger_not_touching"] += not all_fingers
        if n < 3:
            continue
        if contact_rank(hand, by_id[e.object_id], e) < 3:
            census["dependent_contacts"] += 1
            continue
        if all_fingers:
            kept.append(e)
    census["kept"] = len(kept)
    return kept, census


def bucket_families(
    entries: Sequence[GridEntry],
    scale: float,
    sensing: bool,
    flags: bool = True,
    per_entry: bool = False,
) -> tuple[list[int], dict[Any, set[Any]]]:
    """Per entry, the number of families in its bucket; and bucket -> families.

    The bucket holds the quantised joint angles, the torque flags (unless ``flags`` is false:
    the paper's hand shape, joint angles alone) and, with ``sensing``, the binary link / palm
    contact flags.  ``per_entry`` counts entries (poses) instead of families.
    """
    buckets: dict[Any, set[Any]] = {}
    keys = []
    for i, e in enumerate(entries):
        key: Any = (
            tuple(math.floor(a / scale) for row in e.joint_angles for a in row),
            e.flags if flags else None,
            (e.link_contacts, e.palm_contact) if sensing else None,
        )
        family: Any = i if per_entry else (e.object_id, frozenset(e.contacts))
        buckets.setdefault(key, set()).add(family)
        keys.append(key)
    return [len(buckets[k]) for k in keys], buckets


def unambiguous_share(
    entries: Sequence[GridEntry],
    scale: float,
    threshold: int,
    sensing: bool = False,
    flags: bool = True,
    per_entry: bool = False,
) -> float:
    """Percent of entries whose bucket holds at most ``threshold`` families (or entries)."""
    counts, _ = bucket_families(entries, scale, sensing, flags, per_entry)
    return 100.0 * float(np.mean(np.array(counts) <= threshold)) if counts else 0.0


def sensing_blind_buckets(
    entries: Sequence[GridEntry], scale: float, examples: int = 3
) -> dict[str, Any]:
    """The ambiguous buckets that binary link-contact sensing cannot split.

    Buckets are keyed on the joint angles and torque flags at ``scale``; a bucket is ambiguous
    when it holds more than one family.  It is *blind* to sensing when all its entries show one
    and the same link / palm contact pattern: the families then touch the same links and differ
    only in which vertex or edge of the part meets them.  Returns the counts (buckets and
    entries) and the blind buckets with the most families as examples.
    """
    buckets: dict[Any, dict[Any, list[GridEntry]]] = {}
    for e in sorted(entries, key=lambda e: e.index):  # examples independent of build order
        key = (tuple(math.floor(a / scale) for row in e.joint_angles for a in row), e.flags)
        family = (e.object_id, frozenset(e.contacts))
        buckets.setdefault(key, {}).setdefault(family, []).append(e)
    out: dict[str, Any] = {
        "scale": scale,
        "ambiguous_buckets": 0,
        "ambiguous_entries": 0,
        "blind_buckets": 0,
        "blind_entries": 0,
        "examples": [],
    }
    blind: list[dict[Any, list[GridEntry]]] = []
    for fams in buckets.values():
        if len(fams) < 2:
            continue
        n_entries = sum(len(v) for v in fams.values())
        out["ambiguous_buckets"] += 1
        out["ambiguous_entries"] += n_entries
        patterns = {(e.link_contacts, e.palm_contact) for v in fams.values() for e in v}
        if len(patterns) == 1:
            out["blind_buckets"] += 1
            out["blind_entries"] += n_entries
            blind.append(fams)
    blind.sort(key=len, reverse=True)  # stable: the first seen among equals
    for fams in blind[:examples]:
        first = next(iter(fams.values()))[0]
        out["examples"].append(
            {
                "touching": _touching(first),
                "families": [
                    {
                        "contacts": ConfigurationKey.of(v[0]).describe(),
                        "entries": len(v),
                        "pose": [round(float(x), 4) for x in v[0].pose.as_array()],
                    }
                    for v in fams.values()
                ],
            }
        )
    return out


def _touching(e: GridEntry) -> str:
    """The entry's link-contact pattern, e.g. ``f0 l0 l1, f1 l1``."""
    parts = []
    for f, row in enumerate(e.link_contacts):
        links = " ".join(f"l{i}" for i, touched in enumerate(row) if touched)
        parts.append(f"f{f} {links or '-'}")
    return ", ".join(parts) + (", palm" if e.palm_contact else "")


def population_histogram(
    entries: Sequence[GridEntry], scale: float, sensing: bool, flags: bool = True
) -> dict[int, int]:
    """Bucket population (families) -> total entries in buckets of that population (fig 4.23)."""
    counts, _ = bucket_families(entries, scale, sensing, flags)
    out: dict[int, int] = {}
    for c in counts:
        out[c] = out.get(c, 0) + 1
    return dict(sorted(out.items()))


#: Fig. 4.23's hand-shape keys: joint angles; + torque flags; + binary link / palm contacts.
SENSING_KEYS: dict[str, dict[str, bool]] = {
    "angles": {"sensing": False, "flags": False},
    "angles+flags": {"sensing": False, "flags": True},
    "angles+flags+link contacts": {"sensing": True, "flags": True},
}
THRESHOLDS = (1, 2, 3, 4)


def _shares(counts: NDArray[np.int64], thresholds: Sequence[int]) -> list[float]:
    """Percent of entries whose bucket population is at most each threshold."""
    return [100.0 * float(np.mean(counts <= t)) if counts.size else 0.0 for t in thresholds]


def ambiguity_figures(
    entries_by_links: dict[int, list[GridEntry]], cfg: ExperimentConfig
) -> dict[str, Any]:
    """Figures 4.21-4.23 over one entry set per hand (links per finger -> entries).

    Every share is :func:`unambiguous_share` and every histogram :func:`population_histogram`;
    each bucketing is computed once and read at every threshold.
    """
    sc = cfg.ambiguity_scale
    ths = list(THRESHOLDS)
    scales = sorted({*cfg.scales, sc})

    def counts(e: list[GridEntry], scale: float, **kw: bool) -> NDArray[np.int64]:
        return np.array(bucket_families(e, scale, **kw)[0], dtype=np.int64)

    fig4_21: dict[str, Any] = {
        "scale": sc,
        "thresholds": ths,
        "share": {},  # the paper's hand shape: joint angles alone
        "share_flags": {},  # graspose's key: joint angles and torque flags
        "share_entries": {},  # the paper's count for this figure: entries, not families
        "share_by_scale": {str(s): {} for s in scales},  # joint angles alone, families
        "entries": {},
    }
    fig4_22: dict[str, Any] = {
        "scales": list(cfg.scales),
        "share_unique": {},
        "share_unique_flags": {},
    }
    hands: dict[str, Any] = {}
    blind: dict[str, Any] = {}
    for n, e in entries_by_links.items():
        key = str(n)
        angles = {s: counts(e, s, sensing=False, flags=False) for s in scales}
        flagged = {s: counts(e, s, sensing=False, flags=True) for s in scales}
        for s in scales:
            fig4_21["share_by_scale"][str(s)][key] = _shares(angles[s], ths)
        fig4_21["share"][key] = _shares(angles[sc], ths)
        fig4_21["share_flags"][key] = _shares(flagged[sc], ths)
        per_entry = counts(e, sc, sensing=False, flags=False, per_entry=True)
        fig4_21["share_entries"][key] = _shares(per_entry, ths)
        fig4_21["entries"][key] = len(e)
        fig4_22["share_unique"][key] = [_shares(angles[s], [1])[0] for s in cfg.scales]
        fig4_22["share_unique_flags"][key] = [_shares(flagged[s], [1])[0] for s in cfg.scales]
        by_key = {
            "angles": angles[sc],
            "angles+flags": flagged[sc],
            "angles+flags+link contacts": counts(e, sc, sensing=True, flags=True),
        }
        assert set(by_key) == set(SENSING_KEYS)
        hands[f"{n} links"] = {}
        for name, c in by_key.items():
            values, sizes = np.unique(c, return_counts=True)
            h = {int(v): int(k) for v, k in zip(values, sizes, strict=True)}
            hands[f"{n} links"][name] = {
                "histogram": h,
                "unique": _shares(c, [1])[0],
                "largest": max(h, default=0),
                "entries_over_2": sum(v for k, v in h.items() if k > 2),
            }
        blind[f"{n} links"] = sensing_blind_buckets(e, sc)
    fig4_23 = {"scale": sc, "hands": hands, "blind": blind}
    return {"fig4_21": fig4_21, "fig4_22": fig4_22, "fig4_23": fig4_23}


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
        memories[n] = mem  # in grid order (build_object_space_memory)
        log(f"{n} links: {len(grid)} poses, {len(mem.entries)} entries, {mem.build_seconds:.1f} s")
    res["memories"] = {
        "grid_poses": len(workspace_grid(links_hand(cfg.links[0]), cfg.step_xy, cfg.step_theta)),
        "entries": {str(n): len(m.entries) for n, m in memories.items()},
        "build_s": {str(n): m.build_seconds for n, m in memories.items()},
    }
    sets: dict[str, dict[int, list[GridEntry]]] = {
        "all": {n: m.entries for n, m in memories.items()}
    }
    sets["equilibrium"] = {}
    census = {}
    for n, m in memories.items():
        sets["equilibrium"][n], census[str(n)] = equilibrium_entries(m.hand, m.objects, m.entries)
        log(f"{n} links: {census[str(n)]['kept']} equilibrium entries")
    res["equilibrium_filter"] = census
    res["variants"] = list(cfg.variants)
    figures = {v: ambiguity_figures(sets[v], cfg) for v in cfg.variants}
    for name in ("fig4_21", "fig4_22", "fig4_23"):
        res[name] = {v: figures[v][name] for v in cfg.variants}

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
    lines += _chapter4_markdown(res)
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


def _pct(x: float) -> str:
    return f"{x:.1f} %"


def _chapter4_markdown(res: dict[str, Any]) -> list[str]:
    """Figures 4.21-4.23: next to the paper, the filter's census, then each variant's tables."""
    variants: list[str] = list(res["variants"])
    f21, f22, f23 = res["fig4_21"], res["fig4_22"], res["fig4_23"]
    first = f21[variants[0]]
    sc, links = first["scale"], list(first["share"])
    ths = list(first["thresholds"])
    short = [VARIANT_TITLES[v].split(" (")[0] for v in variants]
    head = " | ".join(short)
    lines = [
        f"## Next to the paper (figs. 4.21-4.23; bucket {sc} rad, key: joint angles)",
        "",
        "Paper: the values its text states (§4.5.2); figures 4.22 and 4.23 are described in "
        "words only.  Ours: percent of entries whose bucket holds at most t families; in "
        "parentheses, counting entries (poses) instead of families, as the paper's text does "
        "for fig. 4.21.  *Equilibrium only*: at least three contacts of rank 3, every finger "
        "touching (the paper's §4.3 assumption).",
        "",
        f"| figure | row | paper (text) | {head} |",
        "|---|---|---|" + "---|" * len(variants),
    ]

    def row(fig: str, what: str, paper: str, cells: list[str]) -> None:
        lines.append(f"| {fig} | {what} | {paper} | " + " | ".join(cells) + " |")

    for n in links:
        for t in ths:
            paper = PAPER_FIG4_21.get((int(n), t))
            if paper is None and t != 1:
                continue
            i = ths.index(t)
            row(
                "4.21",
                f"{n} links, " + ("unique (<= 1)" if t == 1 else f"<= {t} per bucket"),
                f"{paper:.0f} %" if paper is not None else "not stated",
                [
                    f"{_pct(f21[v]['share'][n][i])} ({_pct(f21[v]['share_entries'][n][i])})"
                    for v in variants
                ],
            )
    widths = " / ".join(f"{s:g}" for s in f22[variants[0]]["scales"])
    for n in links:
        row(
            "4.22",
            f"{n} links, unique at {widths} rad",
            "falls as buckets grow; more links lift it (no values)",
            [" / ".join(f"{x:.1f}" for x in f22[v]["share_unique"][n]) for v in variants],
        )
    base, sensed = "angles+flags", "angles+flags+link contacts"
    for hand in list(f23[variants[0]]["hands"])[:2]:
        k0 = [f23[v]["hands"][hand][base] for v in variants]
        k1 = [f23[v]["hands"][hand][sensed] for v in variants]
        bl = [f23[v]["blind"][hand] for v in variants]
        row(
            "4.23",
            f"{hand}, unique: angles + flags -> + link contacts",
            "not stated",
            [f"{_pct(a['unique'])} -> {_pct(b['unique'])}" for a, b in zip(k0, k1, strict=True)],
        )
        row(
            "4.23",
            f"{hand}, largest bucket (families) -> with sensing",
            "with sensing: one or two poses",
            [f"{a['largest']} -> {b['largest']}" for a, b in zip(k0, k1, strict=True)],
        )
        row(
            "4.23",
            f"{hand}, entries in buckets of > 2 families -> with sensing",
            "drops off significantly",
            [
                f"{a['entries_over_2']} -> {b['entries_over_2']}"
                for a, b in zip(k0, k1, strict=True)
            ],
        )
        row(
            "4.23",
            f"{hand}, ambiguous buckets sensing cannot split (their entries)",
            "-",
            [
                f"{b['blind_buckets']} of {b['ambiguous_buckets']} "
                f"({b['blind_entries']} of {b['ambiguous_entries']})"
                for b in bl
            ],
        )

    scales = list(first["share_by_scale"])
    lines += [
        "",
        "The paper's three stated bars against the bucket width (its relative bucket size is "
        f"not given; families counted; {' / '.join(short)}):",
        "",
        "| bar | paper | " + " | ".join(f"{s} rad" for s in scales) + " |",
        "|---|---|" + "---|" * len(scales),
    ]
    for (n_links, t), paper in PAPER_FIG4_21.items():
        if str(n_links) not in links:
            continue
        i = ths.index(t)
        cells = [
            " / ".join(f"{f21[v]['share_by_scale'][s][str(n_links)][i]:.1f}" for v in variants)
            for s in scales
        ]
        lines.append(f"| {n_links} links, <= {t} | {paper:.0f} % | " + " | ".join(cells) + " |")

    census = res["equilibrium_filter"]
    lines += [
        "",
        "## The equilibrium filter (§4.3: the grasped object is in static equilibrium)",
        "",
        "An entry is kept when at least three contacts fix the part (contact Jacobian of rank "
        "3) and every finger touches it.  One entry can fall under several columns.",
        "",
        "| links | entries | one contact | < 3 contacts | a finger not touching "
        "| >= 3 dependent contacts | kept |",
        "|---|---|---|---|---|---|---|",
    ]
    for n, c in census.items():
        lines.append(
            f"| {n} | {c['entries']} | {c['one_contact']} | {c['under_3_contacts']} "
            f"| {c['finger_not_touching']} | {c['dependent_contacts']} | {c['kept']} |"
        )

    for v in variants:
        a, b, c = f21[v], f22[v], f23[v]
        title = VARIANT_TITLES[v]
        lines += [
            "",
            f"## {title[0].upper()}{title[1:]}",
            "",
            f"### Unambiguous entries vs links per finger (fig. 4.21; bucket {a['scale']} rad)",
            "",
            "Key: joint angles alone (the paper's hand shape) / joint angles + torque flags.",
            "",
            "| links | entries | " + " | ".join(f"<= {t} families" for t in a["thresholds"]) + " |",
            "|---|---|" + "---|" * len(a["thresholds"]),
        ]
        for n, share in a["share"].items():
            both = zip(share, a["share_flags"][n], strict=True)
            row_cells = " | ".join(f"{x:.1f} / {y:.1f} %" for x, y in both)
            lines.append(f"| {n} | {a['entries'][n]} | {row_cells} |")
        lines += [
            "",
            "### Unique entries vs bucket width (fig. 4.22; angles alone / angles + flags)",
            "",
            "| links | " + " | ".join(f"{s} rad" for s in b["scales"]) + " |",
            "|---|" + "---|" * len(b["scales"]),
        ]
        for n, share in b["share_unique"].items():
            both = zip(share, b["share_unique_flags"][n], strict=True)
            lines.append(f"| {n} | " + " | ".join(f"{x:.1f} / {y:.1f} %" for x, y in both) + " |")
        lines += [
            "",
            f"### Link-contact sensing (fig. 4.23; bucket {c['scale']} rad)",
            "",
            "| hand | key | unique entries | entries by bucket population (families: entries) |",
            "|---|---|---|---|",
        ]
        for hand_name, keys in c["hands"].items():
            for key_name, k in keys.items():
                lines.append(
                    f"| {hand_name} | {key_name} | {k['unique']:.1f} % | {_hist(k['histogram'])} |"
                )
        lines += [
            "",
            "Ambiguous buckets (> 1 family; key: angles + flags) whose entries all show one "
            "link-contact pattern, so binary link sensing cannot split them:",
            "",
            "| hand | ambiguous buckets | their entries | blind to sensing | their entries |",
            "|---|---|---|---|---|",
        ]
        for hand_name, bl in c["blind"].items():
            lines.append(
                f"| {hand_name} | {bl['ambiguous_buckets']} | {bl['ambiguous_entries']} "
                f"| {bl['blind_buckets']} | {bl['blind_entries']} |"
            )
        shown = [(h, bl) for h, bl in c["blind"].items() if bl["examples"]][:2]
        if shown:
            lines += [
                "",
                "The blind buckets with the most families (each family: its contacts, "
                "entries, first pose as x, y in mm and θ in degrees):",
                "",
            ]
        for hand_name, bl in shown:
            for ex in bl["examples"][:2]:
                fams = "; ".join(
                    f"`{f['contacts']}` x{f['entries']} at ({f['pose'][0] * 1e3:.0f}, "
                    f"{f['pose'][1] * 1e3:.0f} mm, {math.degrees(f['pose'][2]):.0f}°)"
                    for f in ex["families"]
                )
                lines.append(f"- {hand_name}, touching {ex['touching']}: {fams}")
    return lines


def _hist(h: dict[Any, int]) -> str:
    return ", ".join(f"{k}: {v}" for k, v in h.items())


def _plots(res: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    variants: list[str] = list(res["variants"])

    def panels() -> tuple[Any, list[Any]]:
        fig, axes = plt.subplots(1, len(variants), figsize=(6 * len(variants), 4), squeeze=False)
        return fig, list(axes[0])

    fig, axes = panels()
    for ax, v in zip(axes, variants, strict=True):
        f21 = res["fig4_21"][v]
        n_links = list(f21["share"])
        width = 0.8 / len(n_links)
        for i, n in enumerate(n_links):
            xs = np.arange(len(f21["thresholds"])) + i * width
            ax.bar(xs, f21["share"][n], width, label=f"{n} links")
        for (n, t), paper in PAPER_FIG4_21.items():
            if str(n) in n_links and t in f21["thresholds"]:
                x = f21["thresholds"].index(t) + n_links.index(str(n)) * width
                ax.plot([x], [paper], "k*", markersize=9)
        ax.set_xticks(np.arange(len(f21["thresholds"])) + 0.4 - width / 2)
        ax.set_xticklabels([f"<= {t}" for t in f21["thresholds"]])
        ax.set_xlabel("families per bucket considered unambiguous")
        ax.set_ylabel("unambiguous entries (%)")
        ax.set_ylim(0, 105)
        ax.set_title(f"{VARIANT_TITLES[v].split(' (')[0]} (bucket {f21['scale']} rad; * paper)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig4_21_links.png", dpi=100)
    plt.close(fig)

    fig, axes = panels()
    for ax, v in zip(axes, variants, strict=True):
        f22 = res["fig4_22"][v]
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
        ax.set_ylim(0, 105)
        ax.set_title(f"Bucket width vs ambiguity, {VARIANT_TITLES[v].split(' (')[0]}")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig4_22_bucket.png", dpi=100)
    plt.close(fig)

    fig, axes = panels()
    styles = {"angles": "-", "angles+flags": "--", "angles+flags+link contacts": ":"}
    for ax, v in zip(axes, variants, strict=True):
        for hand_name, keys in list(res["fig4_23"][v]["hands"].items())[:2]:
            for key_name, k in keys.items():
                h = k["histogram"]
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
        ax.set_title(f"Link-contact sensing, {VARIANT_TITLES[v].split(' (')[0]}")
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
