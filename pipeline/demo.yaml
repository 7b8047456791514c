# The embedded default (`cloudgrid demo`): a generated building, mapped two ways and scored against its
# exact ground truth. No data, no download; paths are relative to the working directory.
#
# scene:   load.synthetic: four rooms joined by doorways, furniture of several heights (a table a robot
#          fits under, shelves it does not), a camera loop through the doorways. It renders Kinect-like
#          depth frames, casts laser scans, samples ORB-like feature points on the edges and corners, and
#          rasterises the exact occupancy for the robot's height band (0.10 … 0.60 m), known where the
#          depth camera saw (the "observed area").
# sparse:  the feature points, as a visual SLAM map would hold them → height band → ray casting into
#          visit/occupied counters (band free space, no free cell within 20 cm of a keypoint) → p_free →
#          free/occupied/unknown (occupied where a keypoint fell, free where rays passed and none did).
# depth:   the depth frames → 3D points (a 4 x 4 block's median depth each) → log-odds with the inverse
#          range sensor model in 5 cm slabs of the same band (column free space, OctoMap's projection; free
#          only where the floor was seen) → free/occupied/unknown.
# scores:  each map against the truth twice: the solid truth (every cell a solid in the band covers) and
#          the observable truth (only the obstacle cells beside free floor: the surfaces a sensor can see,
#          the inside of walls and cabinets unknown); and the sparse map against the depth map
#          (eval.compare: JSON + overlay PNG); each map as map_server PGM + YAML and a PNG preview.
description: synthetic building → sparse feature map and Kinect-depth map, scored against the exact ground truth
output_dir: cloudgrid-demo
stages:
  - stage: load.synthetic
    name: scene
    params:
      seed: 0
      rooms_x: 2
      rooms_y: 2
      frames: 90                 # depth frames and laser scans along the loop
      keyframes: 45              # keyframes of the sparse map
      min_obstacle_height: 0.10  # the robot's band, m above the floor: the table top (0.71-0.75 m) is above
      max_obstacle_height: 0.60  #   it, so the floor under the table is free; shelves have a plinth: occupied
      reference_area: observed   # the truth is known where the depth camera saw the floor or an obstacle
  # -- the sparse feature map (ORB-SLAM grid mapping)
  - stage: classify.height
    name: sparse.band
    inputs: {cloud: scene}
    params: {height_reference: floor, min_obstacle_height: 0.10, max_obstacle_height: 0.60}
  - stage: grid.counters
    name: sparse.counters
    params:
      resolution: 0.05
      extent: auto
      padding: 0.5
      local_counters: true
      free_space: band           # a ray clears a cell only where it passes through the band there
      min_obstacle_height: 0.10
      max_obstacle_height: 0.60
      ground_end: ray            # a floor point at a wall's foot (in the wall's cell) does not clear the wall
      free_margin: 0.20          # m: no free cell within 20 cm of a keypoint's cell (unknown: the keypoints
                                 #   sample an obstacle's outline cells apart)
  - stage: post.probability
    name: sparse.probability
    params: {visit_thresh: 0}
  - stage: post.threshold
    name: sparse.map
    params: {free_thresh: 1.0, occupied_thresh: 0.99}  # occupied once a keypoint fell in the cell; free if none
  # -- the Kinect-depth map (the depth frames as 3D points, column free space)
  - stage: transform.depth_to_cloud
    name: depth.points
    inputs: {depth: scene}
    params:
      pixel_stride: 4            # one point per 4 x 4 pixel block, at the block's median depth: less axial noise
      pixel_reduce: median
      depth_trunc: 6.0           # m: the Kinect's range
      min_obstacle_height: 0.10  # the same band, heights above the floor (z = 0 in the scene)
      max_obstacle_height: 0.60
      height_reference: map
  - stage: grid.logodds
    name: depth.logodds
    inputs: {cloud: depth.points}
    params:
      source: cloud              # the points (the scene also makes laser scans)
      resolution: 0.05
      extent: auto
      padding: 0.5
      z_max: 6.0
      alpha: 0.05
      l_occ: 0.85                # OctoMap's hit (p 0.7)
      l_free: -0.2               # a miss weaker than OctoMap's (p 0.45, not 0.4): a thin leg stays an obstacle
      free_space: column         # the band in slabs; a cell as occupied as its most occupied slab
      band_slabs: 10             # 5 cm slabs
      column_free: bottom        # free only where a ray reached the band's bottom (a seat's top is not floor)
      min_obstacle_height: 0.10
      max_obstacle_height: 0.60
      height_reference: map
  - stage: post.threshold
    name: depth.map
    params: {free_thresh: 0.5, occupied_thresh: 0.49}  # OctoMap's cut: occupied when p_occ > 0.5, else free
  # -- scores
  - stage: eval.compare
    name: score.sparse_vs_truth
    inputs: {ternary: sparse.map, reference: scene}
    params: {metrics: sparse_vs_truth.json, overlay: sparse_vs_truth.png}
  - stage: eval.compare
    name: score.depth_vs_truth
    inputs: {ternary: depth.map, reference: scene}
    params: {metrics: depth_vs_truth.json, overlay: depth_vs_truth.png}
  - stage: eval.compare
    name: score.sparse_vs_observable
    inputs: {ternary: sparse.map, reference: scene}
    params: {reference_obstacles: surfaces, metrics: sparse_vs_observable.json, overlay: sparse_vs_observable.png}
  - stage: eval.compare
    name: score.depth_vs_observable
    inputs: {ternary: depth.map, reference: scene}
    params: {reference_obstacles: surfaces, metrics: depth_vs_observable.json, overlay: depth_vs_observable.png}
  - stage: eval.compare
    name: score.sparse_vs_depth
    inputs: {ternary: sparse.map, reference: depth.map}
    params: {metrics: sparse_vs_depth.json, overlay: sparse_vs_depth.png}
  # -- the maps
  - stage: export.map_server
    name: sparse.export
    inputs: {ternary: sparse.map}
    params: {path: sparse_map.yaml}
  - stage: export.png
    name: sparse.png
    inputs: {ternary: sparse.map}
    params: {path: sparse_map.png}
  - stage: export.map_server
    name: depth.export
    inputs: {ternary: depth.map}
    params: {path: depth_map.yaml}
  - stage: export.png
    name: depth.png
    inputs: {ternary: depth.map}
    params: {path: depth_map.png}
  - stage: export.png
    name: truth.png
    inputs: {ternary: scene}     # the exact ground truth (observed area), drawn like a map
    params: {path: truth.png}
