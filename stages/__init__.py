"""cloudgrid's library: plain functions on NumPy arrays, Open3D clouds and the containers of
:mod:`stages.model`, grouped by family, usable in any point-cloud project without the framework.

- :mod:`stages.io`: file formats, read and write (ORB-SLAM dumps, trajectories, point clouds, RGB-D
  layouts, CARMEN logs, lidar scans, ROS bags, map_server maps, PNG);
- :mod:`stages.transform`: frames, floor alignment, similarity fits, depth → points / laser scans;
- :mod:`stages.filter`, :mod:`stages.classify`: voxel/crop/outliers, height band and slope classes;
- :mod:`stages.grid`: ray casting into counters and log-odds; :mod:`stages.post`: p_free, thresholds,
  smoothing, boundaries;
- :mod:`stages.eval`: alignment, map metrics, navigability; :mod:`stages.synthetic`: a generated
  building with its exact ground truth; :mod:`stages.online`: the incremental mapper.

It never imports the :mod:`pipeline` framework (a test checks it).
"""
