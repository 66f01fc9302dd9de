"""Mutual-information refinement recovers a known affine under a non-monotonic intensity change."""

from __future__ import annotations

import cv2
import numpy as np
from register_cases import corner_error, make_moving

from register.intensity import _affine, _params, refine_mi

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
