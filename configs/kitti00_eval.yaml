# ORB-SLAM2 monocular on KITTI odometry 00 (the seed dump), put into metres by the ground truth: a
# similarity transform (Umeyama, with scale) from the keyframe centres to the KITTI poses matched by
# timestamp maps the whole cloud into KITTI's camera-0 world (x right, y down, z forward, metres). That
# world's up is -y, as in the SLAM world, so transform.ground_frame follows the alignment (the order
# matters: the ground truth is given in the camera frame, not in the ground frame). The map is then
# metric and sits in the frame of the ground-truth trajectory, and eval.navigability plans a 0.3 m robot
# along the driven path. The source's KITTI 00 parameters are kept, their heights and radii in metres
# (one SLAM unit is ~16 m here): the camera rides 1.65 m above the road.
description: KITTI 00 ORB-SLAM2 map aligned to the KITTI ground truth (metres) → map_server + navigability
output_dir: ../out/kitti00_eval
stages:
  - stage: load.orbslam
    params:
      trajectory: ../../shared/data/orbslam2_seed/kitti00/kitti_00_key_frame_trajectory.txt
      map_points: ../../shared/data/orbslam2_seed/kitti00/kitti_00_map_pts_and_keyframes.txt
      up: "-y"
  - stage: transform.align_trajectory       # SLAM units → metres, SLAM world → KITTI camera-0 world
    params:
      trajectory: ../../shared/data/trajectories/kitti_gt_poses/00.txt
      times: ../../shared/data/trajectories/kitti_gt_poses/00_times.txt
      tolerance: 0.01                       # KITTI frames are 0.1 s apart
      estimate_scale: true                  # monocular: the scale is unknown
      up: "-y"                              # KITTI camera-0 world: y down
  - stage: transform.ground_frame           # y down → z up; map x = KITTI x, map y = KITTI z
    params: {up: auto, scale: 1.0}
  - stage: classify.height                  # heights relative to the observing cameras, metres
    params:
      height_reference: sensor
      min_obstacle_height: -1.0             # the road is ~1.65 m below the camera: lower = ground
      max_obstacle_height: 8.0              # tree tops and facades far above the car: ignored
  - stage: classify.slope
    params: {normal_thresh_deg: 75.0, search: hybrid, radius: 1.6, max_nn: 20, scope: map}
  - stage: grid.counters
    params:
      resolution: 0.5                       # metres per cell
      extent: fixed                         # KITTI 00 spans x [-271, 292], z [-18, 479] m
      x_min: -300.0
      x_max: 320.0
      y_min: -40.0
      y_max: 510.0
      local_counters: true
  - stage: post.smooth
    params: {kernel_size: 3, sigma: 0.0}
  - stage: post.probability
    params: {visit_thresh: 5}
  - stage: post.threshold
    params: {free_thresh: 0.55, occupied_thresh: 0.50}
  - stage: export.map_server
    params: {path: kitti00_eval.yaml}
  - stage: export.png
    params: {path: kitti00_eval.png}
  - stage: export.npz
    params: {path: kitti00_eval.npz}
  - stage: eval.navigability
    params:
      robot_radius: 0.3                     # metres
      spacing: 5.0                          # a waypoint every 5 m of the trajectory
      unknown_is_obstacle: true
      image: kitti00_eval_navigability.png
      metrics: kitti00_eval_navigability.json
