# 7-Scenes "redkitchen" (Kinect v1, 200 depth frames with KinectFusion poses): dense depth → 3D points
# → height band → ray casting into a log-odds grid. The world is the first camera frame (y down);
# gravity-direction.txt gives "down", so up = -gravity and the floor plane is the map plane. Heights of
# the band are above the floor, which load.rgbd finds as the lowest dense height level (≈ 1.5 m below
# the cameras here): below 0.10 m → floor (free evidence), 0.10 … 1.20 m → obstacle (counters, walls,
# furniture), above → ignored (wall cabinets above a robot).
description: 7-Scenes redkitchen depth → 3D points → height band → log-odds → map_server PGM+YAML
output_dir: ../out/7scenes_redkitchen
stages:
  - stage: load.rgbd
    params:
      layout: 7scenes
      path: ../../shared/data/7scenes_redkitchen/frames
      intrinsics_file: ../../shared/data/7scenes_redkitchen/camera-intrinsics.txt   # fx=fy=585, cx=320, cy=240
      gravity_file: ../../shared/data/7scenes_redkitchen/gravity-direction.txt
      depth_scale: 1000.0      # millimetres
      depth_trunc: 4.0         # m: Kinect v1 depth gets noisy beyond
      stride: 1                # every frame of the 200 shipped (every 5th of the recording)
      pixel_stride: 2          # every 2nd pixel along both axes
      voxel_size: 0.02         # m, per frame
      min_obstacle_height: 0.10         # m above the floor: lower points are floor (free evidence)
      max_obstacle_height: 1.20         # m above the floor: higher points are ignored
      height_reference: floor
  - stage: grid.logodds
    params:
      resolution: 0.05
      extent: fixed            # the same box for both 7-Scenes configs, so that their maps line up
      x_min: -4.0
      x_max: 5.0
      y_min: -1.0
      y_max: 5.0
      z_max: 4.0               # m, = depth_trunc
      alpha: 0.1
      l_occ: 0.85              # a return (octomap's hit 0.7)
      l_free: -0.4             # a pass (octomap's miss 0.4)
  - stage: post.threshold
    params: {free_thresh: 0.75, occupied_thresh: 0.25}   # p_occ < 0.25 free, p_occ > 0.75 occupied
  - stage: export.map_server
    params: {path: map.yaml}
  - stage: export.png
    params: {path: map.png}
  - stage: export.npz
    params: {path: map.npz}
