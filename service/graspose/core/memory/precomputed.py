"""The precomputed tessellated object-space memory (Siegel 1991, chapter 4; docs/memory.md).

Build: sample object poses ``(x, y, theta)`` on a grid over the hand's workspace, close the
hand on the object at every pose with :func:`~.grasp.simulate_grasp`, and store
the resulting hand shape -> (object, pose, contact configuration, generating contact triple).
Entries are indexed by their joint angles quantised at several bucket widths (finest first)
plus the torque flags.

Use: :mod:`.answer` (``precomputed_answer``) looks the query's hand shape up here.  The grid
and its entries are :mod:`.grid`; this module holds the memory, its lookup and its build (a
process pool over grid chunks).

Storage: the memory's stored form (versioned JSON lines, a checkpointed build) is
:mod:`memory_store.object_space_file`; the core keeps no wire code.  A build given a
``Checkpoint`` resumes from it (skipping the chunks it holds) and records each completed
chunk there.

The header's ``support`` field names the resting support the memory was built for: ``None``
for a planar part in a planar hand.  For a 3-D part resting on a table the later extension
builds one 2-D memory per stable face (``support = {"face": k, ...}``) and answers with the
union over the faces' memories; nothing in the entry key depends on it.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any, Protocol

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
from graspose.core.model import GraspReading, Hand, ObjectModel

FloatArray = NDArray[np.float64]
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

    def in_grid_order(self) -> ObjectSpaceMemory:
        """This memory with its entries in grid order (itself when they already are).

        A parallel build, and a resumed one, add chunks as they finish; in grid order the
        memory, and everything that depends on the order of its entries, is the same whatever
        the workers did.
        """
        indices = [e.index for e in self.entries]
        if all(a < b for a, b in itertools.pairwise(indices)):
            return self
        return ObjectSpaceMemory(
            hand=self.hand,
            objects=self.objects,
            grid=self.grid,
            scales=self.scales,
            support=self.support,
            chunk_size=self.chunk_size,
            entries=sorted(self.entries, key=lambda e: e.index),
            done_chunks=set(self.done_chunks),
            build_seconds=self.build_seconds,
        )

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


# --------------------------------------------------------------------------- build


ProgressFn = Callable[[int, int], None]


class Checkpoint(Protocol):
    """Where a build resumes from and records its progress (the core keeps no file format)."""

    def resume(self, fresh: ObjectSpaceMemory) -> ObjectSpaceMemory:
        """The memory to continue: ``fresh`` (empty) or one of the same header with some
        chunks done; raise :class:`InvalidInputError` if the record is of another build."""
        ...

    def append(self, chunk: int, entries: list[GridEntry]) -> None:
        """Record one completed chunk."""
        ...


def build_object_space_memory(
    hand: Hand,
    objects: Sequence[ObjectModel],
    grid: PoseGrid,
    scales: Sequence[float] = DEFAULT_SCALES,
    workers: int = 1,
    progress: ProgressFn | None = None,
    chunk_size: int = 256,
    find_triples: bool = True,
    support: dict[str, Any] | None = None,
    checkpoint: Checkpoint | None = None,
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
    chunk_size : int
        Grid poses per chunk (the unit of work and of resumption).
    find_triples : bool
        Look for each grasp's generating contact triple (needed by :func:`precomputed_answer`;
        the ambiguity experiments do without).
    support : dict, optional
        The resting support (header field; ``None`` for a planar part).
    checkpoint : Checkpoint, optional
        Where the build resumes from and appends each completed chunk to (e.g. a file:
        :class:`memory_store.object_space_file.CheckpointFile`).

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
    memory = ObjectSpaceMemory(hand, tuple(objects), grid, tuple(scales), support, chunk_size)
    if checkpoint is not None:
        memory = checkpoint.resume(memory)
    todo = [c for c in range(memory.n_chunks) if c not in memory.done_chunks]
    total = memory.n_chunks

    def accept(chunk: int, entries: list[GridEntry]) -> None:
        for entry in entries:
            memory.add(entry)
        memory.done_chunks.add(chunk)
        if checkpoint is not None:
            checkpoint.append(chunk, entries)
        if progress is not None:
            progress(len(memory.done_chunks), total)

    if progress is not None:
        progress(len(memory.done_chunks), total)
    if workers == 1 or len(todo) <= 1:
        for c in todo:
            accept(*simulate_chunk(hand, memory.objects, grid, c, chunk_size, find_triples))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures: list[Future[tuple[int, list[GridEntry]]]] = [
                pool.submit(simulate_chunk, hand, memory.objects, grid, c, chunk_size, find_triples)
                for c in todo
            ]
            for fut in as_completed(futures):
                accept(*fut.result())
    memory.build_seconds += time.perf_counter() - t0
    return memory.in_grid_order()
