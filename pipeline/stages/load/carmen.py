"""``load.carmen``: the FLASER / RLASER or ROBOTLASER1 / ROBOTLASER2 scans of a CARMEN log with their poses.

The reader is :func:`stages.io.carmen.read_carmen`.
"""

from __future__ import annotations

import time
from typing import Literal

from pydantic import model_validator

from pipeline.params import InputPath, StageParams, param
from pipeline.registry import stage


class CarmenParams(StageParams):
    path: InputPath = param(description="CARMEN log (.log, .clf; plain, .gz or .bz2)")
    laser: Literal["FLASER", "RLASER", "ROBOTLASER1", "ROBOTLASER2"] = param(
        "FLASER", description="which laser records: FLASER / RLASER (front / rear), ROBOTLASER1 / ROBOTLASER2 (the "
                              "newer record with its own beam geometry)")
    max_range: float | None = param(None, unit="m", gt=0,
                                    description="readings >= this are no returns (default: ROBOTLASER: each record's "
                                                "maximum_range; FLASER/RLASER: 98 % of the largest reading, the "
                                                "sensor's max-range code)")
    stride: int = param(1, ge=1, le=100000, description="use every n-th scan")
    rear_yaw_offset: float = param(0.0, unit="rad", description="RLASER: added to theta (0: the line holds the "
                                                                "rear laser's own pose)")

    @model_validator(mode="after")
    def _check(self) -> CarmenParams:
        if "rear_yaw_offset" in self.model_fields_set and self.laser != "RLASER":
            raise ValueError("'rear_yaw_offset' only applies to laser 'RLASER'")
        return self


@stage("load.carmen", version=1, params=CarmenParams, outputs=("scans",),
       description="CARMEN log FLASER/RLASER/ROBOTLASER1 scans (plain, gzip or bzip2) with their poses; "
                   "max-range = no return")
def run_carmen(inputs: dict, params: CarmenParams) -> dict:
    from stages.io.carmen import read_carmen  # (here: listing or validating stages loads no reader)

    start = time.perf_counter()
    scans, report = read_carmen(params.path, laser=params.laser, max_range=params.max_range, stride=params.stride,
                                rear_yaw_offset=params.rear_yaw_offset)
    report["fps"] = round(scans.n_scans / max(time.perf_counter() - start, 1e-9), 1)
    return {"scans": scans, "report": report}
