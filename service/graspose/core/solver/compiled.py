"""The compiled placement kernel, ``_kernels.c`` (docs/kernels.md), loaded and checked once.

An editable install builds the extension beside its source, and does not rebuild it when the
source changes.  A build whose recorded SHA-256 is not the source's is refused here with the
command that rebuilds it, instead of running old code.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from types import ModuleType

_REBUILD = "run `bash scripts/setup.sh` (it needs gcc and the Python headers: gcc python3-dev)"


def _load() -> ModuleType:
    try:
        from graspose.core.solver import _kernels
    except ImportError as exc:  # never built: an install without a compiler
        raise ImportError(f"graspose's compiled kernel is not built: {_REBUILD}") from exc
    source = Path(__file__).with_name("_kernels.c")
    if source.is_file():  # a source checkout (an installed wheel carries no source)
        digest = hashlib.sha256(source.read_bytes()).hexdigest()
        if digest != _kernels.SOURCE_SHA256:
            raise ImportError(f"graspose's compiled kernel is older than _kernels.c: {_REBUILD}")
    return _kernels


kernels = _load()
