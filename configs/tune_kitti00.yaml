# Tune the KITTI 00 sparse map for navigation: a 2 × 3 × 2 grid over the cell size, the visit threshold and
# the free threshold of configs/kitti00_eval.yaml (configs/kitti00.yaml's parameter set, put into metres by
# the KITTI ground truth, with eval.navigability planning a 0.3 m robot along the driven path), ranked by
# the share of the trajectory a planner can follow, then by the fewest blocked waypoints.
#
#   cloudgrid batch configs/tune_kitti00.yaml            # 12 runs → ../out/tune_kitti00/report.html
#   cloudgrid run ../out/tune_kitti00/best_kitti00.yaml  # the winner, as a config of its own
#
# Navigability alone rewards a map that dares to call cells free; a map of KITTI 00 has no occupancy
# ground truth to punish a wrong free cell. For tuning against an exact truth, see the synthetic scene
# in docs/batch.md. The stages before grid.counters do not depend on the grid: they are computed once
# and taken from the cache by the other runs.
description: KITTI 00 (ORB-SLAM2, metric) — cell size × visit threshold × free threshold, for navigability
output_dir: ../out/tune_kitti00
runs:
  - id: kitti00
    config: kitti00_eval.yaml
    thumbnail: export.png
    matrix:
      grid.counters.resolution: [0.5, 1.0]          # metres per cell
      post.probability.visit_thresh: [2, 5, 10]     # visits a cell needs before it is known
      post.threshold.free_thresh: [0.55, 0.6]       # p_free above which a known cell is free
objective:
  - {metric: traversable_fraction, maximize: true}
  - {metric: blocked_waypoints, minimize: true}
