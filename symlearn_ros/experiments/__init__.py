"""Reproducible experiments: the path-following tasks of the simulation study and Table I.

* :mod:`symlearn_ros.experiments.path_tasks`: tasks ``path_plane``,
  ``path_sphere``, ``path_cylinder`` and ``valve`` (reference paths, true
  surfaces, synthetic demonstrations, vectorized rewards).
* :mod:`symlearn_ros.experiments.table1`: the study of Section V-A
  (``symlearn experiment table1``).
"""
