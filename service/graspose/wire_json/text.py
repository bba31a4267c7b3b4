"""JSON text to values: the strict parser every interface reads request bodies with."""

from __future__ import annotations

import json
from typing import Any


class NonFiniteNumberError(ValueError):
    """A ``NaN`` / ``Infinity`` literal: JSON has no such number and the contract none."""

    def __init__(self, literal: str) -> None:
        super().__init__(f"non-finite number literal {literal} is not allowed")


def _reject_constant(literal: str) -> Any:
    raise NonFiniteNumberError(literal)


def loads_strict(text: str | bytes) -> Any:
    """``json.loads`` that refuses the ``NaN``, ``Infinity`` and ``-Infinity`` literals.

    Raises
    ------
    ValueError
        ``json.JSONDecodeError`` for text that is not JSON (or not UTF-8),
        :class:`NonFiniteNumberError` for a non-finite literal, and :class:`TooDeepError`
        for nesting deeper than the parser's recursion allows.
    """
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise TooDeepError() from None


class TooDeepError(ValueError):
    """Arrays or objects nested deeper than the parser goes (no valid request nests so)."""

    def __init__(self) -> None:
        super().__init__("nested too deeply")


def json_error_reason(exc: ValueError) -> str:
    """What :func:`loads_strict` objected to, in a few words (no position: the text is long)."""
    return exc.msg if isinstance(exc, json.JSONDecodeError) else str(exc)
