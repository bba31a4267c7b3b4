"""Constraint-based pose determination (docs/solver.md).

Owns: contact hypotheses and the interpretation tree's pruning (:mod:`.hypotheses`), the
pose from three contacts (:mod:`.pose3`), the search and the memory hit's exact re-solve
(:mod:`.search`), verification (:mod:`.verify`), pose covariance (:mod:`.covariance`),
candidate probabilities and families (:mod:`.likelihood`) and advice (:mod:`.disambiguation`).
May import: the base, :mod:`graspose.core.geometry` and :mod:`graspose.core.simulation`.
"""
