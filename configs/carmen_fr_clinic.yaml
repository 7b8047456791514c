# The Freiburg clinic CARMEN log: ROBOTLASER1 records (each with its own start angle, field of view,
# angular resolution and maximum range, and the laser's pose), bzip2-compressed, RAW odometry poses
# → log-odds occupancy (inverse range sensor model) → map_server PGM+YAML.
# The SICK laser is interlaced: four records of 1° beams offset by 0.25°, read as one 0.25° fan in
# which each record fills every fourth beam (load.carmen reports interlace=4).
# The poses are odometry, not SLAM-corrected: the map shows the drift (doubled corridors) that a
# SLAM back end would correct. Settings as configs/carmen_intel.yaml, at 10 cm cells.
description: Freiburg clinic CARMEN ROBOTLASER1 log (raw odometry) → log-odds grid → map_server PGM+YAML
output_dir: ../out/carmen_fr_clinic
stages:
  - stage: load.carmen
    params:
      path: ../../shared/data/carmen_raw/fr-clinic_robotlaser.clf.bz2
      laser: ROBOTLASER1       # max range: each record's maximum_range (81.9 m; readings of 81.91 are no returns)
  - stage: grid.logodds
    params:
      resolution: 0.1          # m per cell (a 450 m × 240 m extent: the building plus the odometry drift)
      z_max: 30.0              # m: longer readings are not trusted as returns
      clear_range: 10.0        # m: how far a no-return (or a reading beyond z_max) clears
      alpha: 0.15              # m: obstacle thickness, 1.5 cells (the source report's)
      l_occ: 1.0
      l_free: -0.4
      l0: 0.0
      l_min: -2.0
      l_max: 3.5
  - stage: post.threshold
    params: {free_thresh: 0.75, occupied_thresh: 0.25}   # on p_free = 1 - p_occ
  - stage: export.map_server
    params: {path: map.yaml}
  - stage: export.png
    params: {path: map.png}
  - stage: export.npz
    params: {path: map.npz}
