"""Service benchmark: ``python bench/service.py [--quick] [--no-redis]``.

See :mod:`graspose.app.bench_service` (also ``graspose bench service``).
"""

import sys

from graspose.app.bench_service import main

if __name__ == "__main__":
    sys.exit(main())
