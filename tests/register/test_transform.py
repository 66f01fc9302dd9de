"""The Transform: transform.json read back (today's files too), points both ways, the inverse,
warping onto a grid with any dtype and channels, and rescaling to another resolution."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, corner_error, make_moving

import register
from infra.meta import Georef, ImageMeta
from infra.output import SCHEMA_VERSION
from register.config import RegisterConfig
from register.errors import RegisterError
from register.geometry import transform_points
from register.io import warp_moving, write_registration
from register.local import LocalFit
from register.local_models.tps import ThinPlateSpline
from register.transform import Transform, resize_matrix_xy

SIZE = (400, 500)
#: A homography, moving -> fixed.
PERSPECTIVE = np.array([[0.95, -0.08, 20.0], [0.06, 1.02, -8.0], [2e-4, -1e-4, 1.0]])


def wave(q: np.ndarray) -> np.ndarray:
    """A smooth displacement field (px) in the fixed frame."""
    return 4.0 * np.c_[np.sin(q[:, 1] / 260 * 2 * np.pi), np.cos(q[:, 0] / 260 * 2 * np.pi)]


def spline(matrix: np.ndarray = KNOWN, field=wave) -> ThinPlateSpline:
    rng = np.random.default_rng(0)
    q = rng.uniform(0, 500, (400, 2))
    return ThinPlateSpline.fit(matrix, q, field(q), 1.0, 6.4, 2.5)


@pytest.fixture(params=["affine", "homography", "spline"])
def transform(request) -> Transform:
    if request.param == "affine":
        return Transform(KNOWN, "affine", SIZE, SIZE, inliers=50, status="ok")
    if request.param == "homography":
        return Transform(PERSPECTIVE, "homography", SIZE, (380, 520))
    return Transform(KNOWN, "affine", SIZE, SIZE, spline())


@pytest.fixture(scope="module")
def registration(camera):
    return register.register(camera, make_moving(camera, KNOWN), RegisterConfig(local="off"))


def probe(n: int = 200, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).uniform(20, 380, (n, 2))


# ------------------------------------------------------------------ files


def test_the_grids_follow_inverse_rescale_and_the_file(tmp_path):
    georef = Georef("EPSG:32633", (10.0, 0.0, 500000.0, 0.0, -10.0, 5000000.0))
    fixed = ImageMeta(pixel_size=(10.0, 10.0), unit="m", georef=georef)
    moving = ImageMeta(pixel_size=(0.5, 0.5), unit="µm")
    t = Transform(np.eye(3), "translation", (100, 200), (80, 160), fixed_meta=fixed, moving_meta=moving)
    path = tmp_path / "t.json"
    t.save(path)
    back = Transform.load(path)
    assert back.fixed_meta.georef == georef and back.moving_meta.pixel_size == (0.5, 0.5)
    assert back.inverse().fixed_meta.unit == "µm" and back.inverse().moving_meta.georef == georef
    half = back.rescaled(0.5, 0.5)
    assert half.fixed_meta.pixel_size == pytest.approx((20.0, 20.0))
    assert half.moving_meta.pixel_size == pytest.approx((1.0, 1.0))
    # the half-size fixed image's first pixel centre lies where the full one's (0.5, 0.5) does
    np.testing.assert_allclose(
        half.fixed_meta.georef.pixel_to_map(np.zeros((1, 2))), georef.pixel_to_map(np.full((1, 2), 0.5))
    )


def test_a_malformed_grid_names_the_file(tmp_path):
    path = tmp_path / "t.json"
    Transform(np.eye(3), "translation", (10, 10), (10, 10)).save(path)
    payload = json.loads(path.read_text())
    payload["fixed_grid"] = {"pixel_size": [1.0], "geotransform": None}
    path.write_text(json.dumps(payload))
    with pytest.raises(RegisterError, match=str(path)):
        Transform.load(path)


def test_the_registration_file_round_trips_and_keeps_todays_fields(tmp_path, registration):
    path = tmp_path / "transform.json"
    write_registration(registration, np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint8), transform=path)
    payload = json.loads(path.read_text())
    today = {"model", "matrix", "direction", "fixed_size", "moving_size", "inliers", "status", "local"}
    assert today | {"ahfd_version", "schema_version", "fixed_grid", "moving_grid"} == set(payload)
    assert payload["fixed_grid"] is None and payload["moving_grid"] is None  # plain arrays: no grid
    assert payload["schema_version"] == SCHEMA_VERSION and payload["direction"] == "moving_to_fixed"
    back = Transform.load(path)
    assert (back.model, back.fixed_size, back.inliers, back.status) == (
        registration.model,
        registration.fixed_size,
        registration.inliers,
        registration.status,
    )
    np.testing.assert_allclose(back.map_points(probe()), registration.map_points(probe()), atol=1e-9)


def test_a_file_written_before_the_schema_version_loads(tmp_path):
    """The payload as ``Registration.transform_dict`` wrote it before this module (no stamp)."""
    warp = spline()
    old = {
        "model": "affine",
        "matrix": KNOWN.tolist(),
        "direction": "moving_to_fixed",
        "fixed_size": [400, 500],
        "moving_size": [400, 500],
        "inliers": 120,
        "status": "ok",
        "local": warp.to_dict(),
    }
    (tmp_path / "old.json").write_text(json.dumps(old))
    back = Transform.load(tmp_path / "old.json")
    np.testing.assert_allclose(back.map_points(probe()), warp.map_points(probe()), atol=1e-9)


def test_save_and_load_round_trip(tmp_path, transform):
    transform.save(tmp_path / "t.json")
    back = Transform.load(tmp_path / "t.json")
    assert back.fixed_size == transform.fixed_size and back.moving_size == transform.moving_size
    np.testing.assert_allclose(back.map_points(probe()), transform.map_points(probe()), atol=1e-9)
    inverse = transform.inverse()
    inverse.save(tmp_path / "i.json")
    back = Transform.load(tmp_path / "i.json")
    assert back.fixed_size == inverse.fixed_size and back.inverted == inverse.inverted
    np.testing.assert_allclose(back.map_points(probe()), inverse.map_points(probe()), atol=1e-6)


GOOD = Transform(KNOWN, "affine", SIZE, SIZE).to_dict()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"{not json", "not JSON"),
        (b"\xff\xfe\x00garbage", "not UTF-8"),
        (b"[1, 2]", "not a transform"),
        (json.dumps({"model": "affine"}).encode(), "not a transform .no matrix, fixed_size, moving_size"),
        (json.dumps({**GOOD, "local": {"kind": "b_spline"}}).encode(), "thin_plate_spline"),
        (json.dumps({**GOOD, "local": {"kind": "thin_plate_spline"}}).encode(), "malformed"),
        (
            json.dumps({**GOOD, "schema_version": SCHEMA_VERSION + 1}).encode(),
            "newer than this version reads",
        ),
        (json.dumps({**GOOD, "matrix": [[1, 0], [0, 1]]}).encode(), "3x3"),
        (json.dumps({**GOOD, "matrix": np.zeros((3, 3)).tolist()}).encode(), "singular"),
        (
            json.dumps({**GOOD, "matrix": [[float("nan"), 0, 0], [0, 1, 0], [0, 0, 1]]}).encode(),
            r"matrix contains a non-finite value \(\[0\]\[0\] = nan\)",
        ),
        (json.dumps({**GOOD, "fixed_size": [0, 5]}).encode(), "fixed_size"),
        (json.dumps({**GOOD, "model": "quadratic"}).encode(), "unknown"),
        (json.dumps({**GOOD, "direction": "sideways"}).encode(), "direction"),
    ],
)
def test_a_bad_file_gives_one_error_naming_it(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(RegisterError, match=message) as info:
        Transform.load(path)
    assert str(path) in str(info.value)


def test_a_missing_file_is_named():
    with pytest.raises(RegisterError, match=r"missing\.json: transform file not found"):
        Transform.load("missing.json")


# ------------------------------------------------------------------ points and the inverse


def test_inverse_points_undo_map_points(transform):
    xm = probe()
    back = transform.inverse_points(transform.map_points(xm))
    tol = 1e-9 if transform.local is None else 1e-4
    np.testing.assert_allclose(back, xm, atol=tol)


def test_the_inverse_maps_the_other_way_and_swaps_the_sizes(transform):
    inverse = transform.inverse()
    assert inverse.fixed_size == transform.moving_size and inverse.moving_size == transform.fixed_size
    xf = probe(seed=4)
    np.testing.assert_allclose(inverse.map_points(xf), transform.inverse_points(xf), atol=1e-9)
    np.testing.assert_allclose(inverse.inverse_points(xf), transform.map_points(xf), atol=1e-9)
    twice = inverse.inverse()
    np.testing.assert_allclose(twice.map_points(xf), transform.map_points(xf), atol=1e-9)
    assert (inverse.local is None) == (transform.local is None)  # global inverses are matrices


def test_the_numeric_inverse_converges_for_a_strong_field():
    """Gradient 0.6: fixed-point steps alone gain a factor 0.6 a step; Newton's method takes over."""
    warp = spline(np.eye(3), lambda q: 0.6 * (q - 250) + 3 * np.sin(q / 50))
    t = Transform(np.eye(3), "affine", SIZE, SIZE, warp)
    xm = probe(2000)
    back = t.inverse_points(t.map_points(xm))
    assert np.isfinite(back).all()
    np.testing.assert_allclose(back, xm, atol=1e-4)


def test_registration_transform_is_the_registrations_mapping(registration):
    t = registration.transform
    np.testing.assert_array_equal(t.matrix, registration.matrix)
    np.testing.assert_allclose(t.map_points(probe()), registration.map_points(probe()), atol=1e-12)
    assert registration.transform_dict() == t.to_dict()


# ------------------------------------------------------------------ warping


def test_warp_is_warp_moving(camera, registration):
    moving = make_moving(camera, KNOWN)
    np.testing.assert_array_equal(registration.transform.warp(moving), warp_moving(moving, registration))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16, np.float32, np.float64])
def test_warp_keeps_dtype_and_any_number_of_channels(camera, transform, dtype):
    """Seven channels, each warped as it would be alone (OpenCV resamples at most 4 at once exactly)."""
    bands = np.stack([np.roll(camera, 13 * c, axis=1) for c in range(7)], axis=2).astype(dtype)
    out = transform.warp(bands)
    assert out.dtype == dtype and out.shape == (*transform.fixed_size, 7)
    tol = 1e-3 if np.dtype(dtype).kind == "f" else 1  # OpenCV's 1- and 3-channel paths round apart
    for c in (0, 4, 6):
        alone = transform.warp(bands[:, :, c])
        np.testing.assert_allclose(out[:, :, c].astype(np.float64), alone.astype(np.float64), atol=tol)


def test_warp_onto_a_shifted_and_a_coarser_grid(camera, transform):
    full = transform.warp(camera.astype(np.float32))
    shift = np.array([[1.0, 0, 30], [0, 1, 20], [0, 0, 1]])
    shifted = transform.warp(camera.astype(np.float32), (300, 400), shift)
    diff = np.abs(shifted - full[20:320, 30:430])
    if transform.local is None:
        assert diff.max() < 0.05
    else:  # the inverse grid's points lie elsewhere: its bilinear interpolation differs a little
        assert np.median(diff) < 0.1 and np.percentile(diff, 99) < 3
    coarse = np.linalg.inv(resize_matrix_xy(0.5))  # output pixel p is fixed point (p + 0.5) * 2 - 0.5
    half = transform.warp(camera.astype(np.float32), (200, 250), coarse)
    expected = cv2.resize(cv2.GaussianBlur(full, (0, 0), 0.1), (250, 200), interpolation=cv2.INTER_LINEAR)
    inner = (slice(20, -20), slice(20, -20))
    assert np.median(np.abs(half - expected)[inner]) < 8


def test_an_inverted_spline_warps_back(camera):
    t = Transform(KNOWN, "affine", (512, 512), (512, 512), spline())
    there = t.warp(camera.astype(np.float32))
    back = t.inverse().warp(there)
    inner = (slice(80, -80), slice(80, -80))
    assert np.median(np.abs(back - camera)[inner]) < 6  # twice bilinear on a sharp photograph


def test_warp_refuses_what_it_cannot_keep(transform):
    with pytest.raises(RegisterError, match="int32"):
        transform.warp(np.zeros((10, 10), np.int32))
    with pytest.raises(RegisterError, match="shape"):
        transform.warp(np.zeros((10,), np.uint8))


# ------------------------------------------------------------------ rescaling


@pytest.mark.parametrize("factors", [(0.25, 0.25), (2.0, 0.5), ((0.5, 0.25), (3.0, 1.5))])
def test_rescaled_is_the_same_mapping_between_resized_images(transform, factors):
    moving, fixed = factors
    small = transform.rescaled(moving, fixed)
    xm = probe()
    expected = transform_points(resize_matrix_xy(fixed), transform.map_points(xm))
    np.testing.assert_allclose(
        small.map_points(transform_points(resize_matrix_xy(moving), xm)), expected, atol=1e-9
    )
    xf = probe(seed=7)
    expected = transform_points(resize_matrix_xy(moving), transform.inverse_points(xf))
    tol = 1e-9 if transform.local is None else 1e-4
    np.testing.assert_allclose(
        small.inverse_points(transform_points(resize_matrix_xy(fixed), xf)), expected, atol=tol
    )


def test_rescaling_round_trips(transform, tmp_path):
    back = transform.rescaled((0.3, 0.2), 4.0).rescaled((1 / 0.3, 1 / 0.2), 0.25)
    np.testing.assert_allclose(back.matrix, transform.matrix, atol=1e-9)
    np.testing.assert_allclose(back.map_points(probe()), transform.map_points(probe()), atol=1e-9)
    assert back.fixed_size == transform.fixed_size and back.moving_size == transform.moving_size
    anisotropic = transform.rescaled((0.5, 0.25), (2.0, 3.0))
    anisotropic.save(tmp_path / "a.json")
    np.testing.assert_allclose(
        Transform.load(tmp_path / "a.json").map_points(probe()), anisotropic.map_points(probe()), atol=1e-9
    )


def test_an_inverted_spline_rescales(transform):
    inverse = transform.inverse()
    a = inverse.rescaled(0.5, 2.0)
    b = transform.rescaled(2.0, 0.5).inverse()
    np.testing.assert_allclose(a.map_points(probe()), b.map_points(probe()), atol=1e-6)


def test_rescaled_to_takes_sizes():
    t = Transform(KNOWN, "affine", (100, 200), (120, 160))
    big = t.rescaled_to((480, 640), (400, 800))
    assert big.moving_size == (480, 640) and big.fixed_size == (400, 800)
    np.testing.assert_allclose(big.matrix, t.rescaled(4.0, 4.0).matrix, atol=1e-12)
    with pytest.raises(RegisterError, match="factor"):
        t.rescaled(0.0, 1.0)


def test_a_transform_found_at_quarter_scale_lands_on_the_full_scale_truth(camera):
    """Registered on images reduced to 25 %, rescaled to full size: within 1 px of the full-size truth."""
    fixed = cv2.resize(camera, (1024, 1024), interpolation=cv2.INTER_CUBIC)
    truth = resize_matrix_xy(2.0) @ KNOWN @ np.linalg.inv(resize_matrix_xy(2.0))
    moving = make_moving(fixed, truth)
    small = [cv2.resize(im, (256, 256), interpolation=cv2.INTER_AREA) for im in (fixed, moving)]
    found = register.register(*small).transform
    full = found.rescaled(4.0, 4.0)
    assert full.fixed_size == (1024, 1024)
    assert corner_error(full.matrix, truth, (1024, 1024)) < 1.0
    warped = full.warp(moving)
    inside = full.warp(np.full_like(moving, 255)) == 255
    inside = cv2.erode(inside.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0
    assert np.median(np.abs(warped.astype(int) - fixed)[inside]) < 4


def test_a_local_registration_has_its_transform(camera):
    fit = LocalFit(spline(), "test")
    base = register.register(camera, camera, RegisterConfig(local="off"))
    result = dataclasses.replace(base, matrix=KNOWN, local=fit)
    t = result.transform
    assert t.local is fit.warp
    np.testing.assert_allclose(t.map_points(probe()), result.map_points(probe()), atol=1e-12)
