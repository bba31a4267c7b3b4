"""Sensor-based refinement (docs/calibration.md), apart from the pose solver.

Owns: fingertip force-sensor frame self-calibration from the force-sum-equals-weight
invariant, batch and streaming, over validated arrays (:mod:`.fit`; the request bodies are
:mod:`graspose.wire_json.calibration`), orientation from contact normals
(:mod:`.orientation`) and simulated wrench readings (:mod:`.wrench_sim`).  May import: the
base only.
"""
