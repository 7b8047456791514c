# A 2D laser log (CARMEN, gmapping-corrected poses) → log-odds occupancy (inverse range sensor model)
# → map_server PGM+YAML. Works for any CARMEN log: override the input with
#   cloudgrid run configs/carmen_intel.yaml --set load.carmen.path=PATH/TO/x.log.gz -o out/x
# Max-range readings (the sensor's code, e.g. 81.91 m) are no returns: they clear free space for
# clear_range and mark nothing. p_free thresholds 0.75 / 0.25 = the source system's p_occ < 0.25 free,
# p_occ > 0.75 occupied.
description: Intel Research Lab CARMEN log → log-odds grid → map_server PGM+YAML
output_dir: ../out/carmen_intel
stages:
  - stage: load.carmen
    params:
      path: ../../shared/data/carmen/intel-corrected.log.gz
      laser: FLASER
  - stage: grid.logodds
    params:
      resolution: 0.05         # m per cell
      z_max: 30.0              # m: longer readings are not trusted as returns (1° beams are 50 cm apart at 30 m)
      clear_range: 10.0        # m: how far a no-return (or a reading beyond z_max) clears
      alpha: 0.075             # m: obstacle thickness, 1.5 cells (the source report's): thin walls
      l_occ: 1.0               # the source system's +1 for a return
      l_free: -0.4             # a pass weighs less than a return, so grazing beams do not erode walls
      l0: 0.0
      l_min: -2.0
      l_max: 3.5
  - stage: post.threshold
    params: {free_thresh: 0.75, occupied_thresh: 0.25}   # on p_free = 1 - p_occ
  - stage: export.map_server
    params: {path: map.yaml}
  - stage: export.png
    params: {path: map.png, trajectory: false}
  - stage: export.npz
    params: {path: map.npz}
