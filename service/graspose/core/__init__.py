"""The pure numeric core: nothing here imports or holds web, gRPC, Redis or wire-format code
(the JSON contract is :mod:`graspose.wire_json`, the stored forms are :mod:`memory_store`).

Layers, each importing only those above it (``tests/core/test_layers.py`` checks this):

* :mod:`graspose.core.errors`, :mod:`graspose.core.model`, :mod:`graspose.core.memo` -- the
  base: one root exception, the validated domain types (hands, objects, readings, options,
  candidates, answers) and the one memo of values derived from them;
* :mod:`graspose.core.kernels` -- the compiled kernels (C: placement, pair pruning,
  consistent triples, overlap, the early-touch sweep, the blocked test), beside the base:
  they import nothing of graspose;
* :mod:`graspose.core.geometry` -- planar geometry, forward kinematics, overlap and sweeps,
  and the frames of 3-D parts (a slice's planar pose to the part's 6-DoF pose);
* :mod:`graspose.core.simulation` -- the move-until-contact simulator and random scenarios;
* :mod:`graspose.core.solver` -- hypotheses, pose from three, search, verification, the
  memory hit's re-solve, covariance, ranking and advice;
* :mod:`graspose.core.memory` -- the precomputed object-space memory and interpolation;
* :mod:`graspose.core.solid` -- 3-D parts: meshes (trimesh), their stable faces and the
  slices at the grasp plane (shapely), which the solver takes as planar parts.

:mod:`graspose.core.calibration` (force-sensor frames, orientation from normals, the wrench
simulator) stands apart: it imports only the base.
"""
