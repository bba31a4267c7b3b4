"""The compiled kernels, ``_kernels.c`` (docs/kernels.md), loaded and checked once.

An editable install builds the extension beside its source, and does not rebuild it when the
source changes.  A build whose recorded SHA-256 is not the source's is refused here with the
command that rebuilds it, instead of running old code.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from types import ModuleType

import numpy as np
from numpy.typing import NDArray

__all__ = ["check_build", "contiguous", "kernels"]

_REBUILD = "run `bash scripts/setup.sh` (it needs gcc and the Python headers: gcc python3-dev)"

try:
    from graspose.core.kernels import _kernels as kernels
except ImportError as exc:  # never built: an install without a compiler
    raise ImportError(f"graspose's compiled kernel is not built: {_REBUILD}") from exc


def check_build(module: ModuleType) -> None:
    """Raise ImportError when ``module`` was built from another ``_kernels.c`` than the one
    beside it (a source checkout; an installed wheel carries the source it was built from)."""
    source = Path(__file__).with_name("_kernels.c")
    if source.is_file():
        digest = hashlib.sha256(source.read_bytes()).hexdigest()
        if digest != module.SOURCE_SHA256:
            raise ImportError(f"graspose's compiled kernel is older than _kernels.c: {_REBUILD}")


check_build(kernels)


def contiguous(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a`` as the kernels take it: a C-contiguous float64 array (no copy when it is one)."""
    return np.ascontiguousarray(a, dtype=np.float64)
