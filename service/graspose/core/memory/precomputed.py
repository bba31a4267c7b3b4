"""The precomputed tessellated object-space memory (Siegel 1991, chapter 4; DESIGN.md §4.5).

Build: sample object poses ``(x, y, theta)`` on a grid over the hand's workspace, close the
hand on the object at every pose with :func:`~.grasp.simulate_grasp`, and store
the resulting hand shape -> (object, pose, contact configuration, generating contact triple).
Entries are indexed by their joint angles quantised at several bucket widths (finest first)
plus the torque flags.

Use: :mod:`.answer` (``precomputed_answer``) looks the query's hand shape up here.  The grid
and its entries are :mod:`.grid`; this module holds the memory, its file format and its build
(a process pool over grid chunks, with a checkpoint file).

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
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import InvalidInputError
from graspose.core.memory.grid import (
    BucketKey,
    GridEntry,
    PoseGrid,
    bucket_key,
    simulate_chunk,
)
from graspose.core.model import (
    GraspReading,
    Hand,
    ObjectModel,
    hand_from_dict,
    hand_to_dict,
    object_from_dict,
    object_to_dict,
)

FloatArray = NDArray[np.float64]
SCHEMA = "graspose.object-space-memory"
VERSION = 1
#: Default bucket widths (rad), finest first (the on-demand memory's defaults).
DEFAULT_SCALES = (0.002, 0.01, 0.05)
#: Queries with more null flags than this are not expanded over flag completions.
MAX_NULL_FLAGS = 8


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
                accept(*simulate_chunk(hand, memory.objects, grid, c, chunk_size, find_triples))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futures: list[Future[tuple[int, list[dict[str, Any]]]]] = [
                    pool.submit(
                        simulate_chunk, hand, memory.objects, grid, c, chunk_size, find_triples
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
