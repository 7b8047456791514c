"""Issue 13 item 3: the numbers the params models write down instead of importing them.

``pipeline.params`` and the declarations must not import NumPy (``cloudgrid validate`` loads none), so
the few library constants their fields and validators need are written there again. Each copy must equal
the library's own value: a change on one side only fails here.
"""

from __future__ import annotations

import math

import pytest

import stages.grid.geometry as geometry
import stages.io.map_image as map_image
from pipeline import params
from pipeline.stages import grid
from pipeline.stages.load import reference_image


def test_grid_limits_are_the_library_limits():
    assert params.MAX_CELLS == geometry.MAX_CELLS
    assert params.LOGODDS_MAX_CELLS == geometry.LOGODDS_MAX_CELLS
    assert params.ExtentParams.max_cells == geometry.MAX_CELLS
    assert grid.CountersParams.max_cells == geometry.MAX_CELLS
    assert grid.LogOddsParams.max_cells == geometry.LOGODDS_MAX_CELLS


def test_reference_image_defaults_are_the_readers():
    assert (reference_image.OCCUPIED_MAX, reference_image.FREE_MIN) == (map_image.OCCUPIED_MAX, map_image.FREE_MIN)
    fields = reference_image.ReferenceImageParams.model_fields
    assert (fields["occupied_max"].default, fields["free_min"].default) == (map_image.OCCUPIED_MAX,
                                                                            map_image.FREE_MIN)


def test_fixed_extent_bound_still_refuses_a_huge_grid():
    """The copied bound is the one in force: one cell over it is refused, at it accepted."""
    side = math.isqrt(geometry.MAX_CELLS)
    ok = params.ExtentParams(extent="fixed", resolution=1.0, x_min=0.0, x_max=float(side), y_min=0.0,
                             y_max=float(side))
    assert ok.x_max == side
    with pytest.raises(ValueError, match=r"cells \(max 4e\+08\)"):
        params.ExtentParams(extent="fixed", resolution=1.0, x_min=0.0, x_max=float(side + 1), y_min=0.0,
                            y_max=float(side + 1))


@pytest.mark.parametrize("vector, ok", [((0.0, 0.0, -9.8), True), ((1e-12, 0.0, 0.0), False),
                                        ((0.0, 0.0, 0.0), False), ((math.nan, 0.0, 1.0), False),
                                        ((math.inf, 0.0, 1.0), False), ((3e-9, 4e-9, 0.0), True)])
def test_check_vector_without_numpy(vector, ok):
    """``check_vector`` (now math, not NumPy): finite and of norm >= 1e-9; 3e-9, 4e-9 has norm 5e-9."""
    if ok:
        params.check_vector("gravity", vector)
    else:
        with pytest.raises(ValueError, match="'gravity' must be a finite non-zero vector"):
            params.check_vector("gravity", vector)


@pytest.mark.parametrize("gravity, ok", [((0.0, -1.0, 0.0), True), ((0.0, 0.0, 0.0), False),
                                         ((math.nan, 0.0, 0.0), False), ((1e-200, 0.0, 0.0), False)])
def test_align_floor_gravity_norm_without_numpy(gravity, ok):
    """transform.align_floor's ``|gravity| > 0`` in plain Python: as NumPy's norm, NaN and an underflowing
    square are refused."""
    from pipeline.stages.transform import AlignFloorParams

    if ok:
        assert AlignFloorParams(method="gravity", gravity=gravity).gravity == gravity
    else:
        with pytest.raises(ValueError, match="'gravity' must be a non-zero vector"):
            AlignFloorParams(method="gravity", gravity=gravity)
