"""Point filters on a :class:`~stages.model.PointMap`: voxel down-sampling, crop boxes, outlier removal.

Every filter keeps the links between points and the frames observing them correct: a removed point
takes its observations with it, and points merged into one voxel are observed by the union of their
observers. Open3D is imported only when a filter that needs it runs.
"""

from .points import crop, remove_outliers, voxel_downsample

__all__ = ["crop", "remove_outliers", "voxel_downsample"]
