# A ROS 1 bag of a real robot (the OKO low-cost rotating ToF scanner on a TurtleBot3-style base, 232 s):
# /scan LaserScan (64 beams, range_max 3 m) posed by /tf (odom → base_link) → log-odds → map_server.
# The bag has no base_link → base_scan transform (no /tf_static): static_transforms gives the mount
# (the scanner sits on the robot's centre; its height does not matter for a 2D map). Without it the
# stage stops and names the missing link.
# The odometry of this bag has corrupt samples (half-written messages: a coordinate or the yaw
# replaced by 0, 1e-42 or 1e22): tf_max_speed / tf_max_turn_rate leave out the samples that jump
# away from their neighbours faster than this robot moves (TurtleBot3: 0.22 m/s, 2.84 rad/s).
# Readings beyond range_max are no returns (clear free space); 0.091 m (below range_min) is the
# sensor's "no echo" code: invalid.
description: OKO TurtleBot bag (ROS 1) → LaserScan + /tf → log-odds → map_server PGM+YAML
output_dir: ../out/rosbag_oko
stages:
  - stage: load.rosbag
    params:
      path: ../../shared/data/rosbags/oko_slam/real_data_lidarandodom1.bag
      topic: /scan
      static_transforms:
        - {parent: base_link, child: base_scan, xyz: [0.0, 0.0, 0.1], rpy: [0.0, 0.0, 0.0]}
      tf_max_speed: 0.5          # m/s
      tf_max_turn_rate: 3.0      # rad/s
  - stage: grid.logodds
    params:
      resolution: 0.02           # m per cell: the arena is about 1.5 x 1.5 m
      padding: 0.2
      z_max: 3.0                 # m, the scanner's range_max
      clear_range: 1.0           # m: a no return clears this far (the ToF scanner's reliable range)
      alpha: 0.04                # m: obstacle thickness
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
