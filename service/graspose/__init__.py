"""graspose: pose determination of a grasped object from hand shape (after Siegel 1991)."""

from graspose.core.errors import GrasposeError, InvalidInputError

__version__ = "0.1.0"
#: Part of every memory key: a new version is a new memory.  2: the joint-noise floor, the
#: closing strategies, fingertip features in faces "inner", the pivot and corner-on-vertex rules.
#: 4: placements are kept one per tolerance cell after verification, in a canonical order.
SOLVER_VERSION = "4"

__all__ = ["SOLVER_VERSION", "GrasposeError", "InvalidInputError", "__version__"]
