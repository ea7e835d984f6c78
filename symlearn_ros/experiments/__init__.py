"""Reproducible experiments: the tasks and the two studies of the paper (Tables I and II).

* :mod:`symlearn_ros.experiments.path_tasks`: tasks ``path_plane``,
  ``path_sphere``, ``path_cylinder`` and ``valve`` (reference paths, true
  surfaces, synthetic demonstrations, vectorized rewards).
* :mod:`symlearn_ros.experiments.towel_task`: the towel fold scored without
  ROS (IK, joint references, cloth, roof Kinect, reward eqs. 11-12).
* :mod:`symlearn_ros.experiments.table1`: the study of Section V-A
  (``symlearn experiment table1``).
* :mod:`symlearn_ros.experiments.table2`: the towel study of Section V-B
  (``symlearn experiment table2``).
* :mod:`symlearn_ros.experiments.study`: what both studies share (seeded
  streams, settings checks, worker pools, statistics, tables, plots and the
  command line).
"""
