"""One memo for values derived from immutable domain objects, by the objects' identity.

Hands, objects and readings are frozen and built of tuples, so arrays derived from one object
never change.  Hashing them by value on every request would cost what the memo saves, so the
memo compares the objects by identity and keeps a strong reference to each (an id cannot be
reused while its entry lives).  It holds a few entries, oldest out first, and is safe to
share between threads.  Each memo is owned by the module that fills it.
"""

from __future__ import annotations

import threading
from collections.abc import Hashable
from typing import Generic, TypeVar

V = TypeVar("V")


class IdentityMemo(Generic[V]):
    """At most ``size`` values, each keyed by some objects (by identity) and a hashable extra.

    Examples
    --------
    >>> memo: IdentityMemo[int] = IdentityMemo(2)
    >>> part = ("a", "b")
    >>> memo.put((part,), "n", 2)
    >>> memo.get((part,), "n")
    2
    >>> memo.get((tuple(["a", "b"]),), "n") is None  # equal, not the same object
    True
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self._entries: dict[tuple[tuple[int, ...], Hashable], tuple[tuple[object, ...], V]] = {}
        self._lock = threading.Lock()

    def get(self, objects: tuple[object, ...], extra: Hashable = None) -> V | None:
        hit = self._entries.get((tuple(map(id, objects)), extra))
        if hit is None or any(a is not b for a, b in zip(hit[0], objects, strict=True)):
            return None
        return hit[1]

    def put(self, objects: tuple[object, ...], extra: Hashable, value: V) -> None:
        with self._lock:
            if len(self._entries) >= self.size:
                self._entries.pop(next(iter(self._entries)))
            self._entries[(tuple(map(id, objects)), extra)] = (objects, value)
