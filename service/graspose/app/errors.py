"""Errors of the application layer (translated to problem+json once, at the REST boundary)."""

from __future__ import annotations

from graspose.core.errors import GrasposeError, UnknownResourceError


class ServiceUnavailableError(GrasposeError):
    """The service cannot answer now (a dependency is down, the solver queue is full)."""

    def __init__(self, message: str, retry_after_s: float | None = None) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class SolverTimeoutError(GrasposeError):
    """A solver worker outlived the request's deadline (and was replaced)."""


class NotAvailableError(GrasposeError):
    """A feature this build does not have yet (e.g. the renderer)."""


class RegistryLimitError(GrasposeError):
    """The registry is full."""


class UnknownReferenceError(UnknownResourceError):
    """A request names an id that is not registered; ``field`` is where it named it."""

    def __init__(self, kind: str, resource_id: str, field: str) -> None:
        super().__init__(kind, resource_id)
        self.field = field


class AuthenticationError(GrasposeError):
    """Access control is on and the call presents no API key, or an unknown one."""


class LimitExceededError(GrasposeError):
    """A call went past a configured limit (e.g. the samples of one calibration stream)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
