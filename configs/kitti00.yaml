# ORB-SLAM2 monocular on KITTI odometry 00 (the seed dump), with the source report's tuned parameters
# as far as the foundation stages go: scale 10 cells/unit, extent x[-25, 29] z[-12, 48], local
# counters, visit threshold 5, p_free thresholds 0.55 / 0.50. Units are the SLAM map's (monocular,
# not metres). Input paths are relative to this file; override them with --set.
description: KITTI 00 ORB-SLAM2 sparse map → map_server PGM+YAML
output_dir: ../out/kitti00
stages:
  - stage: load.orbslam
    params:
      trajectory: ../../shared/data/orbslam2_seed/kitti00/kitti_00_key_frame_trajectory.txt
      map_points: ../../shared/data/orbslam2_seed/kitti00/kitti_00_map_pts_and_keyframes.txt
      up: "-y"
  - stage: transform.ground_frame          # ORB world: y down → map z up; map x = x, map y = world z
    params: {up: auto, scale: 1.0}
  - stage: grid.counters
    params:
      resolution: 0.1                      # scale_factor 10 cells per unit
      extent: fixed
      x_min: -25.0
      x_max: 29.0
      y_min: -12.0                         # the report's cloud_min_z
      y_max: 48.0
      local_counters: true
  - stage: post.probability
    params: {visit_thresh: 5}
  - stage: post.threshold
    params: {free_thresh: 0.55, occupied_thresh: 0.50}
  - stage: export.map_server
    params: {path: kitti00.yaml}
  - stage: export.png
    params: {path: kitti00.png}
  - stage: export.npz
    params: {path: kitti00.npz}
