"""The compiled kernels against the OpenCV operations they stand in for, and how they load."""

import os
import subprocess
import sys
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from ahfd._kernels import corners, describe, hessian, jit

ROOT = Path(__file__).resolve().parents[2]


def test_phase_matches_cv2_phase(rng):
    x = rng.normal(size=2000).astype(np.float32)
    y = rng.normal(size=2000).astype(np.float32)
    x[:4], y[:4] = [0, 1, 0, -1], [1, 0, -1, 0]  # the axes
    expected = cv2.phase(x[None], y[None], angleInDegrees=True)[0]
    got = np.array([describe._phase_degrees(b, a) for a, b in zip(x, y, strict=True)], np.float32)
    np.testing.assert_allclose(got, expected, atol=1e-3)


def _sample_scratch(m):
    return np.empty(m, np.float32), np.empty(m, np.float32), np.empty(m, np.int32)


@pytest.mark.parametrize("angle", [0.0, 30.0, 135.0, 271.0])
@pytest.mark.parametrize("centre", [(40.3, 30.7), (2.2, 3.9), (77.5, 58.1)], ids=["inside", "corner", "edge"])
def test_grid_samples_equal_cv2_remap(rng, angle, centre):
    image = rng.random((60, 80), dtype=np.float32)
    grid = (np.arange(22) - 10.5).astype(np.float32)
    s, theta = np.float32(1.7), np.radians(angle)
    cos_a, sin_a = np.float32(np.cos(theta)), np.float32(np.sin(theta))
    got = np.empty((22, 22), np.float32)
    x, y = np.float32(centre[0]), np.float32(centre[1])
    describe._sample_grid(
        image, x, y, s, cos_a, sin_a, np.float32(1), np.float32(1), grid, got, *_sample_scratch(22)
    )
    u, v = np.meshgrid(grid, grid)  # u along columns j, v along rows i
    px = (x + s * (cos_a * u - sin_a * v)).astype(np.float32)
    py = (y + s * (sin_a * u + cos_a * v)).astype(np.float32)
    expected = cv2.remap(image, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_layer_extrema_finds_an_isolated_peak_and_respects_the_neighbour_layers():
    layers = np.zeros((3, 20, 20), np.float32)
    layers[1, 8, 11] = 1.0
    layers[1, 8, 10] = layers[1, 8, 12] = layers[1, 7, 11] = layers[1, 9, 11] = 0.5
    layers[0, 8, 11] = layers[2, 8, 11] = 0.5
    x, y, scale, response = hessian.layer_extrema(*layers, np.float32(0.1), 2, 1, 1.0, 15.0, 21.0)
    np.testing.assert_allclose([x[0], y[0]], [11, 8])  # symmetric: the vertex is the pixel
    assert scale[0] == pytest.approx(1.2 / 9.0 * 15.0, rel=1e-6) and response[0] == pytest.approx(1.0)
    layers[2, 7, 12] = 1.5  # a larger neighbour in the layer above
    assert hessian.layer_extrema(*layers, np.float32(0.1), 2, 1, 1.0, 15.0, 21.0)[0].size == 0


def test_layer_extrema_of_an_empty_layer_is_empty():
    layers = np.zeros((3, 16, 16), np.float32)
    out = hessian.layer_extrema(*layers, np.float32(1e-6), 2, 1, 1.0, 9.0, 15.0)
    assert all(a.shape == (0,) and a.dtype == np.float32 for a in out)


def test_integral_equals_cv2_integral(rng):
    image = rng.integers(0, 256, (37, 53)).astype(np.uint8)
    got = hessian.integral_u32(image, np.empty((38, 54), np.uint32))
    np.testing.assert_array_equal(got, cv2.integral(image, sdepth=cv2.CV_64F))


def test_hessian_box_sums_stay_exact_when_the_integral_wraps(rng):
    from ahfd.hessian import hessian_response

    # 300 x 300 pixels near 65535 sum to about 5.5e9 > 2**32: the uint32 integral wraps.
    image = rng.integers(60000, 65536, (300, 300)).astype(np.uint16)
    assert image.astype(np.int64).sum() > 2**32
    wrapped = hessian_response(image, 15, unit=65535.0)
    exact = hessian_response(image.astype(np.float64) / 65535.0, 15)  # float64 integral
    np.testing.assert_allclose(wrapped, exact, rtol=0, atol=1e-6 * np.abs(exact).max())


@pytest.mark.parametrize("shape", [(1, 1), (1, 20), (20, 1), (2, 2), (3, 17), (16, 5), (61, 80)])
def test_harris_equals_cv2_corner_harris(rng, shape):
    image = cv2.GaussianBlur(rng.integers(0, 256, shape).astype(np.uint8), (0, 0), 0.8)
    expected = cv2.cornerHarris(image, blockSize=3, ksize=3, k=0.04)
    got = np.full(shape, np.nan, np.float32)
    corners.harris_response(image, 0.04, got)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-5 * np.abs(expected).max())


# In a fresh process: the just-in-time kernels load by stage and without scipy.linalg, and
# numba's linear algebra still works after them.
_FRESH_PROCESS = """
import sys
import numpy as np
import ahfd
assert "numba" not in sys.modules
from ahfd._kernels.corners import harris_response
out = np.empty((20, 20), np.float32)
harris_response(np.zeros((20, 20), np.uint8), 0.04, out)
loaded = sorted(m for m in sys.modules if m.startswith("ahfd._kernels."))
assert loaded == ["ahfd._kernels.compiled", "ahfd._kernels.corners", "ahfd._kernels.jit"], loaded
assert "scipy.linalg" not in sys.modules
assert not [f for f in sys.meta_path if type(f).__name__ == "_HideScipyLinalg"]
import numba
@numba.njit
def dot(a, b):
    return np.dot(a, b)
assert dot(np.ones(3), np.ones(3)) == 3.0 and "scipy.linalg" in sys.modules
print("ok")
"""


def _fresh_process(script: str) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    run = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    return run.stdout.strip()


def test_kernels_load_by_stage_without_scipy_linalg_and_leave_numba_whole():
    assert _fresh_process(_FRESH_PROCESS) == "ok"


def test_scipy_linalg_is_hidden_from_the_starting_thread_only():
    hide = jit._HideScipyLinalg()
    with pytest.raises(ModuleNotFoundError):
        hide.find_spec("scipy.linalg.cython_blas")
    assert hide.find_spec("scipy.spatial") is None and hide.find_spec("numpy") is None
    other: list[object] = []
    thread = threading.Thread(target=lambda: other.append(hide.find_spec("scipy.linalg")))
    thread.start()
    thread.join()
    assert other == [None]
