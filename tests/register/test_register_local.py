"""The local refinement: the thin-plate spline, its cross-validated choice, and the pipeline stage."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, make_moving
from scipy.interpolate import RBFInterpolator

import register
from ahfd.errors import InvalidParameterError
from register.config import LocalConfig, RegisterConfig
from register.io import warp_moving, write_registration
from register.local import LocalFit, consistent, cross_validate, grid_step, local_wins, remap_maps, warp_from
from register.metrics import transform_points

#: Amplitude (px) and wavelength (px) of the smooth displacement of the non-planar pair.
WAVE_PX, WAVELENGTH = 4.0, 260.0


def wave(q: np.ndarray) -> np.ndarray:
    """A smooth displacement field in the fixed frame, (N, 2) -> (N, 2)."""
    return WAVE_PX * np.c_[np.sin(q[:, 1] / WAVELENGTH * 2 * np.pi), np.cos(q[:, 0] / WAVELENGTH * 2 * np.pi)]


def non_planar(fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A moving image whose pixel x shows fixed(H x + wave(H x)), and true point pairs (fixed, moving)."""
    h, w = fixed.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    q = transform_points(KNOWN, np.c_[xx.ravel(), yy.ravel()])
    p = (q + wave(q)).reshape(h, w, 2).astype(np.float32)
    moving = cv2.remap(fixed, p[..., 0], p[..., 1], cv2.INTER_LINEAR)
    gy, gx = np.mgrid[60 : h - 60 : 40, 60 : w - 60 : 40]
    pm = np.c_[gx.ravel(), gy.ravel()].astype(np.float64)
    qm = transform_points(KNOWN, pm)
    return moving, qm + wave(qm), pm


@pytest.fixture(scope="module")
def wavy(camera):
    moving, pf, pm = non_planar(camera)
    points = (pf, pm)
    local = register.register(camera, moving, points=points)
    flat = register.register(camera, moving, RegisterConfig(local="off"), points=points)
    return camera, moving, local, flat


# ------------------------------------------------------------------ the spline


def test_the_spline_is_scipys_thin_plate_spline():
    rng = np.random.default_rng(0)
    q = rng.uniform(0, 500, (300, 2))
    r = wave(q) + rng.normal(0, 0.3, q.shape)
    probe = rng.uniform(0, 500, (50, 2))
    for smoothing in (1.0, 100.0):
        warp = warp_from(np.eye(3), q, r, smoothing, 5.0, None)
        ref = RBFInterpolator(q / 5.0, r, kernel="thin_plate_spline", smoothing=smoothing, degree=1)
        np.testing.assert_allclose(warp.displacement(probe), ref(probe / 5.0), atol=1e-8)


def test_a_warp_maps_points_through_the_matrix_then_the_spline():
    rng = np.random.default_rng(1)
    q = rng.uniform(0, 400, (200, 2))
    warp = warp_from(KNOWN, q, wave(q), 0.01, 4.0, None)
    xm = rng.uniform(50, 350, (20, 2))
    qm = transform_points(KNOWN, xm)
    np.testing.assert_allclose(warp(xm), qm + warp.displacement(qm), atol=1e-9)
    np.testing.assert_allclose(warp(xm), qm + wave(qm), atol=0.2)  # the field, interpolated
    assert warp(np.zeros((0, 2))).shape == (0, 2)
    assert warp.displacement(np.zeros((0, 2))).shape == (0, 2)


def test_the_inverse_grid_undoes_the_warp():
    rng = np.random.default_rng(2)
    q = rng.uniform(0, 400, (400, 2))
    warp = warp_from(KNOWN, q, wave(q), 1.0, 4.0, 10.0)
    step = grid_step((400, 400))
    grid = warp.inverse_grid((400, 400), step)
    map_x, map_y = remap_maps(grid, step, (0, 400), (0, 400))
    fixed_px = np.c_[rng.uniform(40, 360, 30), rng.uniform(40, 360, 30)]
    ix, iy = np.round(fixed_px).astype(int).T
    moving_px = np.c_[map_x[iy, ix], map_y[iy, ix]]
    back = warp(moving_px)
    assert np.median(np.linalg.norm(back - np.c_[ix, iy], axis=1)) < 0.05


def test_collinear_matches_give_no_spline():
    x = np.linspace(0, 400, 60)
    q = np.c_[x, 0.5 * x + 10]
    warp = warp_from(KNOWN, q, wave(q), 1.0, 4.0, None)
    assert not warp.weights.any() and not warp.affine.any()
    np.testing.assert_allclose(warp(np.float64([[100, 300]])), transform_points(KNOWN, [[100, 300]]))


def test_the_inverse_converges_for_a_strong_field():
    rng = np.random.default_rng(5)
    q = rng.uniform(0, 400, (400, 2))
    strong = 0.4 * (q - 200)  # gradient 0.4: four fixed-point steps leave ~0.1 px, twenty 1e-6
    warp = warp_from(np.eye(3), q, strong, 0.01, 4.0, None)
    grid = warp.inverse_grid((400, 400), 8)
    inner = grid[5:-5, 5:-5].reshape(-1, 2)
    gy, gx = np.mgrid[5 : grid.shape[0] - 5, 5 : grid.shape[1] - 5] * 8
    back = warp(inner.astype(np.float64))
    assert np.median(np.linalg.norm(back - np.c_[gx.ravel(), gy.ravel()], axis=1)) < 0.02


def test_a_very_wide_image_is_warped_through_the_spline_in_tiles():
    rng = np.random.default_rng(6)
    wide = rng.integers(0, 255, (200, 40000), np.uint8)
    q = np.c_[rng.uniform(0, 40000, 300), rng.uniform(0, 200, 300)]
    shift = np.tile([3.0, 0.0], (300, 1))
    warp = warp_from(np.eye(3), q, shift, 1.0, 400.0, None)
    fit = LocalFit(warp, "test", correspondences=300)
    result = register.register(wide[:, :512], wide[:, :512], RegisterConfig(local="off"))
    result = dataclasses.replace(result, matrix=np.eye(3), fixed_size=(200, 40000), local=fit)
    out = warp_moving(wide, result)
    assert out.shape == wide.shape
    np.testing.assert_array_equal(out[:, 100:-100], wide[:, 97:-103])  # moved 3 px right


def test_cross_validation_keeps_the_global_model_for_noise_and_takes_the_spline_for_a_field():
    rng = np.random.default_rng(3)
    q = rng.uniform(0, 500, (400, 2))
    noise = rng.normal(0, 0.5, q.shape)
    opts = LocalConfig()
    for r, wanted in ((noise, False), (wave(q) + noise, True)):
        global_px, local_px = cross_validate(q, r, opts.smoothings, opts.folds, 5.0, 2.5)
        assert local_wins(global_px, local_px, opts.gate_relative, opts.gate_absolute) is wanted
    assert not local_wins(1.0, {}, 0.1, 0.25)


def test_consistency_drops_matches_that_disagree_with_their_neighbours():
    rng = np.random.default_rng(4)
    src = rng.uniform(0, 500, (300, 2))
    vectors = wave(src)
    wrong = rng.choice(300, 20, replace=False)
    vectors[wrong] += rng.uniform(15, 30, (20, 2))
    keep = consistent(src, vectors, 8, 3.0)
    assert not keep[wrong].any() and keep.sum() >= 270
    assert consistent(src[:5], vectors[:5], 8, 3.0).all()  # too few to judge: all kept


# ------------------------------------------------------------------ the pipeline stage


def test_a_non_planar_pair_gets_a_spline_that_removes_the_field(wavy):
    _, _, local, flat = wavy
    assert flat.local is None and flat.local_warp is None
    assert local.local_warp is not None and local.local.correspondences > 100
    assert local.local.local_px < 0.9 * local.local.global_px
    assert flat.tre.median > 1.5  # the field the global model leaves
    assert local.tre.median < 0.5 * flat.tre.median and local.tre.median < 1.0
    assert local.after.ncc > flat.after.ncc
    assert "local" in local.timings_s


def test_a_planar_pair_keeps_the_global_model(camera):
    moving = make_moving(camera, KNOWN)
    result = register.register(camera, moving)
    assert result.local is not None and result.local_warp is None
    assert "global model explains" in result.local.reason
    assert result.local.to_dict()["used"] is False


def test_local_on_fits_a_spline_even_without_a_field(camera):
    moving = make_moving(camera, KNOWN)
    result = register.register(camera, moving, RegisterConfig(local="on"))
    assert result.local_warp is not None
    corners = np.float64([[60, 60], [400, 80], [420, 420], [70, 400]])
    assert np.max(np.linalg.norm(result.map_points(corners) - transform_points(KNOWN, corners), axis=1)) < 1.0


def test_a_model_asked_for_gets_no_spline_unless_local_is_on(camera):
    moving, pf, pm = non_planar(camera)
    fixed_model = register.register(camera, moving, RegisterConfig(model="homography"), points=(pf, pm))
    assert fixed_model.local is None and fixed_model.model == "homography"
    forced = register.register(
        camera, moving, RegisterConfig(model="homography", local="on"), points=(pf, pm)
    )
    assert forced.local_warp is not None and forced.tre.median < fixed_model.tre.median


def test_too_few_inliers_for_cross_validation_is_said(camera):
    moving = make_moving(camera, KNOWN)
    config = RegisterConfig(local_options=LocalConfig(folds=400))
    result = register.register(camera, moving, config)
    assert result.local_warp is None and "to cross-validate" in result.local.reason


def test_the_warped_image_follows_the_spline_and_keeps_dtype_and_channels(wavy):
    fixed, moving, local, flat = wavy
    sixteen = np.dstack([moving.astype(np.uint16) * 257] * 3)
    out = warp_moving(sixteen, local)
    assert out.shape == (*fixed.shape, 3) and out.dtype == np.uint16
    inner = (slice(80, -80), slice(80, -80))
    err_local = np.abs(out[..., 0][inner] / 257.0 - fixed[inner]).mean()
    err_flat = np.abs(warp_moving(moving, flat)[inner].astype(float) - fixed[inner]).mean()
    assert err_local < 0.7 * err_flat


def test_transform_and_report_carry_the_spline(wavy, tmp_path):
    fixed, moving, local, _ = wavy
    write_registration(local, moving, fixed, transform=tmp_path / "t.json", report=tmp_path / "r.json")
    t = json.loads((tmp_path / "t.json").read_text())
    spline = t["local"]
    assert spline["kind"] == "thin_plate_spline" and len(spline["centres"]) == len(spline["weights"])
    assert np.asarray(spline["affine"]).shape == (3, 2)
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["local"]["used"] is True and r["local"]["correspondences"] == local.local.correspondences


def test_bad_local_options_are_refused_with_the_fix():
    with pytest.raises(InvalidParameterError, match="local="):
        RegisterConfig(local="sometimes")
    with pytest.raises(InvalidParameterError, match="folds"):
        LocalConfig(folds=1)
    with pytest.raises(InvalidParameterError, match="radii"):
        LocalConfig(radii=())
    with pytest.raises(InvalidParameterError, match="local_options"):
        RegisterConfig(local_options={"folds": 5})
