# ORB-SLAM2 monocular on a live webcam in the CSC building's first-floor corridor (the seed dump), with
# the source report's tuned CSC parameter set: scale 30 cells/unit, p_free thresholds 0.45 / 0.40,
# local counters, visit threshold 10, Gaussian counters, Canny 400, height thresholding, normal
# threshold 30°. The report's fixed extent
# x[-10, 10] z[-12, 22] was for its whole corridor run; this dump holds its first 26 keyframes, which
# span about half a unit, so the extent here is automatic (use --set grid.counters.extent=fixed and the
# x/y bounds to get the report's). Units are the SLAM map's (monocular). Paths are relative to this
# file; override them with --set.
description: CSC corridor (live webcam) ORB-SLAM2 sparse map → map_server PGM+YAML
output_dir: ../out/csc_cam
stages:
  - stage: load.orbslam
    params:
      trajectory: ../../shared/data/orbslam2_seed/csc_cam/cam_key_frame_trajectory.txt
      map_points: ../../shared/data/orbslam2_seed/csc_cam/cam_map_pts_and_keyframes.txt
      up: "-y"
  - stage: transform.ground_frame
    params: {up: auto}
  - stage: classify.height                 # heights in the observing camera's frame, as the source did
    params:
      height_reference: sensor
      min_obstacle_height: -0.25           # the lowest tenth of the points (the corridor floor): ground
      max_obstacle_height: 0.5
  - stage: classify.slope                  # normal_thresh 30°: anything within 60° of horizontal is ground
    params: {normal_thresh_deg: 30.0, search: hybrid, radius: 0.1, max_nn: 20, scope: map}
  - stage: grid.counters
    params:
      resolution: 0.0333333333333333   # scale_factor 30 cells per unit
      extent: auto                     # report: fixed, x[-10, 10], z (map y) [-12, 22]
      padding: 0.3
      local_counters: true
  - stage: post.smooth
    params: {kernel_size: 3, sigma: 0.0}
  - stage: post.probability
    params: {visit_thresh: 10}
  - stage: post.threshold
    params: {free_thresh: 0.45, occupied_thresh: 0.40}
  - stage: post.boundary                   # Canny 400 / 800; edge cells become occupied
    inputs: {counters: grid.counters}      # method evidence reads the raw (unsmoothed) hits
    params: {method: canny, low: 400.0}
  - stage: export.map_server
    params: {path: csc_cam.yaml}
  - stage: export.png
    params: {path: csc_cam.png}
  - stage: export.npz
    params: {path: csc_cam.npz}
