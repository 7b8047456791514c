# 7-Scenes "redkitchen": the map a feature-based visual SLAM system would make, scored against the dense
# Kinect-depth map of the same 200 frames and poses.
#
# sparse: ORB keypoints of the colour frames (OpenCV, 1000 per frame), lifted with the depth at the
#         keypoint and the frame's pose, chained across frames into tracks (one 3D point per track, seen
#         by every frame of the track) → height band → ray casting into visit/occupied counters, as
#         grid.counters does for an ORB-SLAM map (band free space with a 20 cm free margin around the
#         keypoints: free only where the map can back it). Colour is not registered to depth in 7-Scenes:
#         load.rgbd_keypoints rescales colour pixels by the intrinsics (colour fx = fy ≈ 525, depth 585)
#         and ignores the ~2.5 cm baseline between the cameras.
# dense:  every 2nd depth pixel → 3D points → the same band → log-odds (configs/7scenes_redkitchen.yaml).
#
# Both maps share one fixed extent and resolution, so eval.compare scores them cell by cell (sparse as
# the map, dense as the reference): completeness = share of the dense map's known cells the sparse map
# knows; accuracy = share of the cells both know where they agree; occupied precision / recall / F1 /
# IoU, and ADNN (metres). The band is the same for both: 0.10 … 1.20 m above the floor, which both
# loaders estimate from the dense depth (≈ 1.49 m below the cameras).
description: 7-Scenes redkitchen, sparse ORB-keypoint map vs dense Kinect-depth map → metrics JSON + overlay
output_dir: ../out/compare_7scenes
stages:
  # -- the sparse feature map
  - stage: load.rgbd_keypoints
    name: sparse.keypoints
    params:
      layout: 7scenes
      path: ../../shared/data/7scenes_redkitchen/frames
      intrinsics_file: ../../shared/data/7scenes_redkitchen/camera-intrinsics.txt   # depth: fx=fy=585
      gravity_file: ../../shared/data/7scenes_redkitchen/gravity-direction.txt
      color_fx: 525.0          # the colour camera (not registered to the depth camera)
      color_fy: 525.0
      color_cx: 320.0
      color_cy: 240.0
      depth_trunc: 4.0         # m, as the dense map
      nfeatures: 1000          # ORB keypoints per frame
      match_frames: 2          # each frame is matched with the next two (every 5th recorded frame)
      merge_distance: 0.05     # m: a match whose lifted points are farther apart is rejected
      min_observations: 2      # points seen by a single frame are dropped
      min_obstacle_height: 0.10         # m above the floor: lower points are floor (free evidence)
      max_obstacle_height: 1.20         # m above the floor: higher points are ignored
      height_reference: floor
  - stage: grid.counters
    name: sparse.counters
    inputs: {cloud: sparse.keypoints}
    params:
      resolution: 0.05
      extent: fixed            # the box of configs/7scenes_redkitchen.yaml
      x_min: -4.0
      x_max: 5.0
      y_min: -1.0
      y_max: 5.0
      local_counters: true
      # free space a robot can trust (docs/free-space.md#7-scenes-redkitchen-sparse-vs-dense): a ray clears
      # only inside the band; a floor point's own cell is not cleared (it may be a counter's foot); and no
      # cell within 20 cm of a keypoint's cell is free: the keypoints sample the island's top and the
      # counters' fronts cells apart, and the cells between them are not seen free, only passed over
      free_space: band
      min_obstacle_height: 0.10
      max_obstacle_height: 1.20
      ground_end: ray
      free_margin: 0.20        # m
  - stage: post.probability
    name: sparse.probability
    params: {visit_thresh: 0}
  - stage: post.threshold
    name: sparse.map
    # p_free = 1 - occupied/visit: occupied once a keypoint fell in the cell (1-3 keypoints per obstacle cell
    # would be outvoted by the rays passing it), free only where rays passed and no keypoint ever did
    params: {free_thresh: 1.0, occupied_thresh: 0.99}
  # -- the dense depth map (configs/7scenes_redkitchen.yaml)
  - stage: load.rgbd
    name: dense.depth
    params:
      layout: 7scenes
      path: ../../shared/data/7scenes_redkitchen/frames
      intrinsics_file: ../../shared/data/7scenes_redkitchen/camera-intrinsics.txt
      gravity_file: ../../shared/data/7scenes_redkitchen/gravity-direction.txt
      depth_scale: 1000.0
      depth_trunc: 4.0
      pixel_stride: 2
      voxel_size: 0.02
      min_obstacle_height: 0.10
      max_obstacle_height: 1.20
      height_reference: floor
  - stage: grid.logodds
    name: dense.logodds
    inputs: {cloud: dense.depth}
    params:
      resolution: 0.05
      extent: fixed
      x_min: -4.0
      x_max: 5.0
      y_min: -1.0
      y_max: 5.0
      z_max: 4.0
      alpha: 0.1
      l_occ: 0.85
      l_free: -0.4
  - stage: post.threshold
    name: dense.map
    params: {free_thresh: 0.75, occupied_thresh: 0.25}
  # -- the comparison and the maps
  - stage: eval.compare
    name: score.sparse_vs_dense
    inputs: {ternary: sparse.map, reference: dense.map}
    params:
      align: none              # one frame by construction: the same poses
      metrics: sparse_vs_dense.json
      overlay: sparse_vs_dense.png
  - stage: export.map_server
    name: sparse.export
    inputs: {ternary: sparse.map}
    params: {path: sparse_map.yaml}
  - stage: export.png
    name: sparse.png
    inputs: {ternary: sparse.map}
    params: {path: sparse_map.png}
  - stage: export.map_server
    name: dense.export
    inputs: {ternary: dense.map}
    params: {path: dense_map.yaml}
  - stage: export.png
    name: dense.png
    inputs: {ternary: dense.map}
    params: {path: dense_map.png}
