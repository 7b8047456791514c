# ORB-SLAM2 monocular on TUM RGB-D fr3 walking_halfsphere (the seed dump). The source report gives no
# tuned parameters for this sequence: the extent is automatic (keyframes ∪ observed points + padding),
# with the report's defaults otherwise (local counters, visit threshold 5, p_free 0.55 / 0.50). It is a
# short hand-held sequence of 43 keyframes in an office, so the cells are finer (2 cm per SLAM unit /50).
# Units are the SLAM map's (monocular). Paths are relative to this file; override them with --set.
description: TUM fr3 ORB-SLAM2 sparse map → map_server PGM+YAML
output_dir: ../out/tum_fr3
stages:
  - stage: load.orbslam
    params:
      trajectory: ../../shared/data/orbslam2_seed/tum_fr3/tum_key_frame_trajectory.txt
      map_points: ../../shared/data/orbslam2_seed/tum_fr3/tum_map_pts_and_keyframes.txt
      up: "-y"
  - stage: transform.ground_frame
    params: {up: auto}
  - stage: grid.counters
    params: {resolution: 0.02, extent: auto, padding: 0.2, local_counters: true}
  - stage: post.probability
    params: {visit_thresh: 5}
  - stage: post.threshold
    params: {free_thresh: 0.55, occupied_thresh: 0.50}
  - stage: export.map_server
    params: {path: tum_fr3.yaml}
  - stage: export.png
    params: {path: tum_fr3.png}
  - stage: export.npz
    params: {path: tum_fr3.npz}
