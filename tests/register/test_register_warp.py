"""The local-model protocol, for every entry of LOCAL_MODELS: fit, map points, inverse grid,
to_dict/from_dict through JSON, and the default model's place in the table."""

from __future__ import annotations

import json

import numpy as np
import pytest
from register_cases import KNOWN

from register import RegisterConfig
from register.errors import RegisterError
from register.geometry import transform_points
from register.local import LOCAL_MODELS, local_from_dict
from register.local_models.tps import ThinPlateSpline
from register.warp import grid_step, invert_on_grid, remap_maps

SIZE = (400, 400)


def field(q: np.ndarray) -> np.ndarray:
    """A smooth displacement (px) in the fixed frame: two periods of 4 px over the image."""
    return 4.0 * np.c_[np.sin(q[:, 1] / 200 * np.pi), np.cos(q[:, 0] / 200 * np.pi)]


@pytest.fixture(params=list(LOCAL_MODELS))
def fitted(request):
    rng = np.random.default_rng(0)
    q = rng.uniform(0, 400, (400, 2))
    return LOCAL_MODELS[request.param].fit(KNOWN, q, field(q), 1.0, 4.0, 10.0)


def test_the_thin_plate_spline_is_an_entry_and_the_default():
    assert RegisterConfig().local_model == "thin_plate_spline"
    assert LOCAL_MODELS["thin_plate_spline"] is ThinPlateSpline
    assert all(model.kind == kind for kind, model in LOCAL_MODELS.items())


def test_a_fit_follows_its_field_on_top_of_the_matrix(fitted):
    xm = np.random.default_rng(1).uniform(60, 340, (50, 2))
    q = transform_points(KNOWN, xm)
    np.testing.assert_allclose(fitted.map_points(xm), q + field(q), atol=0.3)
    np.testing.assert_allclose(fitted.map_points(xm), q + fitted.displacement(q), atol=1e-9)
    np.testing.assert_array_equal(fitted.matrix, KNOWN)


def test_to_dict_and_from_dict_round_trip_through_json(fitted):
    payload = json.loads(json.dumps(fitted.to_dict()))
    assert payload["kind"] == fitted.kind
    back = local_from_dict(payload, KNOWN)
    assert type(back) is type(fitted) and back.smoothing == pytest.approx(fitted.smoothing)
    xm = np.random.default_rng(2).uniform(0, 400, (100, 2))
    np.testing.assert_allclose(back.map_points(xm), fitted.map_points(xm), atol=1e-9)


def test_mapping_then_the_inverse_grid_returns_the_points(fitted):
    step = grid_step(SIZE)
    grid = fitted.inverse_grid(SIZE, step)
    map_x, map_y = remap_maps(grid, step, (0, SIZE[0]), (0, SIZE[1]))
    fixed_px = np.random.default_rng(3).integers(60, 340, (40, 2))
    ix, iy = fixed_px.T
    back = fitted.map_points(np.c_[map_x[iy, ix], map_y[iy, ix]].astype(np.float64))
    assert np.max(np.linalg.norm(back - fixed_px, axis=1)) < 0.1


def test_every_inverse_grid_point_maps_back_far_within_a_hundredth_of_a_pixel(fitted):
    # Each point is iterated until its own step is small: the slowest point does not decide.
    step = grid_step(SIZE)
    grid = fitted.inverse_grid(SIZE, step)
    gy, gx = np.mgrid[0 : grid.shape[0], 0 : grid.shape[1]] * float(step)
    back = fitted.map_points(grid.reshape(-1, 2).astype(np.float64))
    assert np.max(np.abs(back - np.c_[gx.ravel(), gy.ravel()])) < 1e-3


def test_the_inverse_grid_of_a_pure_matrix_is_its_inverse():
    """With f = 0 the grid is matrix^-1 at the grid points, scaled into another output frame."""
    grid = invert_on_grid(np.zeros_like, KNOWN, (100, 120), 10, out_to_fixed=np.diag([2.0, 2.0, 1.0]))
    assert grid.shape == ((100 - 1) // 10 + 2, (120 - 1) // 10 + 2, 2)
    gy, gx = np.mgrid[0 : grid.shape[0], 0 : grid.shape[1]] * 10.0
    expected = transform_points(np.linalg.inv(KNOWN), 2.0 * np.c_[gx.ravel(), gy.ravel()])
    np.testing.assert_allclose(grid.reshape(-1, 2), expected, atol=1e-3)


def test_an_unknown_kind_is_refused_with_the_known_ones():
    with pytest.raises(RegisterError, match="thin_plate_spline"):
        local_from_dict({"kind": "b_spline"}, np.eye(3))
