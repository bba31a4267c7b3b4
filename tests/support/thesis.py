"""Where the thesis text is: next to the checkout (``../shared/seed/``), or where
``GRASPOSE_THESIS_TEXT`` says.  Tests that check quoted numbers against it skip without it."""

from __future__ import annotations

import os
from pathlib import Path

THESIS = Path(
    os.environ.get(
        "GRASPOSE_THESIS_TEXT",
        Path(__file__).resolve().parents[3]
        / "shared"
        / "seed"
        / "siegel-1991-pose-determination-of-a-grasped-object.txt",
    )
)
