"""graspose: pose determination of a grasped object from hand shape (after Siegel 1991)."""

from graspose.core.errors import GrasposeError, InvalidInputError

__version__ = "0.1.0"
SOLVER_VERSION = "1"

__all__ = ["SOLVER_VERSION", "GrasposeError", "InvalidInputError", "__version__"]
