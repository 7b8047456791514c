# ORB-SLAM2 monocular on KITTI odometry 00 (the seed dump), with the source report's tuned KITTI 00
# parameter set: scale 10 cells/unit, extent x[-25, 29] z[-12, 48], p_free thresholds 0.55 / 0.50,
# local counters, visit threshold 5, Gaussian counters, height thresholding, normal threshold 75°,
# Canny 350 but switched off ("no canny"). Units are the SLAM map's (monocular, not metres: the camera
# rides about 0.09 units above the road, so one unit is roughly 18 m). Input paths are relative to this
# file; override them with --set (e.g. --set post.boundary.enabled=true).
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
  - stage: classify.height                 # the source's test: height in the observing camera's frame
    params:
      height_reference: sensor
      min_obstacle_height: -0.06           # road points sit ~0.09 below the camera: lower = ground
      max_obstacle_height: 0.5             # far above the camera (tree tops, facades): ignored
  - stage: classify.slope                  # horizontal surfaces (normal within 15° of up) are ground
    params: {normal_thresh_deg: 75.0, search: hybrid, radius: 0.1, max_nn: 20, scope: map}
  - stage: grid.counters
    params:
      resolution: 0.1                      # scale_factor 10 cells per unit
      extent: fixed
      x_min: -25.0
      x_max: 29.0
      y_min: -12.0                         # the report's cloud_min_z
      y_max: 48.0
      local_counters: true
  - stage: post.smooth                     # Gaussian counters, a true 2D kernel of 3 cells
    params: {kernel_size: 3, sigma: 0.0}
  - stage: post.probability
    params: {visit_thresh: 5}
  - stage: post.threshold
    params: {free_thresh: 0.55, occupied_thresh: 0.50}
  - stage: post.boundary                   # the report's KITTI run used no Canny
    enabled: false
    inputs: {counters: grid.counters}      # method evidence reads the raw (unsmoothed) hits
    params: {method: canny, low: 350.0, radius: 2, min_hits: 2}
  - stage: export.map_server
    params: {path: kitti00.yaml}
  - stage: export.png
    params: {path: kitti00.png}
  - stage: export.npz
    params: {path: kitti00.npz}
