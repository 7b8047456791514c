# Every real data set of ../shared/data that has a config here, and the embedded demo: 14 runs.
#
#   cloudgrid batch configs/batch_shared.yaml                       # local processes, one per core
#   cloudgrid batch configs/batch_shared.yaml --workers 1           # one after the other
#   cloudgrid batch configs/batch_shared.yaml --executor dask       # a Dask LocalCluster
#   cloudgrid batch configs/batch_shared.yaml --only 'carmen-*'     # the CARMEN logs only
#
# Each run writes into ../out/batch_shared/<run id>/; batch.csv, batch.json and report.html go to
# ../out/batch_shared/. Paths are relative to this file. A rerun takes every unchanged stage from the cache.
description: the 10 CARMEN logs, the 3 ORB-SLAM2 seed dumps and the demo
output_dir: ../out/batch_shared
runs:
  # the 2D laser logs: one template config, the log's file name substituted (run ids carmen-acapulco, ...)
  - id: carmen-${log}
    config: carmen_intel.yaml
    sequences:
      log: [acapulco, belgioioso, edmonton, fhw, freiburg-101, freiburg-campus, infinite-corridor, intel,
            orebro, seattle]
    set:
      load.carmen.path: ../../shared/data/carmen/${log}-corrected.log.gz
  # the ORB-SLAM2 dumps, each with the source report's tuned config (configs/kitti00.yaml, ...)
  - id: orbslam-${dump}
    config: ${dump}.yaml
    sequences:
      dump: [kitti00, tum_fr3, csc_cam]
  # the generated building, scored against its exact ground truth (three eval.compare stages)
  - id: demo
    config: demo
    thumbnail: sparse.png
