"""The thin-plate spline local model: scipy's spline, through the global model, its inverse."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from register_cases import KNOWN
from scipy.interpolate import RBFInterpolator

from register.geometry import transform_points
from register.local import cross_validate
from register.local_models.tps import ThinPlateSpline, _binned
from register.warp import grid_step, remap_maps

#: Amplitude (px) and wavelength (px) of a smooth displacement field.
WAVE_PX, WAVELENGTH = 4.0, 260.0


def wave(q: np.ndarray) -> np.ndarray:
    """A smooth displacement field in the fixed frame, (N, 2) -> (N, 2)."""
    return WAVE_PX * np.c_[np.sin(q[:, 1] / WAVELENGTH * 2 * np.pi), np.cos(q[:, 0] / WAVELENGTH * 2 * np.pi)]


def test_the_spline_is_scipys_thin_plate_spline():
    rng = np.random.default_rng(0)
    q = rng.uniform(0, 500, (300, 2))
    r = wave(q) + rng.normal(0, 0.3, q.shape)
    probe = rng.uniform(0, 500, (50, 2))
    for smoothing in (1.0, 100.0):
        warp = ThinPlateSpline.fit(np.eye(3), q, r, smoothing, 5.0, None)
        ref = RBFInterpolator(q / 5.0, r, kernel="thin_plate_spline", smoothing=smoothing, degree=1)
        np.testing.assert_allclose(warp.displacement(probe), ref(probe / 5.0), atol=1e-8)


def test_a_warp_maps_points_through_the_matrix_then_the_spline():
    rng = np.random.default_rng(1)
    q = rng.uniform(0, 400, (200, 2))
    warp = ThinPlateSpline.fit(KNOWN, q, wave(q), 0.01, 4.0, None)
    xm = rng.uniform(50, 350, (20, 2))
    qm = transform_points(KNOWN, xm)
    np.testing.assert_allclose(warp.map_points(xm), qm + warp.displacement(qm), atol=1e-9)
    np.testing.assert_allclose(warp.map_points(xm), qm + wave(qm), atol=0.2)  # the field, interpolated
    assert warp.map_points(np.zeros((0, 2))).shape == (0, 2)
    assert warp.displacement(np.zeros((0, 2))).shape == (0, 2)


def test_the_inverse_grid_undoes_the_warp():
    rng = np.random.default_rng(2)
    q = rng.uniform(0, 400, (400, 2))
    warp = ThinPlateSpline.fit(KNOWN, q, wave(q), 1.0, 4.0, 10.0)
    step = grid_step((400, 400))
    grid = warp.inverse_grid((400, 400), step)
    map_x, map_y = remap_maps(grid, step, (0, 400), (0, 400))
    fixed_px = np.c_[rng.uniform(40, 360, 30), rng.uniform(40, 360, 30)]
    ix, iy = np.round(fixed_px).astype(int).T
    moving_px = np.c_[map_x[iy, ix], map_y[iy, ix]]
    back = warp.map_points(moving_px)
    assert np.median(np.linalg.norm(back - np.c_[ix, iy], axis=1)) < 0.05


def test_collinear_matches_give_no_spline():
    x = np.linspace(0, 400, 60)
    q = np.c_[x, 0.5 * x + 10]
    warp = ThinPlateSpline.fit(KNOWN, q, wave(q), 1.0, 4.0, None)
    assert not warp.weights.any() and not warp.affine.any()
    np.testing.assert_allclose(
        warp.map_points(np.float64([[100, 300]])), transform_points(KNOWN, [[100, 300]])
    )


def test_the_inverse_converges_for_a_strong_field():
    rng = np.random.default_rng(5)
    q = rng.uniform(0, 400, (400, 2))
    strong = 0.4 * (q - 200)  # gradient 0.4: four fixed-point steps leave ~0.1 px, twenty 1e-6
    warp = ThinPlateSpline.fit(np.eye(3), q, strong, 0.01, 4.0, None)
    grid = warp.inverse_grid((400, 400), 8)
    inner = grid[5:-5, 5:-5].reshape(-1, 2)
    gy, gx = np.mgrid[5 : grid.shape[0] - 5, 5 : grid.shape[1] - 5] * 8
    back = warp.map_points(inner.astype(np.float64))
    assert np.median(np.linalg.norm(back - np.c_[gx.ravel(), gy.ravel()], axis=1)) < 0.02


def test_fit_predict_is_each_smoothings_own_fit_and_cells_are_the_rows_np_unique_finds():
    # Cross-validation shares the cells and kernel matrices between smoothings: each result
    # must be what fitting that smoothing alone gives, or the local gate would change.
    rng = np.random.default_rng(1)
    q = rng.uniform(-20, 600, (400, 2))
    r = wave(q) + rng.normal(0, 0.5, q.shape)
    probe = rng.uniform(0, 600, (5000, 2))  # more than one chunk of the kernel matrix
    smoothings = (1.0, 10.0, 1000.0)
    for cell in (2.5, None):
        shared = ThinPlateSpline.fit_predict(q, r, probe, smoothings, 6.0, cell)
        for s, got in zip(smoothings, shared, strict=True):
            alone = ThinPlateSpline.fit(np.eye(3), q, r, s, 6.0, cell).displacement(probe)
            np.testing.assert_allclose(got, alone, rtol=0, atol=1e-12)
    u = q / 6.0
    mean_u, _, count = _binned(u, r, 2.5)
    rows, expected = np.unique(np.floor(u / 2.5).astype(np.int64), axis=0, return_counts=True)
    np.testing.assert_array_equal(count, expected)
    np.testing.assert_array_equal(np.floor(mean_u / 2.5).astype(np.int64), rows)


def test_the_field_and_the_cross_validation_do_not_depend_on_the_threads():
    rng = np.random.default_rng(3)
    q = rng.uniform(0, 500, (300, 2))
    r = np.c_[np.sin(q[:, 0] / 80), np.cos(q[:, 1] / 60)] * 3 + rng.normal(0, 0.3, (300, 2))
    spline = ThinPlateSpline.fit(np.eye(3), q, r, 10.0, 7.0, 2.5)
    at = rng.uniform(0, 500, (2500, 2))  # three chunks of the pool
    threads = cv2.getNumThreads()
    try:
        cv2.setNumThreads(1)
        serial = spline.displacement(at), cross_validate(q, r, (1.0, 100.0), 5, 7.0, 2.5, "thin_plate_spline")
    finally:
        cv2.setNumThreads(threads)
    pooled = spline.displacement(at), cross_validate(q, r, (1.0, 100.0), 5, 7.0, 2.5, "thin_plate_spline")
    np.testing.assert_allclose(pooled[0], serial[0], rtol=1e-12, atol=1e-12)
    assert pooled[1][0] == pytest.approx(serial[1][0], rel=1e-12)
    for s in (1.0, 100.0):
        assert pooled[1][1][s] == pytest.approx(serial[1][1][s], rel=1e-12)
