# 7-Scenes "redkitchen", the Kinect system's way: depth image → laser scan (depthimage_to_laserscan:
# the rows around the optical centre, the nearest range per column) → log-odds grid with the inverse
# range sensor model. The scan keeps the camera's tilt; the grid projects its beams on the floor plane
# (up = -gravity). Columns whose depth lies only beyond range_max are no returns: they clear free space.
description: 7-Scenes redkitchen depth → laser scan → log-odds → map_server PGM+YAML
output_dir: ../out/7scenes_scan
stages:
  - stage: load.rgbd
    params:
      layout: 7scenes
      path: ../../shared/data/7scenes_redkitchen/frames
      intrinsics_file: ../../shared/data/7scenes_redkitchen/camera-intrinsics.txt
      gravity_file: ../../shared/data/7scenes_redkitchen/gravity-direction.txt
      depth_scale: 1000.0
      output: depth            # keep the depth images for the scan, make no 3D points
  - stage: transform.depth_to_scan
    params:
      method: rows
      scan_height: 10          # rows cy-5 … cy+4
      range_min: 0.45          # m (depthimage_to_laserscan's default; the Kinect system used 0.4)
      range_max: 4.0           # m (the Kinect system used 6; Kinect v1 depth is poor beyond 4 m)
  - stage: grid.logodds
    params:
      resolution: 0.05
      extent: fixed            # the same box for both 7-Scenes configs, so that their maps line up
      x_min: -4.0
      x_max: 5.0
      y_min: -1.0
      y_max: 5.0
      z_max: 4.0
      alpha: 0.1
      l_occ: 1.0               # the source system's +1 / -1
      l_free: -1.0
  - stage: post.threshold
    params: {free_thresh: 0.75, occupied_thresh: 0.25}
  - stage: export.map_server
    params: {path: map.yaml}
  - stage: export.png
    params: {path: map.png}
  - stage: export.npz
    params: {path: map.npz}
