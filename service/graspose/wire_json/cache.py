"""Hands and object models validated once per distinct content.

A cell sends the same hand and the same parts with every request.  Validating an object
model costs about 0.4 ms (the simple-polygon test), more than the rest of the request's
parsing together, and a new ``Hand`` object each time also defeats the solver's identity
memos (hand arrays, request state).  :class:`ParsedModels` keeps the validated value of
each distinct wire form, keyed by its canonical JSON, so a repeated hand or part costs one
``json.dumps`` and returns the very same object.
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from graspose.core.model import Hand, ObjectModel
from graspose.core.solid.mesh import MeshPart
from graspose.wire_json.meshes import Part, part_from_dict
from graspose.wire_json.models import hand_from_dict

T = TypeVar("T")


class ParsedModels:
    """At most ``size`` validated hands and object models, least recently used out first.

    Only values that validated are kept; a bad one raises, as the parser does, every time.
    Safe to share between threads.
    """

    def __init__(self, size: int = 256) -> None:
        self.size = size
        self.hits = 0
        self.misses = 0
        self._values: OrderedDict[tuple[str, str], Hand | Part] = OrderedDict()
        self._lock = threading.Lock()

    def hand(self, data: Any, field_name: str = "hand") -> Hand:
        """:func:`~graspose.wire_json.models.hand_from_dict`, once per distinct ``data``."""
        return self._parsed("hand", data, field_name, hand_from_dict, Hand)

    def object(self, data: Any, field_name: str = "objects[0]") -> Part:
        """:func:`~graspose.wire_json.meshes.part_from_dict`, once per distinct ``data``
        (a 3-D part's mesh is loaded and analysed once)."""
        return self._parsed("object", data, field_name, part_from_dict, (ObjectModel, MeshPart))

    def __len__(self) -> int:
        return len(self._values)

    def _parsed(
        self,
        kind: str,
        data: Any,
        field_name: str,
        parse: Callable[[Any, str], T],
        expected: type[T] | tuple[type, ...],
    ) -> T:
        key = _canonical(data)
        if key is None:  # not plain JSON: the parser says what is wrong with it
            return parse(data, field_name)
        with self._lock:
            found = self._values.get((kind, key))
            if found is not None:
                self._values.move_to_end((kind, key))
                self.hits += 1
        if isinstance(found, expected):
            return found  # type: ignore[return-value]
        value = parse(data, field_name)
        with self._lock:
            self.misses += 1
            self._values[(kind, key)] = value  # type: ignore[assignment]
            while len(self._values) > self.size:
                self._values.popitem(last=False)
        return value


def _canonical(data: Any) -> str | None:
    """The canonical JSON of a wire object, or ``None`` for anything else (NaN included)."""
    if not isinstance(data, Mapping):
        return None
    try:
        return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError):
        return None
