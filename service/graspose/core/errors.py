"""One root exception with small, meaningful subclasses."""

from __future__ import annotations

from typing import Any


class GrasposeError(Exception):
    """Root of every error graspose raises on purpose."""


class InvalidInputError(GrasposeError, ValueError):
    """An input value is malformed or inconsistent.

    Parameters
    ----------
    field : str
        Dotted path of the offending field, e.g. ``hand.fingers[1].links[0].length``.
    message : str
        What is wrong, in words a cell engineer can act on.
    value : object, optional
        The offending value (kept short in the message).
    """

    def __init__(self, field: str, message: str, value: Any = None) -> None:
        self.field = field
        self.message = message
        self.value = value
        shown = "" if value is None else f" (got {_short(value)})"
        super().__init__(f"{field}: {message}{shown}")


class UnknownResourceError(GrasposeError, KeyError):
    """A referenced hand or object id is not registered."""

    def __init__(self, kind: str, resource_id: str) -> None:
        self.kind = kind
        self.resource_id = resource_id
        super().__init__(f"{kind} {_short(resource_id)} is not registered")

    def __str__(self) -> str:
        return f"{self.kind} {_short(self.resource_id)} is not registered"


class GraspSimulationError(GrasposeError):
    """The grasp cannot be simulated (e.g. the open hand already overlaps the object)."""


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
