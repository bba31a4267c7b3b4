"""Access control: API keys per robot cell, each cell confined to its own memory and registry.

With no keys configured (the default) every caller is the shared cell and sees one memory and
one registry.  With ``GRASPOSE_API_KEYS=cellA=<key>,cellB=<key>`` every ``/v1`` call and every
gRPC call must present a key (``X-API-Key`` header or ``Authorization: Bearer``; gRPC metadata
``x-api-key`` or ``authorization``).  The key names the caller's :class:`Cell`, and the cell
prefixes every memory namespace and every registered id the caller touches, so one cell can
neither read nor overwrite another's entries, hands or objects.
"""

from __future__ import annotations

import hashlib
import hmac
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from graspose.app.errors import AuthenticationError

#: What a cell name may look like (it becomes part of Redis keys).
CELL_NAME_PATTERN = r"^[A-Za-z0-9_-]{1,32}$"
_CELL_RE = re.compile(CELL_NAME_PATTERN)
#: Shortest API key accepted in the configuration (a shorter one is guessable).
MIN_KEY_LENGTH = 16
#: Header and gRPC metadata key of the API key.
API_KEY_HEADER = "X-API-Key"


@dataclass(frozen=True)
class Cell:
    """The robot cell a caller acts for; ``name`` is empty for the shared cell (no keys)."""

    name: str = ""

    def namespace(self, hand_fingerprint: str) -> str:
        """The memory namespace of one hand for this cell."""
        return f"{self.name}.{hand_fingerprint}" if self.name else hand_fingerprint

    def resource_id(self, resource_id: str) -> str:
        """The id a registered hand or object is stored under for this cell."""
        return f"{self.name}/{resource_id}" if self.name else resource_id


SHARED = Cell()


def _digest(key: str) -> bytes:
    return hashlib.sha256(key.encode("utf-8")).digest()


def parse_api_keys(text: str) -> dict[str, str]:
    """``cell=key,cell=key`` -> ``{key: cell}``; a cell may have several keys (rotation).

    Raises
    ------
    ValueError
        On a malformed entry, a bad cell name, a short key, or a key given twice; the message
        never contains a key.
    """
    out: dict[str, str] = {}
    entries = [e.strip() for e in text.split(",") if e.strip()]
    if not entries:
        raise ValueError("api_keys: give one or more cell=key entries, comma-separated")
    for i, entry in enumerate(entries):
        cell, sep, key = entry.partition("=")
        cell, key = cell.strip(), key.strip()
        if not sep:
            raise ValueError(f"api_keys: entry {i} is not cell=key")
        if not _CELL_RE.match(cell):
            raise ValueError(
                f"api_keys: entry {i}: the cell name must be 1-32 letters, digits, _ or -"
            )
        # Messages name the entry by index only: an entry written the wrong way round
        # (key=cell) would otherwise print the key as the "cell".
        if len(key) < MIN_KEY_LENGTH:
            raise ValueError(
                f"api_keys: entry {i}: the key must have at least {MIN_KEY_LENGTH} characters"
            )
        if key in out:
            raise ValueError(f"api_keys: entry {i} repeats the key of another entry")
        out[key] = cell
    return out


class AccessPolicy:
    """Maps presented API keys to cells (constant-time comparison of key digests).

    Parameters
    ----------
    keys : mapping of str to str, optional
        API key -> cell name.  Empty or absent: access control is off and every caller is
        :data:`SHARED`.
    """

    def __init__(self, keys: Mapping[str, str] | None = None) -> None:
        self._cells: list[tuple[bytes, Cell]] = [
            (_digest(key), Cell(cell)) for key, cell in (keys or {}).items()
        ]

    @classmethod
    def from_text(cls, text: str | None) -> AccessPolicy:
        """The policy of a ``GRASPOSE_API_KEYS`` value (``None``: no access control)."""
        return cls(None if text is None else parse_api_keys(text))

    @property
    def enabled(self) -> bool:
        return bool(self._cells)

    @property
    def cells(self) -> frozenset[str]:
        return frozenset(c.name for _, c in self._cells)

    def authenticate(self, key: str | None) -> Cell:
        """The cell of ``key``; :data:`SHARED` when access control is off.

        Raises
        ------
        AuthenticationError
            Access control is on and ``key`` is missing or unknown.
        """
        if not self._cells:
            return SHARED
        if not key:
            raise AuthenticationError(f"this service needs an API key ({API_KEY_HEADER})")
        presented = _digest(key)
        found: Cell | None = None
        for digest, cell in self._cells:  # every entry compared: no early exit to time
            if hmac.compare_digest(digest, presented):
                found = cell
        if found is None:
            raise AuthenticationError("the API key is not known")
        return found


def key_from_headers(items: Iterable[tuple[str, str]]) -> str | None:
    """The API key in ``x-api-key`` or ``authorization: Bearer <key>`` (names case-insensitive)."""
    bearer: str | None = None
    for name, value in items:
        lname = name.lower()
        if lname == "x-api-key" and value.strip():
            return value.strip()
        if lname == "authorization":
            scheme, _, token = value.strip().partition(" ")
            if scheme.lower() == "bearer" and token.strip():
                bearer = token.strip()
    return bearer
