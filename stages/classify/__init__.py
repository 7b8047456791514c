"""Point classes for the grid: obstacle, ground (free-floor evidence) or ignored.

``OBSTACLE`` adds occupied evidence; ``GROUND`` only adds visits (a floor point is evidence of free
space); ``IGNORED`` is not used by the grid (ceilings, overhangs above the robot). The height band
(:func:`height_band_classes`) is the one rule every stage with a band uses; the slope test
(:func:`slope_classes`) turns obstacle points on horizontal surfaces into ground. Open3D is imported
only when normals are estimated.
"""

from .height import class_counts, height_band_classes, point_heights
from .slope import mean_slope_angles, per_frame_slope_angles, slope_angles, slope_classes

__all__ = ["class_counts", "height_band_classes", "mean_slope_angles", "per_frame_slope_angles", "point_heights",
           "slope_angles", "slope_classes"]
