"""The shape of JSON objects: required and unknown members, lists, member paths.

The helpers every parser of the JSON contract uses, so that a missing member, an unknown one
and a list of the wrong length are reported with the same field path and message whatever
the body.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from typing import Any

from graspose.core.errors import InvalidInputError


def check_list(
    value: Any, field_name: str, min_len: int = 0, max_len: int | None = None
) -> list[Any]:
    """``value`` as a list of ``min_len`` to ``max_len`` entries, or raise naming the field."""
    if not isinstance(value, Sequence) or isinstance(value, (str, bytes)):
        raise InvalidInputError(field_name, "must be a list", value)
    items = list(value)
    if len(items) < min_len:
        raise InvalidInputError(field_name, f"needs at least {min_len} entries", len(items))
    if max_len is not None and len(items) > max_len:
        raise InvalidInputError(field_name, f"allows at most {max_len} entries", len(items))
    return items


def required(data: Mapping[str, Any], key: str, field_name: str) -> Any:
    """``data[key]``, or raise naming ``field_name.key`` (``key`` when ``field_name`` is "")."""
    if not isinstance(data, Mapping):
        raise InvalidInputError(field_name or "body", "must be an object", data)
    if key not in data:
        raise InvalidInputError(f"{field_name}.{key}" if field_name else key, "is required")
    return data[key]


UNKNOWN_FIELD = "is not a known field"


def check_fields(data: Any, allowed: Sequence[str], field_name: str) -> Mapping[str, Any]:
    """``data`` as a mapping holding no key but ``allowed``, or raise naming the field."""
    if not isinstance(data, Mapping):
        raise InvalidInputError(field_name, "must be an object", data)
    reject_unknown(data, allowed, field_name, UNKNOWN_FIELD)
    return data


def reject_unknown(
    data: Mapping[str, Any], allowed: Sequence[str], field_name: str, message: str
) -> None:
    """Raise naming ``field_name.key`` (``key`` at the top level, ``field_name=""``) for the
    first (sorted) key of ``data`` not allowed."""
    unknown = sorted(str(k) for k in set(data) - set(allowed))
    if unknown:
        raise InvalidInputError(member_path(field_name, unknown[0]), message)


_PLAIN_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def member_path(field_name: str, key: str) -> str:
    """The dotted path of ``key`` inside ``field_name`` (``""``: the top level); a key that
    is not a plain name is written as a JSON string in brackets (``hand[""]``)."""
    if _PLAIN_KEY.fullmatch(key) is None:
        return f"{field_name}[{json.dumps(key)}]"
    return f"{field_name}.{key}" if field_name else key
