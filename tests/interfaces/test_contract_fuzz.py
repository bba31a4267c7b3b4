"""Schemathesis on the committed ``openapi.yaml`` against the live app, every operation.

The schema is the committed file, not the app's live one, so a drift between the two fails
here too.  The app is built by ``create_app`` (a real solver pool, the embedded store) and
reached in process through schemathesis's ASGI client, which runs the app's lifespan once for
the module.  Checks (the same as the long run, ``python bench/fuzz.py``): no 5xx; status code,
content type, headers and body as the schema documents them; schema-violating data rejected;
every 4xx a problem+json naming the failing field (``fuzz.problem_names_field``).

Bounded for CI: ``MAX_EXAMPLES`` cases per operation, derandomised (the same cases every run).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis import checks as st_checks
from schemathesis.python import asgi

from graspose.app.settings import Settings
from graspose.rest import create_app

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

from fuzz import BUILTIN_CHECKS, CONFIG_TOML, problem_names_field  # noqa: E402

MAX_EXAMPLES = 25
# xdist folds schemathesis's per-operation tests into one: this module runs in the serial part
pytestmark = pytest.mark.serial
CHECKS = [getattr(st_checks, name) for name in BUILTIN_CHECKS] + [problem_names_field]

schema = schemathesis.openapi.from_path(
    ROOT / "openapi.yaml", config=schemathesis.Config.from_str(CONFIG_TOML)
)
schema.app = create_app(Settings(workers=1, max_body_bytes=1 << 20))


@pytest.fixture(scope="module", autouse=True)
def _stop_the_app() -> Iterator[None]:
    """Run the app's shutdown (solver pool, store) once the module's cases are done."""
    yield
    asgi.shutdown_lifespans()


def test_every_operation_is_fuzzed() -> None:
    operations = {result.ok().label for result in schema.get_all_operations()}  # type: ignore[union-attr]
    documented = {
        f"{method.upper()} {path}"
        for path, item in schema.raw_schema["paths"].items()
        for method in item
    }
    assert operations == documented and len(operations) >= 16


@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=list(HealthCheck),
)
def test_contract(case: schemathesis.Case[Any]) -> None:
    case.call_and_validate(checks=CHECKS)
