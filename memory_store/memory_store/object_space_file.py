"""The object-space memory's stored form: versioned JSON lines (never pickle).

Line 1 is the header (schema, version, hand, objects, grid, scales, ``support``, chunk size);
every further line is one completed grid chunk, ``{"chunk": k, "entries": [...]}``.  The same
lines are a file (:func:`write_memory_file`, :func:`read_memory_file`) or a Redis list
(:mod:`memory_store.object_space`).  A build with a checkpoint file
(:class:`CheckpointFile`) appends each chunk as it completes and, restarted, skips the
chunks the file already holds (a torn last line is cut off).

The numeric core (:mod:`graspose.core.memory`) holds the memory and builds it; this module
only converts it.  Hands and objects are written in the JSON contract's shape
(:mod:`graspose.wire_json`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from graspose.core.errors import InvalidInputError
from graspose.core.memory.grid import GridEntry, PoseGrid
from graspose.core.memory.precomputed import ObjectSpaceMemory
from graspose.core.model import Pose, Triple
from graspose.wire_json import (
    contact_from_dict,
    contact_to_dict,
    hand_from_dict,
    hand_to_dict,
    object_from_dict,
    object_to_dict,
)

SCHEMA = "graspose.object-space-memory"
VERSION = 1


# --------------------------------------------------------------------------- grid and entries


def grid_to_dict(grid: PoseGrid) -> dict[str, Any]:
    return {
        "x": list(grid.x),
        "y": list(grid.y),
        "theta": list(grid.theta),
        "step_xy": grid.step_xy,
        "step_theta": grid.step_theta,
    }


def grid_from_dict(data: Mapping[str, Any]) -> PoseGrid:
    try:
        return PoseGrid(
            x=(float(data["x"][0]), float(data["x"][1])),
            y=(float(data["y"][0]), float(data["y"][1])),
            theta=(float(data["theta"][0]), float(data["theta"][1])),
            step_xy=float(data["step_xy"]),
            step_theta=float(data["step_theta"]),
        )
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise InvalidInputError("grid", f"malformed grid ({exc})") from None


def entry_to_row(entry: GridEntry) -> dict[str, Any]:
    """One entry as a compact JSON object (one-letter keys: a memory holds many)."""
    return {
        "o": entry.object_id,
        "i": entry.index,
        "p": [entry.pose.x, entry.pose.y, entry.pose.theta],
        "q": [list(r) for r in entry.joint_angles],
        "f": [list(r) for r in entry.torque_flags],
        "l": [list(r) for r in entry.link_contacts],
        "pc": entry.palm_contact,
        "c": [contact_to_dict(c) for c in entry.contacts],
        "t": None if entry.triple is None else [contact_to_dict(c) for c in entry.triple],
    }


def entry_from_row(data: Mapping[str, Any]) -> GridEntry:
    """The inverse of :func:`entry_to_row`."""
    try:
        t = data["t"]
        triple: Triple | None = None
        if t is not None:
            a, b, c = (contact_from_dict(x, "memory.entry.t") for x in t)
            triple = (a, b, c)
        p = data["p"]
        return GridEntry(
            object_id=str(data["o"]),
            index=int(data["i"]),
            pose=Pose(float(p[0]), float(p[1]), float(p[2])),
            joint_angles=tuple(tuple(float(x) for x in r) for r in data["q"]),
            torque_flags=tuple(tuple(bool(x) for x in r) for r in data["f"]),
            link_contacts=tuple(tuple(bool(x) for x in r) for r in data["l"]),
            palm_contact=bool(data["pc"]),
            contacts=tuple(contact_from_dict(c, "memory.entry.c") for c in data["c"]),
            triple=triple,
        )
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise InvalidInputError("memory.entry", f"malformed entry ({exc})") from None


# --------------------------------------------------------------------------- the memory


def memory_header(memory: ObjectSpaceMemory) -> dict[str, Any]:
    """The header line's value: what the memory was built for."""
    return {
        "schema": SCHEMA,
        "v": VERSION,
        "hand": hand_to_dict(memory.hand),
        "objects": [object_to_dict(o) for o in memory.objects],
        "grid": grid_to_dict(memory.grid),
        "scales": list(memory.scales),
        "support": memory.support,
        "chunk_size": memory.chunk_size,
    }


def memory_lines(memory: ObjectSpaceMemory) -> list[str]:
    """The memory as JSON lines: the header, then one line per grid chunk."""
    by_chunk: dict[int, list[dict[str, Any]]] = {c: [] for c in memory.done_chunks}
    for e in memory.entries:
        by_chunk.setdefault(e.index // memory.chunk_size, []).append(entry_to_row(e))
    out = [_dumps(memory_header(memory))]
    out.extend(_dumps({"chunk": c, "entries": by_chunk[c]}) for c in sorted(by_chunk))
    return out


def memory_size_bytes(memory: ObjectSpaceMemory) -> int:
    """Size of the memory as JSON lines, one per entry (bytes): the header's line plus each
    entry's (a saved file groups the entries by chunk, a few bytes more per chunk)."""
    header = len(_dumps(memory_header(memory))) + 1
    return header + sum(len(_dumps(entry_to_row(e))) + 1 for e in memory.entries)


def write_memory_file(memory: ObjectSpaceMemory, path: str | os.PathLike[str]) -> int:
    """Write the memory as JSON lines (header, then one line per chunk); returns bytes."""
    tmp = Path(f"{os.fspath(path)}.tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        for line in memory_lines(memory):
            fh.write(line + "\n")
    tmp.replace(path)
    return Path(path).stat().st_size


def memory_from_lines(lines: Sequence[bytes | str], source: str = "memory") -> ObjectSpaceMemory:
    """Read a memory from the JSON lines of :func:`memory_lines` (e.g. as kept in Redis)."""
    raw = b"\n".join(x.encode() if isinstance(x, str) else x for x in lines) + b"\n"
    memory, _good = _read_bytes(raw, source)
    return memory


def read_memory_file(path: str | os.PathLike[str]) -> ObjectSpaceMemory:
    """Read a memory written by :func:`write_memory_file` or by a (possibly interrupted) build."""
    memory, _good = _read_file(Path(path))
    return memory


class CheckpointFile:
    """A build's checkpoint as a JSON-lines file (a :class:`~graspose.core.memory.precomputed.
    Checkpoint`): the build appends every completed chunk; a file that exists and was started
    with the same header is resumed, its chunks kept and skipped (a torn last line cut off).

    Use as a context manager around
    :func:`~graspose.core.memory.precomputed.build_object_space_memory` (``checkpoint=``).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._sink: TextIO | None = None

    def resume(self, fresh: ObjectSpaceMemory) -> ObjectSpaceMemory:
        """Raises :class:`InvalidInputError` (``checkpoint``) for a file of another build."""
        memory = fresh
        if self.path.exists() and self.path.stat().st_size > 0:
            stored, good = _read_file(self.path)
            if memory_header(stored) != memory_header(fresh):
                raise InvalidInputError(
                    "checkpoint",
                    f"{self.path} was started for another hand, object set, grid or scales",
                )
            memory = stored
            with self.path.open("r+b") as fh:  # cut a torn last line before appending
                fh.truncate(good)
        else:
            self.path.write_text(_dumps(memory_header(fresh)) + "\n", encoding="utf-8")
        self._sink = self.path.open("a", encoding="utf-8")
        return memory

    def append(self, chunk: int, entries: list[GridEntry]) -> None:
        if self._sink is None:
            raise RuntimeError("resume() opens the checkpoint before the first append")
        rows = [entry_to_row(e) for e in entries]
        self._sink.write(_dumps({"chunk": chunk, "entries": rows}) + "\n")
        self._sink.flush()

    def close(self) -> None:
        if self._sink is not None:
            self._sink.close()
            self._sink = None

    def __enter__(self) -> CheckpointFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- reading


def _dumps(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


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
        grid=grid_from_dict(data["grid"]),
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
            memory.add(entry_from_row(e))
        good += len(line) + 1
    return memory, good
