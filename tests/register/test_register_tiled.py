"""register.tiled: the moving image warped tile by tile equals the in-memory warp."""

from __future__ import annotations

import math
import pickle

import cv2
import numpy as np
import pytest
from pyramid_stub import array_pyramid
from skimage import data

from register import RegisterError, Transform
from register.local_models.tps import ThinPlateSpline
from register.tiled import warp_tiled, warp_window, window_transform

#: A homography moving -> fixed: a few degrees of rotation, a scale, a perspective tilt.
H = np.array([[1.02, 0.05, -14.0], [-0.04, 0.99, 9.0], [2e-5, -1e-5, 1.0]])


def _image(shape: tuple[int, int], channels: int = 1, dtype: type = np.uint8) -> np.ndarray:
    base = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    image = cv2.resize(base, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    if channels == 1:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    elif channels == 4:
        image = np.dstack([image, image[:, :, 1]])
    if dtype == np.uint16:
        return image.astype(np.uint16) * 257
    if dtype == np.float32:
        return image.astype(np.float32) / 255.0
    return image


def _spline(fixed_size: tuple[int, int], matrix: np.ndarray = H) -> Transform:
    """A smooth field of a few pixels on top of ``matrix``."""
    h, w = fixed_size
    gy, gx = np.mgrid[0:h:40, 0:w:40].astype(np.float64)
    q = np.c_[gx.ravel(), gy.ravel()]
    r = np.c_[4 * np.sin(q[:, 1] / h * 2 * math.pi), 3 * np.cos(q[:, 0] / w * 3 * math.pi)]
    spline = ThinPlateSpline.fit(matrix, q, r, 1.0, math.hypot(h, w) / 100, None)
    return Transform(matrix, "homography", fixed_size, fixed_size, spline)


def _tiled(tiles, shape: tuple[int, int], tile: int) -> np.ndarray:
    parts = [
        [tiles((y, y + tile, x, x + tile)) for x in range(0, shape[1], tile)]
        for y in range(0, shape[0], tile)
    ]
    return np.concatenate([np.concatenate(row, axis=1) for row in parts], axis=0)


def _levels_apart(a: np.ndarray, b: np.ndarray, scale: float = 1.0) -> float:
    """The largest difference of two images of one shape and dtype, in grey levels of ``scale``."""
    assert a.shape == b.shape and a.dtype == b.dtype
    return float(np.abs(a.astype(np.float64) - b.astype(np.float64)).max() / scale)


@pytest.mark.parametrize("kind", ["global", "spline"])
@pytest.mark.parametrize("channels", [1, 3, 4])
def test_tiles_equal_the_whole_warp(kind: str, channels: int) -> None:
    shape = (301, 457)  # odd sizes: the last tiles are partial
    moving = _image(shape, channels)
    t = Transform(H, "homography", shape, shape) if kind == "global" else _spline(shape)
    whole = t.warp(moving)
    tiles = warp_tiled(array_pyramid(moving, min_side=64), t, tile=64)
    tiled = _tiled(tiles, shape, 100)  # windows of 100 computed in blocks of 64
    assert tiled.shape == whole.shape
    assert _levels_apart(tiled, whole) <= 1.0
    assert np.count_nonzero(whole == 0) > 0  # part of each output lies outside the moving image


@pytest.mark.parametrize("dtype", [np.uint16, np.float32])
def test_dtypes_are_kept(dtype: type) -> None:
    shape = (200, 260)
    moving = _image(shape, 1, dtype)
    t = _spline(shape)
    tiles = warp_tiled(array_pyramid(moving, min_side=64), t)
    tiled = _tiled(tiles, shape, 128)
    whole = t.warp(moving)
    assert tiled.dtype == np.dtype(dtype)
    assert _levels_apart(tiled, whole, 257.0 if dtype == np.uint16 else 1 / 255) <= 1.0


def test_a_window_outside_is_zero_and_a_window_past_the_edge_is_clipped() -> None:
    shape = (200, 260)
    moving = _image(shape)
    far = Transform(np.array([[1.0, 0, 5000], [0, 1, 0], [0, 0, 1]]), "translation", shape, shape)
    tiles = warp_tiled(array_pyramid(moving, min_side=64), far)
    assert not tiles((0, 64, 0, 64)).any()
    near = warp_tiled(array_pyramid(moving, min_side=64), _spline(shape))
    assert near((150, 400, 200, 400)).shape == (50, 60)


def test_output_grid_other_than_the_fixed_one() -> None:
    shape = (240, 320)
    moving = _image(shape)
    to_fixed = np.array([[2.0, 0, 0.5], [0, 2.0, 0.5], [0, 0, 1]])  # half resolution
    for t in (Transform(H, "homography", shape, shape), _spline(shape)):
        whole = t.warp(moving, (120, 160), to_fixed)
        tiles = warp_tiled(array_pyramid(moving, min_side=64), t, (120, 160), 48, to_fixed)
        assert _levels_apart(_tiled(tiles, (120, 160), 48), whole) <= 1.0


def test_window_transform_maps_window_pixels_as_the_whole() -> None:
    t = _spline((300, 400))
    w = window_transform(t, (37, 21), (50, 60))
    p = np.array([[3.0, 4.0], [40.5, 22.25]])
    np.testing.assert_allclose(w.map_points(p), t.map_points(p + np.array([37.0, 21.0])), atol=1e-9)


def test_tile_function_pickles_and_runs_on_a_local_cluster() -> None:
    distributed = pytest.importorskip("distributed")
    shape = (200, 230)
    moving = _image(shape)
    t = _spline(shape)
    tiles = warp_tiled(array_pyramid(moving, min_side=64), t, tile=64)
    windows = [(y, y + 64, x, x + 64) for y in range(0, shape[0], 64) for x in range(0, shape[1], 64)]
    assert pickle.loads(pickle.dumps(tiles))(windows[0]).shape == (64, 64)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        futures = client.map(tiles, windows)
        parts = client.gather(futures)
    out = np.zeros(shape, np.uint8)
    for (y0, y1, x0, x1), part in zip(windows, parts, strict=True):
        out[y0:y1, x0:x1] = part
    assert _levels_apart(out, t.warp(moving)) <= 1.0


def test_bad_inputs_are_refused() -> None:
    moving = array_pyramid(_image((100, 120)), min_side=32)
    with pytest.raises(RegisterError, match="level 0"):
        warp_tiled(moving, Transform(H, "homography", (100, 120), (90, 120)))
    with pytest.raises(RegisterError, match="tile"):
        warp_tiled(moving, Transform(H, "homography", (100, 120), (100, 120)), tile=0)


@pytest.mark.parametrize("kind", ["global", "spline"])
def test_a_window_on_its_own_equals_the_whole_warp(kind: str) -> None:
    shape = (301, 457)
    moving = _image(shape, 3)
    t = Transform(H, "homography", shape, shape) if kind == "global" else _spline(shape)
    whole = t.warp(moving)
    pyramid = array_pyramid(moving, min_side=64)
    for window in [(0, 97, 0, 130), (200, 301, 390, 457), (37, 180, 111, 300)]:
        y0, y1, x0, x1 = window
        got, want = warp_window(pyramid, t, window), whole[y0:y1, x0:x1]
        if kind == "global":
            assert _levels_apart(got, want) <= 1.0
        else:  # the window's own inverse grid: within about 0.01 px of the whole one's
            apart = np.abs(got.astype(np.int32) - want)
            assert apart.max() <= 3 and np.mean(apart > 1) < 1e-3
    assert pyramid.largest_read[0] < 0.5 * shape[0] * shape[1]
