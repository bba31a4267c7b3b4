"""Physics-engine grasp simulation (MuJoCo), for hands that close every joint at once.

Our own simulator (:mod:`graspose.core.simulation.grasp`) implements the paper's move-until-contact
strategy: the object stays put and each joint stops at the first touch.  Hands that close all
joints at once under a torque limit (``closing: "simultaneous"``, docs/conventions.md) push the part
around while they close; friction decides where it ends.  That cannot be checked by the
kinematic simulator, so this package closes the hand in MuJoCo and reports the final joint
angles, torque flags, the part's final pose and the contacts the engine found.

MuJoCo is an optional extra: ``pip install 'graspose[physics]'``.  Nothing here imports it
until a simulation runs, so graspose works without it.

Modules
-------
mujoco_grasp
    :func:`~graspose.physics.mujoco_grasp.simulate_physics_grasp` and its result type.
scenarios
    :func:`~graspose.physics.scenarios.random_physics_grasps`, random hands, parts and starts.
"""

from __future__ import annotations

from graspose.physics.mujoco_grasp import (
    PhysicsContact,
    PhysicsGrasp,
    PhysicsSettings,
    mujoco_available,
    simulate_physics_grasp,
)

__all__ = [
    "PhysicsContact",
    "PhysicsGrasp",
    "PhysicsSettings",
    "mujoco_available",
    "simulate_physics_grasp",
]
