"""Mutual-information refinement recovers a known affine under a non-monotonic intensity change,
and under a camera's shading shared by both images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from register_cases import corner_error, fundus_pair, make_moving

from register.intensity import _affine, _params, refine_mi
from register.represent import content_mask, flat_field

SMALL = np.array([[0.99, -0.07, 9.0], [0.06, 1.01, -7.0], [0.0, 0.0, 1.0]])


def test_parameters_round_trip():
    centre = np.array([50.0, 40.0])
    p = np.array([3.0, 4.0, 10.0, 5.0, -5.0, 7.0])
    assert np.allclose(_params(_affine(p, centre, 60.0), centre, 60.0), p)


def test_mi_recovers_affine_across_a_non_monotonic_intensity_map(camera):
    fixed = cv2.GaussianBlur(camera, (0, 0), 1.5)
    lut = (127.5 + 127.5 * np.sin(np.arange(256) / 30.0)).astype(np.uint8)  # not invertible: no NCC, no ECC
    moving = cv2.LUT(make_moving(fixed, SMALL), lut)
    full = np.full(fixed.shape, 255, np.uint8)
    start_error = corner_error(np.eye(3), SMALL, fixed.shape)
    m, mi = refine_mi(fixed, moving, full, full, np.eye(3))
    assert mi > 0.3
    assert corner_error(m, SMALL, fixed.shape) < 0.1 * start_error
    assert corner_error(m, SMALL, fixed.shape) < 3.0


def test_degenerate_start_is_returned_with_zero_mi(camera):
    full = np.full(camera.shape, 255, np.uint8)
    _, mi = refine_mi(camera, camera, full, full, np.diag([0.0, 0.0, 1.0]))
    assert mi == 0.0


@pytest.mark.parametrize("shift", [(25.1, 33.0), (-36.7, -38.7), (28.6, -37.3)])
def test_mi_follows_the_content_not_the_camera_shading(retina, shift):
    """Two cuts of one fundus, ``shift`` px apart, under the same camera shading (aligned at the
    identity), one through a non-monotonic tone curve: refined from 8.5 px off, MI finds the cuts'
    shift. On the raw grey levels it was drawn 43-56 px away, towards the identity."""
    fixed, moving, truth = fundus_pair(retina, shift)
    start = truth.copy()
    start[:2, 2] += (6.0, -6.0)
    m, _ = refine_mi(fixed, moving, content_mask(fixed), content_mask(moving), start)
    assert corner_error(m, truth, fixed.shape) < 1.0


def _disc(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Distance from the image centre, and a disc mask (uint8) of 0.45 of the shorter side."""
    h, w = shape
    yy, xx = np.mgrid[:h, :w].astype(np.float32)
    d = np.hypot(xx - w / 2, yy - h / 2)
    return d, (d < 0.45 * min(h, w)).astype(np.uint8) * 255


def test_flat_field_removes_a_smooth_shading(camera):
    """Texture with and without a smooth shading added flatten alike (inside a disc on black)."""
    d, disc = _disc(camera.shape)
    r = d / (0.45 * min(camera.shape))
    texture = 0.5 * camera.astype(np.float32) * (disc > 0)
    shaded = np.clip(texture + (100 - 80 * r**2) * (disc > 0), 0, 255)
    a = flat_field(texture.astype(np.uint8), disc, 8.0)
    b = flat_field(shaded.astype(np.uint8), disc, 8.0)
    inside = disc > 0

    def ncc(u: np.ndarray, v: np.ndarray) -> float:
        return float(np.corrcoef(u[inside].astype(np.float64), v[inside].astype(np.float64))[0, 1])

    assert ncc(texture, shaded) < 0.9
    assert ncc(a, b) > 0.97


def test_flat_field_leaves_no_rim_at_the_content_border(camera):
    """The black outside the content does not enter the local mean: the content's border does not
    come out brighter than its inside (a rim the same in every image of a camera). A plain
    Gaussian mean puts the border's median more than 100 levels above the inside's."""
    d, disc = _disc(camera.shape)
    radius = 0.45 * min(camera.shape)
    flat = flat_field(((0.5 * camera.astype(np.float32) + 60) * (disc > 0)).astype(np.uint8), disc, 8.0)
    band = flat[(d < radius) & (d > radius - 4)].astype(np.float64)
    core = flat[d < radius - 20].astype(np.float64)
    q1, q3 = np.percentile(core, [25, 75])
    assert abs(np.median(band) - np.median(core)) < 0.25 * (q3 - q1)


def test_flat_field_keeps_uniform_content_uniform(camera):
    """Uniform content (a blank disc) flattens to one level: the rounding of its local mean is not
    stretched into noise, and mutual information finds nothing in it (the mask inside the content's
    edge, as :func:`register.represent.content_mask` erodes it)."""
    d, disc = _disc(camera.shape)
    blank = ((disc > 0) * 120).astype(np.uint8)
    flat = flat_field(blank, disc, 8.0)
    assert np.ptp(flat[disc > 0]) == 0
    inner = ((d < 0.45 * min(camera.shape) - 8) * 255).astype(np.uint8)
    _, mi = refine_mi(blank, blank, inner, inner, np.eye(3))
    assert mi == pytest.approx(0.0, abs=1e-6)
