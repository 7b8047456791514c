# The embedded default: a generated room with boxes and a keyframe loop (no data, no download).
description: synthetic room, ORB-style sparse map → map_server PGM+YAML and a preview PNG
output_dir: cloudgrid-demo
stages:
  - stage: load.synthetic_room
    params: {seed: 0, keyframes: 60, points: 6000, noise: 0.01}
  - stage: transform.ground_frame
    params: {up: "-y"}
  - stage: grid.counters
    params: {resolution: 0.05, extent: auto, padding: 0.5, local_counters: true}
  - stage: post.probability
    params: {visit_thresh: 0}
  - stage: post.threshold
    params: {free_thresh: 0.55, occupied_thresh: 0.50}
  - stage: export.map_server
    params: {path: map.yaml}
  - stage: export.png
    params: {path: map.png}
  - stage: export.npz
    params: {path: map.npz}
