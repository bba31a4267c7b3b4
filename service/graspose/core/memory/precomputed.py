"""The precomputed tessellated object-space memory (Siegel 1991, chapter 4; DESIGN.md §4.5).

Build: sample object poses ``(x, y, theta)`` on a grid over the hand's workspace, close the
hand on the object at every pose with :func:`~.grasp.simulate_grasp`, and store
the resulting hand shape -> (object, pose, contact configuration, generating contact triple).
Entries are indexed by their joint angles quantised at several bucket widths (finest first)
plus the torque flags.

Use: :func:`precomputed_answer` looks the query's hand shape up, orders the bucket's entries by
their distance in joint space to the query, and re-solves the best entries' contact triples
exactly for the query's joint angles with :func:`~.resolve.resolve` (so every answer
passes the same verification as a fresh solve).  Entries without a determinate triple (fewer
than three independent contacts) are answered with their stored pose, verified directly.

Storage: versioned JSON lines (never pickle).  Line 1 is the header (schema, version, hand,
objects, grid, scales, ``support``); every further line is one completed grid chunk.  A build
with a checkpoint file appends each chunk as it completes and, restarted, skips the chunks the
file already holds (a torn last line is cut off).

The header's ``support`` field names the resting support the memory was built for: ``None``
for a planar part in a planar hand.  For a 3-D part resting on a table the later extension
builds one 2-D memory per stable face (``support = {"face": k, ...}``) and answers with the
union over the faces' memories; nothing in the entry key depends on it.
"""

from __future__ import annotations

import itertools
import json
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import GraspSimulationError, InvalidInputError
from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.model import (
    Candidate,
    Contact,
    GraspReading,
    Hand,
    ObjectModel,
    Pose,
    SolveOptions,
    SolveResult,
    SolveStats,
    hand_from_dict,
    hand_to_dict,
    object_from_dict,
    object_to_dict,
)
from graspose.core.simulation.grasp import simulate_grasp
from graspose.core.simulation.scenarios import pose_equivalent
from graspose.core.solver.resolve import resolve
from graspose.core.solver.search import describe_pose, rank_answer
from graspose.core.solver.verify import make_context, tolerances_for, verify_poses

FloatArray = NDArray[np.float64]
Triple = tuple[Contact, Contact, Contact]
#: One bucket key: quantised joint angles (flattened) and torque flags (flattened).
BucketKey = tuple[tuple[int, ...], tuple[bool, ...]]

SCHEMA = "graspose.object-space-memory"
VERSION = 1
#: Default bucket widths (rad), finest first (the on-demand memory's defaults).
DEFAULT_SCALES = (0.002, 0.01, 0.05)
#: Most contact triples tried per simulated grasp when looking for a generating triple.
MAX_TRIPLES_TRIED = 20
#: Most entries re-solved per answer (the best-matching ones).
MAX_ENTRIES_RESOLVED = 48
#: Queries with more null flags than this are not expanded over flag completions.
MAX_NULL_FLAGS = 8


# --------------------------------------------------------------------------- the grid


@dataclass(frozen=True)
class PoseGrid:
    """A regular grid of object poses in the palm frame.

    ``x`` and ``y`` are sampled from ``lo`` to ``hi`` inclusive at ``step_xy`` (m); ``theta``
    from ``lo`` inclusive to ``hi`` exclusive at ``step_theta`` (rad), so a full turn
    ``(-pi, pi)`` is not sampled twice.
    """

    x: tuple[float, float]
    y: tuple[float, float]
    theta: tuple[float, float]
    step_xy: float
    step_theta: float

    def __post_init__(self) -> None:
        for name in ("step_xy", "step_theta"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"grid.{name}", "must be a positive number", value)
        for name in ("x", "y", "theta"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise InvalidInputError(f"grid.{name}", "must be finite [lo, hi] with lo <= hi")

    def axes(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The sample values of x (Nx,), y (Ny,) and theta (Nt,)."""

        def inclusive(lo: float, hi: float, step: float) -> FloatArray:
            n = math.floor((hi - lo) / step + 1e-9) + 1
            return np.asarray(lo + step * np.arange(n), dtype=float)

        n_t = max(1, math.ceil((self.theta[1] - self.theta[0]) / self.step_theta - 1e-9))
        thetas = np.asarray(self.theta[0] + self.step_theta * np.arange(n_t), dtype=float)
        return (
            inclusive(*self.x, self.step_xy),
            inclusive(*self.y, self.step_xy),
            thetas,
        )

    def poses(self) -> FloatArray:
        """Every grid pose, shape (N, 3) with columns (x, y, theta); theta varies fastest."""
        xs, ys, ts = self.axes()
        gx, gy, gt = np.meshgrid(xs, ys, ts, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel(), gt.ravel()], axis=1)

    def __len__(self) -> int:
        xs, ys, ts = self.axes()
        return int(xs.size * ys.size * ts.size)

    def to_dict(self) -> dict[str, Any]:
        return {
            "x": list(self.x),
            "y": list(self.y),
            "theta": list(self.theta),
            "step_xy": self.step_xy,
            "step_theta": self.step_theta,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PoseGrid:
        try:
            return cls(
                x=(float(data["x"][0]), float(data["x"][1])),
                y=(float(data["y"][0]), float(data["y"][1])),
                theta=(float(data["theta"][0]), float(data["theta"][1])),
                step_xy=float(data["step_xy"]),
                step_theta=float(data["step_theta"]),
            )
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise InvalidInputError("grid", f"malformed grid ({exc})") from None


def workspace_grid(
    hand: Hand,
    step_xy: float,
    step_theta: float,
    x: tuple[float, float] | None = None,
    y: tuple[float, float] | None = None,
    theta: tuple[float, float] = (-math.pi, math.pi),
) -> PoseGrid:
    """A grid over the hand's workspace: between the finger bases, from the palm to full reach.

    Bounds not given default to ``x`` spanning the finger bases and the palm face, ``y`` from
    the palm face to the longest finger's reach.  Poses where the open hand overlaps the part
    are skipped at build time, as are poses where the closed hand touches nothing.
    """
    xs = [p[0] for f in hand.fingers for p in (f.base,)] + [hand.palm.start[0], hand.palm.end[0]]
    reach = max(f.reach for f in hand.fingers)
    y0 = max(hand.palm.start[1], hand.palm.end[1])
    return PoseGrid(
        x=x if x is not None else (min(xs), max(xs)),
        y=y if y is not None else (y0, y0 + reach),
        theta=theta,
        step_xy=step_xy,
        step_theta=step_theta,
    )


# --------------------------------------------------------------------------- entries


@dataclass(frozen=True)
class GridEntry:
    """One simulated grasp: the hand shape and the pose that produced it.

    Attributes
    ----------
    object_id : str
    pose : Pose
        The grid pose of the object.
    joint_angles, torque_flags, link_contacts : tuple of tuples
        The simulated reading (one row per finger).
    palm_contact : bool
    contacts : tuple of Contact
        Every contact at the pose (the contact configuration).
    triple : tuple of 3 Contact or None
        A contact triple whose closed-form pose for these joint angles reproduces ``pose``;
        ``None`` when no triple does (fewer than three independent contacts).
    index : int
        Position of the pose in the flattened (object, grid pose) list.
    """

    object_id: str
    pose: Pose
    joint_angles: tuple[tuple[float, ...], ...]
    torque_flags: tuple[tuple[bool, ...], ...]
    link_contacts: tuple[tuple[bool, ...], ...]
    palm_contact: bool
    contacts: tuple[Contact, ...]
    triple: Triple | None
    index: int

    @property
    def q(self) -> FloatArray:
        """Joint angles flattened over the fingers, shape (J,)."""
        return np.array([a for row in self.joint_angles for a in row], dtype=float)

    @property
    def flags(self) -> tuple[bool, ...]:
        return tuple(bool(b) for row in self.torque_flags for b in row)

    def reading(self, sensing: bool = False) -> GraspReading:
        """The entry's hand shape as a reading (with link / palm contact flags if ``sensing``)."""
        return GraspReading(
            joint_angles=self.joint_angles,
            torque_flags=self.torque_flags,
            link_contacts=self.link_contacts if sensing else None,
            palm_contact=self.palm_contact if sensing else None,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "o": self.object_id,
            "i": self.index,
            "p": [self.pose.x, self.pose.y, self.pose.theta],
            "q": [list(r) for r in self.joint_angles],
            "f": [list(r) for r in self.torque_flags],
            "l": [list(r) for r in self.link_contacts],
            "pc": self.palm_contact,
            "c": [c.to_dict() for c in self.contacts],
            "t": None if self.triple is None else [c.to_dict() for c in self.triple],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> GridEntry:
        try:
            t = data["t"]
            triple: Triple | None = None
            if t is not None:
                a, b, c = (Contact.from_dict(x) for x in t)
                triple = (a, b, c)
            p = data["p"]
            return cls(
                object_id=str(data["o"]),
                index=int(data["i"]),
                pose=Pose(float(p[0]), float(p[1]), float(p[2])),
                joint_angles=tuple(tuple(float(x) for x in r) for r in data["q"]),
                torque_flags=tuple(tuple(bool(x) for x in r) for r in data["f"]),
                link_contacts=tuple(tuple(bool(x) for x in r) for r in data["l"]),
                palm_contact=bool(data["pc"]),
                contacts=tuple(Contact.from_dict(c) for c in data["c"]),
                triple=triple,
            )
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise InvalidInputError("memory.entry", f"malformed entry ({exc})") from None


def bucket_key(
    joint_angles: Sequence[Sequence[float]], flags: Sequence[Sequence[bool]], scale: float
) -> BucketKey:
    """The bucket of a hand shape at bucket width ``scale`` (rad): ``floor(q / scale)`` + flags."""
    q = tuple(math.floor(a / scale) for row in joint_angles for a in row)
    return q, tuple(bool(b) for row in flags for b in row)


def simulate_entry(
    hand: Hand, obj: ObjectModel, pose: Pose, index: int, find_triple: bool = True
) -> GridEntry | None:
    """Simulate one grid pose; ``None`` when the open hand overlaps the part or nothing touches.

    With ``find_triple`` the contact triples of the grasp (at most :data:`MAX_TRIPLES_TRIED`)
    are re-solved for the simulated reading and the first whose pose reproduces ``pose`` is
    kept as the entry's generating triple.
    """
    try:
        grasp = simulate_grasp(hand, obj, pose)
    except GraspSimulationError:
        return None
    if not grasp.contacts:
        return None
    triple: Triple | None = None
    if find_triple and len(grasp.contacts) >= 3:
        combos = list(
            itertools.islice(itertools.combinations(grasp.contacts, 3), MAX_TRIPLES_TRIED)
        )
        reading = GraspReading(grasp.joint_angles, grasp.torque_flags)
        found = resolve(hand, [obj], reading, SolveOptions(), [(obj.id, t) for t in combos])
        eps = 1e-6 * hand.scale
        for cand in found.candidates:
            if cand.triple is not None and pose_equivalent(obj, cand.pose, pose, eps):
                triple = cand.triple
                break
    return GridEntry(
        object_id=obj.id,
        pose=pose,
        joint_angles=grasp.joint_angles,
        torque_flags=grasp.torque_flags,
        link_contacts=grasp.link_contacts,
        palm_contact=grasp.palm_contact,
        contacts=grasp.contacts,
        triple=triple,
        index=index,
    )


def _simulate_chunk(
    hand: Hand,
    objects: Sequence[ObjectModel],
    grid: PoseGrid,
    chunk: int,
    chunk_size: int,
    find_triple: bool,
) -> tuple[int, list[dict[str, Any]]]:
    """Worker: simulate grid chunk ``chunk`` (module level so the spawn context can run it)."""
    poses = grid.poses()
    n = poses.shape[0]
    out: list[dict[str, Any]] = []
    for flat in range(chunk * chunk_size, min((chunk + 1) * chunk_size, n * len(objects))):
        obj = objects[flat // n]
        x, y, t = poses[flat % n]
        entry = simulate_entry(hand, obj, Pose(float(x), float(y), float(t)), flat, find_triple)
        if entry is not None:
            out.append(entry.to_dict())
    return chunk, out


# --------------------------------------------------------------------------- the memory


@dataclass
class ObjectSpaceMemory:
    """Hand shape -> simulated poses, indexed at several bucket widths (finest first).

    Attributes
    ----------
    hand : Hand
    objects : tuple of ObjectModel
    grid : PoseGrid
    scales : tuple of float
        Bucket widths (rad), finest first.
    support : dict or None
        The resting support the memory was built for (``None``: planar; later: one memory per
        stable face of a 3-D part, e.g. ``{"face": 2}``).
    chunk_size : int
        Grid poses per build chunk (the unit of resumption).
    entries : list of GridEntry
    done_chunks : set of int
        Build chunks already simulated.
    build_seconds : float
        Wall-clock time of the build(s) that filled it.
    """

    hand: Hand
    objects: tuple[ObjectModel, ...]
    grid: PoseGrid
    scales: tuple[float, ...] = DEFAULT_SCALES
    support: dict[str, Any] | None = None
    chunk_size: int = 256
    entries: list[GridEntry] = field(default_factory=list)
    done_chunks: set[int] = field(default_factory=set)
    build_seconds: float = 0.0
    _index: list[dict[BucketKey, list[int]]] = field(default_factory=list, repr=False)
    _arrays: tuple[FloatArray, NDArray[np.bool_]] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not self.scales:
            raise InvalidInputError("scales", "needs at least one bucket width")
        for s in self.scales:
            if not (math.isfinite(s) and s > 0):
                raise InvalidInputError("scales", "bucket widths must be positive", s)
        if list(self.scales) != sorted(self.scales):
            raise InvalidInputError("scales", "give bucket widths finest first", list(self.scales))
        if self.chunk_size < 1:
            raise InvalidInputError("chunk_size", "must be at least 1", self.chunk_size)
        self._index = [{} for _ in self.scales]
        existing, self.entries = self.entries, []
        for e in existing:
            self.add(e)

    # ------------------------------------------------------------------ contents

    @property
    def n_chunks(self) -> int:
        total = len(self.grid) * len(self.objects)
        return max(1, math.ceil(total / self.chunk_size))

    def add(self, entry: GridEntry) -> None:
        """Store one entry under its bucket at every scale."""
        i = len(self.entries)
        self.entries.append(entry)
        self._arrays = None
        for level, scale in enumerate(self.scales):
            key = bucket_key(entry.joint_angles, entry.torque_flags, scale)
            self._index[level].setdefault(key, []).append(i)

    def buckets(self, level: int) -> dict[BucketKey, list[int]]:
        """The index at scale ``level``: bucket -> entry positions."""
        return self._index[level]

    def header(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "v": VERSION,
            "hand": hand_to_dict(self.hand),
            "objects": [object_to_dict(o) for o in self.objects],
            "grid": self.grid.to_dict(),
            "scales": list(self.scales),
            "support": self.support,
            "chunk_size": self.chunk_size,
        }

    def size_bytes(self) -> int:
        """Size of the memory as JSON lines (bytes)."""
        return (
            len(_dumps(self.header())) + 1 + sum(len(_dumps(e.to_dict())) + 1 for e in self.entries)
        )

    # ------------------------------------------------------------------ lookup

    def lookup(
        self, reading: GraspReading, object_ids: Iterable[str] | None = None
    ) -> tuple[int, list[GridEntry]]:
        """The entries of the finest scale whose bucket holds the hand shape.

        Null torque flags match either value; given link / palm contact flags must agree
        with the entry's.  Returns ``(level, entries)`` ordered by joint-space distance to the
        query (closest first), or ``(-1, [])`` when no scale holds a matching entry.
        """
        for level, entries in self.lookup_levels(reading, object_ids):
            if entries:
                return level, entries
        return -1, []

    def lookup_levels(
        self, reading: GraspReading, object_ids: Iterable[str] | None = None
    ) -> Iterator[tuple[int, list[GridEntry]]]:
        """Per scale (finest first): the matching entries, closest first."""
        wanted = None if object_ids is None else set(object_ids)
        q = np.array([a for row in reading.joint_angles for a in row], dtype=float)
        flag_options = _flag_completions(reading.torque_flags)
        for level, scale in enumerate(self.scales):
            qkey = tuple(math.floor(a / scale) for a in q)
            idx: list[int] = []
            for flags in flag_options:
                idx.extend(self._index[level].get((qkey, flags), ()))
            found = [
                self.entries[i]
                for i in idx
                if (wanted is None or self.entries[i].object_id in wanted)
                and _sensing_agrees(self.entries[i], reading)
            ]
            found.sort(key=lambda e: float(np.sum((e.q - q) ** 2)))
            yield level, found

    def nearest(
        self, reading: GraspReading, object_ids: Iterable[str] | None = None, k: int = 64
    ) -> list[GridEntry]:
        """The ``k`` entries closest to the hand shape in joint space, whatever their bucket.

        Only entries whose torque flags agree with the query's non-null flags (and whose
        link / palm contacts agree with given ones) are considered; closest first.
        """
        if not self.entries:
            return []
        if self._arrays is None:
            self._arrays = (
                np.array([e.q for e in self.entries], dtype=float),
                np.array([e.flags for e in self.entries], dtype=bool),
            )
        qs, fs = self._arrays
        q = np.array([a for row in reading.joint_angles for a in row], dtype=float)
        flat = [f for row in reading.torque_flags for f in row]
        ok = np.ones(len(self.entries), dtype=bool)
        for j, f in enumerate(flat):
            if f is not None:
                ok &= fs[:, j] == f
        if object_ids is not None:
            wanted = set(object_ids)
            ok &= np.array([e.object_id in wanted for e in self.entries], dtype=bool)
        d = np.sum((qs - q) ** 2, axis=1)
        d[~ok] = np.inf
        order = np.argsort(d, kind="stable")
        out: list[GridEntry] = []
        for i in order:
            if not np.isfinite(d[i]) or len(out) >= k:
                break
            if _sensing_agrees(self.entries[int(i)], reading):
                out.append(self.entries[int(i)])
        return out

    # ------------------------------------------------------------------ files

    def lines(self) -> list[str]:
        """The memory as JSON lines: the header, then one line per grid chunk."""
        by_chunk: dict[int, list[dict[str, Any]]] = {c: [] for c in self.done_chunks}
        for e in self.entries:
            by_chunk.setdefault(e.index // self.chunk_size, []).append(e.to_dict())
        out = [_dumps(self.header())]
        out.extend(_dumps({"chunk": c, "entries": by_chunk[c]}) for c in sorted(by_chunk))
        return out

    def save(self, path: str | os.PathLike[str]) -> int:
        """Write the memory as JSON lines (header, then one line per chunk); returns bytes."""
        tmp = Path(f"{os.fspath(path)}.tmp")
        with tmp.open("w", encoding="utf-8") as fh:
            for line in self.lines():
                fh.write(line + "\n")
        tmp.replace(path)
        return Path(path).stat().st_size

    @classmethod
    def from_lines(cls, lines: Sequence[bytes | str], source: str = "memory") -> ObjectSpaceMemory:
        """Read a memory from the JSON lines of :meth:`lines` (e.g. as kept in Redis)."""
        raw = b"\n".join(x.encode() if isinstance(x, str) else x for x in lines) + b"\n"
        memory, _good = _read_bytes(raw, source)
        return memory

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ObjectSpaceMemory:
        """Read a memory written by :meth:`save` or by a (possibly interrupted) build."""
        memory, _good = _read_file(Path(path))
        return memory


def _dumps(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


def _flag_completions(flags: Sequence[Sequence[bool | None]]) -> list[tuple[bool, ...]]:
    flat = [f for row in flags for f in row]
    nulls = [i for i, f in enumerate(flat) if f is None]
    if len(nulls) > MAX_NULL_FLAGS:
        nulls = nulls[:MAX_NULL_FLAGS]
    out = []
    for values in itertools.product((False, True), repeat=len(nulls)):
        filled = [bool(f) for f in flat]
        for i, v in zip(nulls, values, strict=True):
            filled[i] = v
        out.append(tuple(filled))
    return out


def _sensing_agrees(entry: GridEntry, reading: GraspReading) -> bool:
    if reading.palm_contact is not None and reading.palm_contact != entry.palm_contact:
        return False
    if reading.link_contacts is not None:
        for row_q, row_e in zip(reading.link_contacts, entry.link_contacts, strict=True):
            for a, b in zip(row_q, row_e, strict=True):
                if a is not None and a != b:
                    return False
    return True


def _memory_from_header(data: Any) -> ObjectSpaceMemory:
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise InvalidInputError("memory", f"not a {SCHEMA} file")
    if data.get("v") != VERSION:
        raise InvalidInputError(
            "memory.v", f"unsupported version (this build reads {VERSION})", data.get("v")
        )
    hand = hand_from_dict(data["hand"], "memory.hand")
    objects = tuple(
        object_from_dict(o, f"memory.objects[{i}]") for i, o in enumerate(data["objects"])
    )
    return ObjectSpaceMemory(
        hand=hand,
        objects=objects,
        grid=PoseGrid.from_dict(data["grid"]),
        scales=tuple(float(s) for s in data["scales"]),
        support=data.get("support"),
        chunk_size=int(data["chunk_size"]),
    )


def _read_file(path: Path) -> tuple[ObjectSpaceMemory, int]:
    """The memory in ``path`` and the byte length of its complete lines."""
    return _read_bytes(path.read_bytes(), str(path))


def _read_bytes(raw: bytes, path: str) -> tuple[ObjectSpaceMemory, int]:
    """The memory in JSON-lines ``raw`` (named ``path`` in errors) and its good byte length."""
    lines = raw.split(b"\n")
    if not lines or not lines[0].strip():
        raise InvalidInputError("memory", f"{path} is empty")
    try:
        memory = _memory_from_header(json.loads(lines[0]))
    except json.JSONDecodeError:
        raise InvalidInputError("memory", f"{path}: header is not JSON") from None
    good = len(lines[0]) + 1
    body = lines[1:]
    for k, line in enumerate(body):
        if not line.strip():
            good += len(line) + (1 if k < len(body) - 1 else 0)
            continue
        torn = k == len(body) - 1  # no newline after it: an interrupted write
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            if torn:
                break
            raise InvalidInputError("memory", f"{path}: line {k + 2} is not JSON") from None
        if torn:
            break
        chunk = int(record["chunk"])
        if chunk in memory.done_chunks:
            good += len(line) + 1
            continue
        memory.done_chunks.add(chunk)
        for e in record["entries"]:
            memory.add(GridEntry.from_dict(e))
        good += len(line) + 1
    return memory, good


# --------------------------------------------------------------------------- build


ProgressFn = Callable[[int, int], None]


def build_object_space_memory(
    hand: Hand,
    objects: Sequence[ObjectModel],
    grid: PoseGrid,
    scales: Sequence[float] = DEFAULT_SCALES,
    workers: int = 1,
    progress: ProgressFn | None = None,
    checkpoint_path: str | os.PathLike[str] | None = None,
    chunk_size: int = 256,
    find_triples: bool = True,
    support: dict[str, Any] | None = None,
) -> ObjectSpaceMemory:
    """Tessellate the object's pose space, simulate a grasp at every pose, index the shapes.

    Parameters
    ----------
    hand : Hand
    objects : sequence of ObjectModel
        Every object is sampled over the whole grid (small-set recognition).
    grid : PoseGrid
        ``len(grid) * len(objects)`` poses in all.
    scales : sequence of float
        Bucket widths (rad), finest first.
    workers : int
        Processes (spawn context); 1 simulates in this process.
    progress : callable, optional
        Called as ``progress(done_chunks, total_chunks)`` after every chunk.
    checkpoint_path : path, optional
        JSON-lines file the build appends every completed chunk to; if it exists and was
        started with the same header, its chunks are kept and skipped (resume).
    chunk_size : int
        Grid poses per chunk (the unit of work and of resumption).
    find_triples : bool
        Look for each grasp's generating contact triple (needed by :func:`precomputed_answer`;
        the ambiguity experiments do without).
    support : dict, optional
        The resting support (header field; ``None`` for a planar part).

    Returns
    -------
    ObjectSpaceMemory
        With ``build_seconds`` set to this run's wall-clock time.
    """
    if not objects:
        raise InvalidInputError("objects", "at least one object model is required")
    if workers < 1:
        raise InvalidInputError("workers", "must be at least 1", workers)
    t0 = time.perf_counter()
    memory = ObjectSpaceMemory(
        hand=hand,
        objects=tuple(objects),
        grid=grid,
        scales=tuple(scales),
        support=support,
        chunk_size=chunk_size,
    )
    sink = None
    if checkpoint_path is not None:
        path = Path(checkpoint_path)
        if path.exists() and path.stat().st_size > 0:
            stored, good = _read_file(path)
            if stored.header() != memory.header():
                raise InvalidInputError(
                    "checkpoint",
                    f"{path} was started for another hand, object set, grid or scales",
                )
            memory = stored
            with path.open("r+b") as fh:  # cut a torn last line before appending
                fh.truncate(good)
        else:
            path.write_text(_dumps(memory.header()) + "\n", encoding="utf-8")
        sink = path.open("a", encoding="utf-8")
    todo = [c for c in range(memory.n_chunks) if c not in memory.done_chunks]
    total = memory.n_chunks

    def accept(chunk: int, rows: list[dict[str, Any]]) -> None:
        for row in rows:
            memory.add(GridEntry.from_dict(row))
        memory.done_chunks.add(chunk)
        if sink is not None:
            sink.write(_dumps({"chunk": chunk, "entries": rows}) + "\n")
            sink.flush()
        if progress is not None:
            progress(len(memory.done_chunks), total)

    try:
        if progress is not None:
            progress(len(memory.done_chunks), total)
        if workers == 1 or len(todo) <= 1:
            for c in todo:
                accept(*_simulate_chunk(hand, memory.objects, grid, c, chunk_size, find_triples))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futures: list[Future[tuple[int, list[dict[str, Any]]]]] = [
                    pool.submit(
                        _simulate_chunk, hand, memory.objects, grid, c, chunk_size, find_triples
                    )
                    for c in todo
                ]
                for fut in as_completed(futures):
                    accept(*fut.result())
    finally:
        if sink is not None:
            sink.close()
    memory.build_seconds += time.perf_counter() - t0
    return memory


# --------------------------------------------------------------------------- answering


def _hand_matches(a: Hand, b: Hand) -> bool:
    return hand_to_dict(a) == hand_to_dict(b)


#: The warning every object-space memory answer carries: its poses are verified, but the
#: memory does not show that no other pose is consistent.
APPROXIMATE = (
    "approximate: every pose is verified, but the memory cannot show that no other pose is "
    "consistent (complete is false); use mode memory or exact for a complete answer"
)


def precomputed_answer(
    memory: ObjectSpaceMemory,
    hand: Hand,
    objects: Sequence[ObjectModel],
    reading: GraspReading,
    options: SolveOptions,
    max_entries: int = MAX_ENTRIES_RESOLVED,
) -> SolveResult:
    """The best-matching memory entries, re-solved exactly for the query and verified.

    Scales are tried finest first; at each, the distinct generating triples of the bucket's
    entries (closest hand shapes first, at most ``max_entries``) are re-solved by
    :func:`~graspose.core.solver.resolve.resolve`; entries without a triple contribute their stored
    pose if it verifies against the query.  When no bucket yields a verified pose, the
    ``8 * max_entries`` entries nearest in joint space (any bucket, compatible flags) are
    tried the same way.  The first attempt that yields a verified pose answers.  ``source`` is
    ``"precomputed"``.  Every pose returned is verified, but the grid's entries need not hold
    every interpretation of this reading, so ``complete`` is always false and the warnings
    say the answer is approximate (:data:`APPROXIMATE`); ``mode: memory`` or ``exact`` gives a
    complete answer.

    Raises
    ------
    InvalidInputError
        When ``hand`` is not the hand the memory was built for.
    """
    t0 = time.perf_counter()
    if not _hand_matches(hand, memory.hand):
        raise InvalidInputError("hand", "is not the hand this precomputed memory was built for")
    known = {o.id: o for o in memory.objects}
    wanted = [o for o in objects if o.id in known and o.vertices == known[o.id].vertices]
    warnings = [
        f"object {o.id!r} is not in the precomputed memory" for o in objects if o not in wanted
    ]
    stats = SolveStats()
    tol = tolerances_for(hand, options.joint_noise)
    ctx = None
    ids = [o.id for o in wanted]
    tries: list[tuple[str, list[GridEntry]]] = [
        (f"bucket width {memory.scales[level]} rad", entries)
        for level, entries in memory.lookup_levels(reading, ids)
    ]
    tries.append(("nearest entries in joint space", memory.nearest(reading, ids, 8 * max_entries)))
    for label, entries in tries:
        if not entries:
            continue
        triples = _unique([(e.object_id, e.triple) for e in entries if e.triple is not None])
        triples = triples[:max_entries]
        loose = [e for e in entries[:max_entries] if e.triple is None]
        candidates: list[Candidate] = []
        if triples:
            solved = resolve(hand, wanted, reading, options, triples)
            stats.generated_poses += solved.stats.generated_poses
            candidates.extend(solved.candidates)
        if loose:
            if ctx is None:
                ctx = make_context(hand, reading, tol, closing=options.closing_for(hand))
            geo = hand_geometry(hand, reading.joint_angles)
            for e in loose:
                obj = known[e.object_id]
                verts = obj.vertex_array
                pose = e.pose.as_array()
                stats.generated_poses += 1
                if not verify_poses(ctx, verts, pose[None])[0]:
                    continue
                eps = max(tol.distance, 1e-6 * hand.scale)
                if any(
                    c.object_id == obj.id and pose_equivalent(obj, c.pose, e.pose, eps)
                    for c in candidates
                ):
                    continue
                contacts, score = describe_pose(geo, verts, pose, tol)
                candidates.append(Candidate(obj.id, e.pose, round(score, 6), contacts, None))
        if candidates:
            stats.verified_poses = len(candidates)
            result = SolveResult(
                candidates=candidates,
                complete=False,
                stats=stats,
                source="precomputed",
                warnings=[*warnings, f"answered from {label}", APPROXIMATE],
            )
            rank_answer(result, hand, objects, reading, options)  # re-solved or looked up
            stats.solve_ms = (time.perf_counter() - t0) * 1000.0
            return result
    stats.solve_ms = (time.perf_counter() - t0) * 1000.0
    return SolveResult(
        candidates=[],
        complete=False,
        stats=stats,
        source="precomputed",
        warnings=[*warnings, "no precomputed entry matches this hand shape"],
    )


def _unique(items: list[tuple[str, Triple]]) -> list[tuple[str, Triple]]:
    seen: set[tuple[str, Triple]] = set()
    out = []
    for item in items:
        if item not in seen:
            seen.add(item)
            out.append(item)
    return out


def find_memory(memories: Iterable[ObjectSpaceMemory], hand: Hand) -> ObjectSpaceMemory | None:
    """The first memory built for ``hand`` (the application keeps one per hand / support)."""
    for m in memories:
        if _hand_matches(m.hand, hand):
            return m
    return None
