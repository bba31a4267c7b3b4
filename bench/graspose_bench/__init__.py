"""The benchmarks behind ``graspose bench`` and ``graspose experiments``, apart from the service.

Its own distribution, ``graspose-bench`` (``bench/pyproject.toml``; ``pip install -e bench``,
which brings ``httpx`` for the HTTP benchmarks); the service imports nothing from here.

* :mod:`.solver` -- the paper's tables 3.1-3.8, timing and recall, and the naive baseline;
* :mod:`.service` -- a live ``graspose serve`` (embedded store and redis-server) under hits,
  misses and a realistic re-grasp stream;
* :mod:`.memory_experiments` -- the chapter-4 memory experiments (figs 4.8-4.10, 4.21-4.23,
  table 4.1).

The scripts in ``bench/`` (one per figure set) import these and :mod:`report`.
"""
