"""The core's layers import only the layers above them (``graspose/core/__init__.py``).

Every ``import`` and ``from ... import`` of every module under ``graspose/core`` is read with
:mod:`ast` (function-local imports included), so a shortcut taken inside a function to dodge
an import cycle fails here too.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[2] / "service" / "graspose" / "core"

#: What each part of the core may import, besides the standard library, numpy and scipy.
ALLOWED: dict[str, set[str]] = {
    "errors": set(),
    "memo": set(),
    "model": {"errors"},
    # the compiled kernels (C, _kernels.c) and their loader: below every numeric layer
    "kernels": {"kernels"},
    "geometry": {"errors", "memo", "model", "kernels", "geometry"},
    "simulation": {"errors", "memo", "model", "kernels", "geometry", "simulation"},
    "solver": {"errors", "memo", "model", "kernels", "geometry", "simulation", "solver"},
    "memory": {
        "errors",
        "memo",
        "model",
        "kernels",
        "geometry",
        "simulation",
        "solver",
        "memory",
    },
    "calibration": {"errors", "model", "calibration"},
    # 3-D parts: meshes, stable faces and slices, for the solver's planar problems
    "solid": {"errors", "memo", "model", "geometry", "solid"},
}
THIRD_PARTY = {"numpy", "scipy"}
#: Libraries of the field a part of the core may use besides numpy and scipy.
THIRD_PARTY_OF: dict[str, set[str]] = {"solid": {"trimesh", "shapely"}}


def _part(path: Path) -> str:
    rel = path.relative_to(CORE)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append(node.module)
        elif isinstance(node, ast.ImportFrom):
            raise AssertionError(f"{path}: use absolute imports (graspose.core...)")
    return out


MODULES = sorted(p for p in CORE.rglob("*.py") if p.name != "__init__.py")


def test_every_core_module_belongs_to_a_layer() -> None:
    assert {_part(p) for p in MODULES} <= set(ALLOWED)
    assert len(MODULES) >= 20


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(CORE)))
def test_core_module_imports_only_layers_above_it(path: Path) -> None:
    part = _part(path)
    for name in _imports(path):
        top = name.split(".")[0]
        if top == "graspose":
            assert name.startswith("graspose.core."), f"{path.name} imports {name}"
            target = name.split(".")[2]
            assert target in ALLOWED[part], f"{part}/{path.name} may not import {name}"
        else:  # no web, gRPC or Redis client, no wire-format code
            allowed = THIRD_PARTY | THIRD_PARTY_OF.get(part, set())
            assert top in allowed or top in sys.stdlib_module_names, f"{path.name}: {name}"


#: Names that mark conversion to or from a wire format (JSON, protobuf, the stored form).
WIRE_NAMES = ("to_dict", "from_dict", "to_json", "from_json")


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(CORE)))
def test_core_module_keeps_no_wire_code(path: Path) -> None:
    # graspose.wire_json, graspose.grpc.convert and memory_store's codecs convert; the core
    # takes and returns domain types only (issue 12: one conversion module per wire format).
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
            assert not {"json", "pickle"} & {n.split(".")[0] for n in names}, path.name
        if isinstance(node, ast.FunctionDef):
            assert not node.name.endswith(WIRE_NAMES), f"{path.name}: def {node.name}"


def test_serving_needs_neither_the_benchmarks_nor_httpx() -> None:
    # httpx comes with the benchmarks (bench/, graspose-bench): the app, the gRPC server and
    # the CLI must import and build without it (and without graspose_bench), as in the
    # Docker image.
    code = (
        "import sys\n"
        "sys.modules['httpx'] = None\n"
        "sys.modules['graspose_bench'] = None\n"
        "from graspose.app.settings import Settings\n"
        "from graspose.rest import create_app\n"
        "import graspose.grpc.server, graspose.cli\n"
        "create_app(Settings())\n"
        "code = graspose.cli.main(['bench', 'solver', '--quick'])\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, done.stderr
    assert "pip install -e bench" in done.stderr, done.stderr
