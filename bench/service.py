"""Service benchmark: ``python bench/service.py [--quick] [--no-redis]``.

See :mod:`graspose_bench.service` (also ``graspose bench service``).
"""

import sys

from graspose_bench.service import main

if __name__ == "__main__":
    sys.exit(main())
