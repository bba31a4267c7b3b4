"""Contract fuzzing of the REST API: schemathesis against ``openapi.yaml`` over real HTTP.

Run ``python bench/fuzz.py [--examples N] [--seed S] [--out bench/results/fuzz.json]``.  It starts
``graspose serve`` (one uvicorn process, one solver worker, the embedded store) on a free
loopback port, runs the schemathesis CLI (``st run``) on the committed ``openapi.yaml`` (every
operation; phases coverage, fuzzing and stateful; positive and negative data), and writes the
figures: operations, test cases generated, failures by check, time.  ``fuzz.md`` beside the JSON
holds the same as a table.

Checks: no server error, status code / content type / headers / body conform to the schema,
schema-violating data is rejected (400 / 404 / 405 / 413 / 415 / 422), and
:func:`problem_names_field` (this module, loaded by the CLI as a hooks module): a 4xx answer is
``application/problem+json`` and, for a body or parameter error, names the failing field.

``tests/interfaces/test_contract_fuzz.py`` runs the same checks in process with a few examples per
operation; this is the long run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import schemathesis
from report import free_port

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = ROOT / "openapi.yaml"
DEFAULT_OUT = ROOT / "bench" / "results" / "fuzz.json"
PROBLEM_JSON = "application/problem+json"

#: Statuses that count as rejecting schema-violating data (413: a body over the size limit).
REJECTION_STATUSES = ["400", "404", "405", "413", "415", "422"]
CONFIG_TOML = f"""
[checks.negative_data_rejection]
expected-statuses = {json.dumps(REJECTION_STATUSES)}
"""
#: The built-in checks run (by name), then ours.
BUILTIN_CHECKS = (
    "not_a_server_error",
    "status_code_conformance",
    "content_type_conformance",
    "response_headers_conformance",
    "response_schema_conformance",
    "negative_data_rejection",
)
CHECKS = (*BUILTIN_CHECKS, "problem_names_field")
#: 4xx statuses whose problem must name the failing field.
FIELD_STATUSES = frozenset({400, 413, 415, 422})


def _header(response: schemathesis.Response, name: str) -> str:
    values = response.headers.get(name.lower()) or [""]
    return str(values[0])


@schemathesis.check
def problem_names_field(
    ctx: schemathesis.CheckContext, response: schemathesis.Response, case: schemathesis.Case[Any]
) -> bool | None:
    """A 4xx answer is problem+json; a 400 / 413 / 415 / 422 one names a non-empty ``field``.

    A 422 schema error also lists ``errors`` whose first entry names that same field.
    """
    status = response.status_code
    if not 400 <= status < 500:
        return None
    ctype = _header(response, "content-type").split(";")[0].strip()
    if ctype != PROBLEM_JSON:
        raise AssertionError(f"a {status} answer is {ctype!r}, not {PROBLEM_JSON}")
    try:
        problem = json.loads(response.content)
    except ValueError as exc:
        raise AssertionError(f"a {status} problem body is not JSON: {exc}") from None
    if not isinstance(problem, dict) or problem.get("status") != status:
        raise AssertionError(f"the problem's status is not {status}: {problem!r:.200}")
    if not problem.get("type", "").startswith("urn:graspose:problem:"):
        raise AssertionError(f"the problem has no graspose type: {problem!r:.200}")
    if status in FIELD_STATUSES:
        field = problem.get("field")
        if not isinstance(field, str) or not field:
            raise AssertionError(f"a {status} problem names no field: {problem!r:.300}")
        if problem["type"].endswith(":validation-error"):
            errors = problem.get("errors") or []
            if not errors or errors[0].get("field") != field:
                raise AssertionError(f"errors[0] does not name {field!r}: {problem!r:.300}")
    return True


# ------------------------------------------------------------------------- the run


def start_server(port: int, log: Path) -> subprocess.Popen[bytes]:
    """``graspose serve`` on the embedded store, its output in ``log`` (a pipe nobody reads
    would fill up and block the server)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPOSE_")}
    env["GRASPOSE_LOG_LEVEL"] = "warning"
    cmd = [sys.executable, "-m", "graspose.serve_cli", "serve", "--port", str(port)]
    with log.open("wb") as sink:
        proc = subprocess.Popen(cmd, env=env, stdout=sink, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"graspose serve exited: {log.read_text()[-2000:]}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1.0).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise RuntimeError("graspose serve did not start within 60 s")


def run_schemathesis(url: str, examples: int, seed: int, workdir: Path) -> dict[str, Any]:
    """``st run`` on the committed schema; returns its JSON report."""
    config = workdir / "schemathesis.toml"
    config.write_text(CONFIG_TOML)
    report = workdir / "report.json"
    st = Path(sys.executable).with_name("st")
    cmd = [
        str(st), "--config-file", str(config), "run", str(SCHEMA), "--url", url,
        "--max-examples", str(examples), "--seed", str(seed), "--checks", ",".join(CHECKS),
        "--workers", "1", "--request-timeout", "30", "--output-truncate", "true",
        "--report", "json", "--report-json-path", str(report),
    ]  # fmt: skip
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT / "bench"), os.environ.get("PYTHONPATH", "")]),
        "SCHEMATHESIS_HOOKS": "fuzz",
    }
    log = workdir / "st.log"
    with log.open("wb") as out:
        code = subprocess.run(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, check=False)
    if not report.exists():
        raise RuntimeError(f"st run wrote no report (exit {code.returncode}):\n{log.read_text()}")
    data: dict[str, Any] = json.loads(report.read_text())
    data["_log_tail"] = log.read_text()[-4000:]
    return data


def figures(report: dict[str, Any], examples: int, seed: int, wall_s: float) -> dict[str, Any]:
    by_check: dict[str, int] = {}
    for failure in report.get("failures", []):
        key = f"{failure.get('code', '')} {failure.get('title', '')}".strip()
        by_check[key] = by_check.get(key, 0) + int(failure.get("count", 1))
    cases = report.get("test_cases", {})
    return {
        "command": f"python bench/fuzz.py --examples {examples} --seed {seed}",
        "schemathesis": report.get("schemathesis_version"),
        "machine": f"{os.cpu_count()} cores, {platform.platform()}, "
        f"Python {platform.python_version()}",
        "server": "graspose serve: one uvicorn process, one solver worker, embedded store",
        "max_examples_per_operation": examples,
        "seed": seed,
        "checks": list(CHECKS),
        "operations": report.get("operations", {}),
        "phases": {k: v.get("status") for k, v in report.get("phases", {}).items()},
        "cases_generated": cases.get("generated", 0),
        "cases_with_failures": cases.get("with_failures", 0),
        "unique_failures": cases.get("unique_failures", 0),
        "failures_by_check": by_check,
        "failures": report.get("failures", []),
        "errors": report.get("errors", []),
        "schemathesis_time_s": round(float(report.get("running_time", 0.0)), 1),
        "wall_time_s": round(wall_s, 1),
        "exit_code": report.get("exit_code"),
    }


def markdown(fig: dict[str, Any]) -> str:
    ops = fig["operations"]
    failures = fig["failures_by_check"] or {"(none)": 0}
    lines = [
        "# Contract fuzzing (schemathesis on openapi.yaml)",
        "",
        f"Command: `{fig['command']}`  ",
        f"Machine: {fig['machine']}; {fig['server']}; schemathesis {fig['schemathesis']}.",
        "",
        "| operations tested | cases generated | cases with failures | unique failures | time |",
        "|---|---|---|---|---|",
        f"| {ops.get('tested', 0)} / {ops.get('total', 0)} | {fig['cases_generated']} "
        f"| {fig['cases_with_failures']} | {fig['unique_failures']} "
        f"| {fig['schemathesis_time_s']} s |",
        "",
        "Checks: " + ", ".join(f"`{c}`" for c in fig["checks"]) + ".",
        "",
        "| failing check | count |",
        "|---|---|",
        *(f"| {name} | {count} |" for name, count in failures.items()),
        "",
        "Phases: " + ", ".join(f"{k} {v}" for k, v in fig["phases"].items()) + ".",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=200, help="max examples per operation")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    port = free_port()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        server = start_server(port, Path(tmp) / "serve.log")
        try:
            url = f"http://127.0.0.1:{port}"
            report = run_schemathesis(url, args.examples, args.seed, Path(tmp))
        finally:
            server.terminate()
            try:
                server.wait(30)
            except subprocess.TimeoutExpired:
                server.kill()
    fig = figures(report, args.examples, args.seed, time.perf_counter() - t0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(fig, indent=2) + "\n")
    args.out.with_suffix(".md").write_text(markdown(fig))
    print(markdown(fig))
    if fig["unique_failures"] or fig["errors"]:
        print(report["_log_tail"])
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
