"""The first hour (issue 15, item 1): one port everywhere, loopback by default, a warning
for an open binding without API keys, and client transport errors that name the URL."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from graspose_client import GrasposeClientError, RestClient

from graspose.app.settings import Settings
from graspose.serve_cli import open_binding_warning
from support.ports import free_port

ROOT = Path(__file__).resolve().parents[2]
DOCUMENTED = [
    ROOT / "README.md",
    ROOT / "docs" / "client.md",
    ROOT / "docs" / "service.md",
    ROOT / "clients" / "python" / "examples" / "cell_controller.py",
]


def test_one_rest_port_everywhere() -> None:
    settings = Settings()
    assert (settings.host, settings.port) == ("127.0.0.1", 8080)
    for path in DOCUMENTED:
        urls = re.findall(r"(?:localhost|127\.0\.0\.1|0\.0\.0\.0):(\d+)", path.read_text())
        rest = {int(p) for p in urls} - {50051, 0}  # gRPC's port, and "any free port"
        assert rest <= {settings.port}, (path.name, rest)
    run = (ROOT / "scripts" / "run.sh").read_text()
    assert "--host" not in run.split("exec", 1)[1] and "--port" not in run.split("exec", 1)[1]


@pytest.mark.parametrize(
    ("host", "keys", "warns"),
    [("127.0.0.1", False, False), ("0.0.0.0", False, True), ("0.0.0.0", True, False),
     ("::", False, True), ("localhost", False, False)],
)  # fmt: skip
def test_an_open_binding_without_api_keys_warns(host: str, keys: bool, warns: bool) -> None:
    warning = open_binding_warning(host, keys)
    assert (warning is not None) is warns
    if warning:
        assert host in warning and "GRASPOSE_API_KEYS" in warning


def test_a_transport_error_names_the_url() -> None:
    url = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    with RestClient(url, deadline_s=2.0) as client, pytest.raises(GrasposeClientError) as info:
        client.poses({})
    assert f"POST {url}/v1/poses" in str(info.value) and info.value.code == "UNAVAILABLE"


def test_the_product_docs_stand_alone() -> None:
    # the technical brief (DESIGN.md) is not in the repo: docs and docstrings cite the
    # project's own pages instead (the tests may name it as the reference simulator's source)
    places = [ROOT / "README.md", ROOT / "openapi.yaml", *sorted((ROOT / "docs").glob("*.md"))]
    for folder in ("service", "clients", "proto", "memory_store", "bench/graspose_bench"):
        places += [p for p in (ROOT / folder).rglob("*") if p.suffix in (".py", ".proto", ".md")]
    citing = [str(p.relative_to(ROOT)) for p in places if "DESIGN" in p.read_text()]
    assert not citing, citing


DISTRIBUTIONS = {  # pyproject folder -> (import root, its packages)
    ".": ("service", {"graspose"}),
    "memory_store": (".", {"memory_store"}),
    "bench": (".", {"graspose_bench"}),
    "clients/python": (".", {"graspose_client"}),
}


@pytest.mark.parametrize("folder", sorted(DISTRIBUTIONS))
def test_each_distribution_has_one_import_root(folder: str) -> None:
    """Issue 15, item 7: setuptools warns on an editable install ("Please be careful with
    folders in your working directory with the same name as your package") unless a
    distribution's packages all sit in one folder mapped as ``package-dir = {"" = ...}``.
    Each of the repository's four distributions is laid out that way, and a package imported
    from the repository's root is the installed one, not a folder of the same name there."""
    import importlib
    import tomllib

    root, packages = DISTRIBUTIONS[folder]
    config = tomllib.loads((ROOT / folder / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"] == {"": root}
    assert config["packages"]["find"]["where"] == [root]
    for name in packages:
        assert config["packages"]["find"]["include"] == [f"{name}*"]
        where = Path(importlib.import_module(name).__file__ or "").parent
        assert where == (ROOT / folder / root / name).resolve(), where


def test_every_cli_option_says_what_it_does() -> None:
    """Issue 15, item 4: every option of every ``graspose`` command has a help text."""
    import argparse

    from graspose.cli import build_parser

    silent: list[str] = []

    def walk(parser: argparse.ArgumentParser, path: str) -> None:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(sub, f"{path} {name}")
            elif action.help is None and action.dest != "help":
                silent.append(f"{path} {'/'.join(action.option_strings) or action.dest}")

    walk(build_parser(), "graspose")
    assert not silent, silent
