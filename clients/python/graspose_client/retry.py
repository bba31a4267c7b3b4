"""Retries with exponential backoff inside one overall deadline."""

from __future__ import annotations

import random
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how patiently an idempotent call is retried.

    Retried: transport failures (connection refused or reset, a read timeout) and "unavailable"
    answers (HTTP 502/503, gRPC ``UNAVAILABLE``).  Never: invalid input, unknown ids, or a
    deadline.  Every graspose call is idempotent (solving, calibrating, ``PUT``/``DELETE``).
    """

    attempts: int = 3
    backoff_s: float = 0.1
    max_backoff_s: float = 2.0
    multiplier: float = 2.0
    jitter: float = 0.2

    def delay(self, attempt: int, retry_after_s: float | None = None) -> float:
        """Seconds to wait before attempt ``attempt + 1`` (``attempt`` counts from 1)."""
        base = min(self.max_backoff_s, self.backoff_s * self.multiplier ** (attempt - 1))
        base *= 1.0 + self.jitter * (2.0 * random.random() - 1.0)
        if retry_after_s is not None:
            base = max(base, min(retry_after_s, self.max_backoff_s))
        return max(0.0, base)


NO_RETRY = RetryPolicy(attempts=1)


class Deadline:
    """An absolute deadline on the monotonic clock (``None``: none)."""

    def __init__(self, seconds: float | None) -> None:
        self.at = None if seconds is None else time.monotonic() + seconds

    def remaining(self) -> float | None:
        return None if self.at is None else self.at - time.monotonic()

    def expired(self) -> bool:
        left = self.remaining()
        return left is not None and left <= 0.0

    def allows(self, wait_s: float) -> bool:
        left = self.remaining()
        return left is None or wait_s < left
