# ORB-SLAM3 monocular on KITTI odometry 00, "run A" of the ORB_SLAM3_Grid_Mapping fork: a keyframe
# trajectory (TUM) and the map points as an OBJ ("v x y z", no observations). Every param is a default
# apart from the input paths (issue 10's "run A with the defaults"); the stage list is this config's choice.
# Input paths are relative to this file.
description: ORB-SLAM3 KITTI 00 run A (trajectory + OBJ cloud) → map_server PGM+YAML
output_dir: ../out/orbslam3_run_a
stages:
  - stage: load.orbslam
    params:
      trajectory: ../../shared/data/orbslam3_kitti00_mono/run_a/kitti_key_frame_trajectory.txt
      cloud: ../../shared/data/orbslam3_kitti00_mono/run_a/kitti_map_pts_out.obj
  - stage: transform.ground_frame
  - stage: classify.floor_band          # the band in camera heights above the floor found under the cameras
  - stage: grid.counters
  - stage: post.probability
  - stage: post.threshold
  - stage: export.map_server
    params: {path: orbslam3_run_a.yaml}
  - stage: export.npz
    params: {path: orbslam3_run_a.npz}
