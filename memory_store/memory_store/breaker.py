"""A small circuit breaker: open after N consecutive failures, half-open after a cool-down."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Literal

BreakerState = Literal["closed", "open", "half_open"]


class CircuitBreaker:
    """Closed: calls pass.  Open: calls fail fast until ``cooldown_s`` has passed.
    Half-open: one probe call passes; its success closes the breaker, its failure
    re-opens it for another cool-down.
    """

    def __init__(
        self,
        failure_threshold: int = 3,
        cooldown_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if failure_threshold < 1:
            raise ValueError("failure_threshold must be >= 1")
        self.failure_threshold = failure_threshold
        self.cooldown_s = cooldown_s
        self._clock = clock
        self._failures = 0
        self._opened_at = 0.0
        self._state: BreakerState = "closed"
        self._probe_in_flight = False
        self.opened_count = 0

    @property
    def state(self) -> BreakerState:
        if self._state == "open" and self._clock() - self._opened_at >= self.cooldown_s:
            return "half_open"
        return self._state

    def allow(self) -> bool:
        """Whether a call may go to the backend now (a half-open breaker lets one probe through)."""
        state = self.state
        if state == "closed":
            return True
        if state == "open":
            return False
        if self._probe_in_flight:
            return False
        self._state = "half_open"
        self._probe_in_flight = True
        return True

    def success(self) -> None:
        self._failures = 0
        self._state = "closed"
        self._probe_in_flight = False

    def failure(self) -> None:
        self._probe_in_flight = False
        self._failures += 1
        if self._state == "half_open" or self._failures >= self.failure_threshold:
            if self._state != "open":
                self.opened_count += 1
            self._state = "open"
            self._opened_at = self._clock()
