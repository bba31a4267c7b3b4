"""Planar geometry and the hand's bodies (docs/conventions.md).

Owns: point / segment / polygon helpers and poses (:mod:`.planar`), forward kinematics and
the hand's rectangular bodies, faces and points (:mod:`.kinematics`), overlap of the part
with the bodies (:mod:`.overlap`) and exact first-touch angles of rotating bodies
(:mod:`.sweep`).  May import: the base (:mod:`graspose.core.model`,
:mod:`graspose.core.errors`).
"""
