"""Shared fixtures: a real redis-server on a free port (never the machine's 6379)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from support.redis_server import RedisServer, redis_available


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--full",
        action="store_true",
        help="run every evidence set at its full size (CI runs the headline sets in full and "
        "the variants on a fixed half; see the README)",
    )


@pytest.fixture(scope="session")
def full(request: pytest.FixtureRequest) -> bool:
    """Whether ``--full`` was given: the variant sets run at their full size."""
    return bool(request.config.getoption("--full"))


def _require_redis() -> None:
    if not redis_available():
        pytest.skip("redis-server is not installed (apt-get install redis-server)")


@pytest.fixture(scope="session")
def redis_server() -> Iterator[RedisServer]:
    """One redis-server for the session; tests flush what they need."""
    _require_redis()
    with RedisServer() as server:
        yield server


@pytest.fixture()
def fresh_redis() -> Iterator[RedisServer]:
    """A redis-server of this test alone (it may kill and restart it)."""
    _require_redis()
    with RedisServer() as server:
        yield server


@pytest.fixture(scope="session")
def anyio_backend() -> str:
    """Async tests (``pytest.mark.anyio``) run on asyncio."""
    return "asyncio"
