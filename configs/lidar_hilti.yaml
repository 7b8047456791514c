# 20 scans of an Ouster OS0-64 3D lidar (Hilti SLAM Challenge 2021, an indoor construction site, via
# BALM) with their lidar-inertial odometry poses → one cloud → log-odds → map_server PGM+YAML.
# alidarPose.csv holds one 4x4 T_world_lidar per scan in blocks of four lines, the last row carrying
# the timestamp (0,0,0,t); full<k>.pcd belongs to pose k (match: index, from the number in the name).
# Per scan: points nearer than 0.5 m (the rig itself) or farther than 30 m are dropped, a 10 cm voxel
# grid thins the ~73,000 points, RANSAC finds the scan's floor plane (ground class: free evidence), and
# the band 0.10-1.80 m above that plane is obstacle (walls, columns, pallets); the rest (ceilings at
# ~4 and ~8 m) is ignored. The heights are measured from each scan's own floor plane, so the lidar's
# 3° tilt does not bend the band (it shifts points of the band by at most 9 cm in the map plane).
description: Hilti 2021 Ouster scans (PCD) + poses → 3D points → floor plane + band → log-odds → map_server
output_dir: ../out/lidar_hilti
stages:
  - stage: load.scans
    params:
      path: ../../shared/data/lidar/hilti_balm20
      glob: "full*.pcd"
      poses: ../../shared/data/lidar/hilti_balm20/alidarPose.csv
      pose_format: matrix
      match: index
      min_range: 0.5             # m
      max_range: 30.0            # m
      voxel_size: 0.1            # m, per scan
      ground: ransac
      ground_distance: 0.08      # m: the floor of a construction site is not flat
      ground_max_tilt_deg: 10.0
      min_obstacle_height: 0.10  # m above the scan's floor plane
      max_obstacle_height: 1.80
      height_reference: floor
  - stage: grid.logodds
    params:
      resolution: 0.05
      padding: 0.5
      z_max: 30.0                # m, = max_range
      alpha: 0.1
      l_occ: 0.85
      l_free: -0.4
  - stage: post.threshold
    params: {free_thresh: 0.75, occupied_thresh: 0.25}
  - stage: export.map_server
    params: {path: map.yaml}
  - stage: export.png
    params: {path: map.png}
  - stage: export.npz
    params: {path: map.npz}
