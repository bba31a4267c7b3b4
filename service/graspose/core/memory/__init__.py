"""The object-space memories of Siegel 1991, chapter 4 (docs/memory.md).

Owns: the pose grid and its simulated entries (:mod:`.grid`), the precomputed tessellated
memory, its lookup and its build over a process pool (:mod:`.precomputed`; its stored form
is :mod:`memory_store.object_space_file`),
answers from it (:mod:`.answer`), and interpolation by a polynomial per contact
configuration (:mod:`.interpolation`).  May import: every other core layer but calibration.
The on-demand hand-space memory of the service lives in :mod:`graspose.app.memory` and
:mod:`memory_store`.
"""
