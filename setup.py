"""The one compiled part of graspose: its kernels, graspose.core.kernels (docs/kernels.md).

Everything else about the package is in pyproject.toml.  Building it needs a C compiler and
the Python headers (Debian: ``gcc python3-dev``); ``scripts/setup.sh`` installs them when
they are missing and it runs as root.  The module records the SHA-256 of the source it was
built from, so that an editable install whose ``.c`` changed since is found at import.
"""

import hashlib
from pathlib import Path

from setuptools import Extension, setup

SOURCE = "service/graspose/core/kernels/_kernels.c"
SOURCE_SHA256 = hashlib.sha256((Path(__file__).parent / SOURCE).read_bytes()).hexdigest()

setup(
    ext_modules=[
        Extension(
            "graspose.core.kernels._kernels",
            sources=[SOURCE],
            define_macros=[("KERNEL_SOURCE_SHA256", f'"{SOURCE_SHA256}"')],
            # -fcx-limited-range: complex products and quotients without the C99 inf/nan
            # fix-ups (the roots are finite; a quarter off the kernel, docs/kernels.md)
            extra_compile_args=[
                "-O2",
                "-fcx-limited-range",
                "-Wall",
                "-Wextra",
                "-Wno-unused-parameter",
            ],
            libraries=["m"],
        )
    ]
)
