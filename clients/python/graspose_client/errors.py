"""The client's one error type: what failed, with the service's status and failing field."""

from __future__ import annotations

from typing import Any


class GrasposeClientError(Exception):
    """A call that did not succeed.

    Attributes
    ----------
    status : int or None
        HTTP status (REST), or ``None``.
    code : str or None
        gRPC status code name (``INVALID_ARGUMENT``, ``DEADLINE_EXCEEDED``...), or for REST the
        problem type's slug (``invalid-input``, ``validation-error``...).
    field : str or None
        The failing field in the contract's notation, e.g. ``samples[3].forces``.
    problem : dict or None
        The REST problem document (RFC 9457), when there is one.
    """

    def __init__(
        self,
        message: str,
        *,
        status: int | None = None,
        code: str | None = None,
        field: str | None = None,
        problem: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.field = field
        self.problem = problem

    @property
    def retryable(self) -> bool:
        """Worth another try: the service was unavailable (503 / UNAVAILABLE)."""
        return self.status in (502, 503) or self.code == "UNAVAILABLE"


class DeadlineExceededError(GrasposeClientError):
    """The call's deadline passed (client side or ``DEADLINE_EXCEEDED`` / 504)."""
