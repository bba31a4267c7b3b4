"""Grasps made by the solver's own kinematics.

Owns: the move-until-contact simulator (:mod:`.grasp`, both closing orders' readings and
contacts) and the seeded random hands, parts and grasps of tests and benchmarks
(:mod:`.scenarios`).  May import: the base and :mod:`graspose.core.geometry`.  The physics
engine's simulator is :mod:`graspose.physics` (an optional dependency), not part of the core.
"""
