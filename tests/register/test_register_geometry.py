"""Known answers of the shared geometry: points through transforms, resizing, corners."""

from __future__ import annotations

import cv2
import numpy as np

from register.geometry import corner_distance, corners, resize_matrix, transform_points


def test_transform_points_applies_the_projective_division():
    h = np.array([[2.0, 0.0, 1.0], [0.0, 1.0, -1.0], [0.0, 0.01, 1.0]])
    xy = np.array([[0.0, 0.0], [10.0, 100.0]])
    expected = np.array([[1.0, -1.0], [21.0 / 2.0, 99.0 / 2.0]])
    np.testing.assert_allclose(transform_points(h, xy), expected, atol=1e-12)
    assert transform_points(h, np.zeros((0, 2))).shape == (0, 2)


def test_resize_matrix_follows_opencv_pixel_centres():
    # A single bright pixel at (x, y) = (6, 10) lands, after halving, where the matrix says.
    image = np.zeros((40, 40), np.float32)
    image[10, 6] = image[10, 7] = image[11, 6] = image[11, 7] = 1.0  # a 2x2 block: one pixel at half size
    half = cv2.resize(image, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    y, x = np.unravel_index(np.argmax(half), half.shape)
    centre = transform_points(resize_matrix(0.5), [[6.5, 10.5]])[0]
    np.testing.assert_allclose(centre, [x, y], atol=1e-12)
    np.testing.assert_allclose(resize_matrix(1.0), np.eye(3))


def test_corners_are_the_corner_pixel_centres_clockwise():
    np.testing.assert_array_equal(corners((3, 5)), [[0, 0], [4, 0], [4, 2], [0, 2]])


def test_corner_distance_is_the_farthest_corner_apart():
    shape = (101, 201)  # corners (0, 0), (200, 0), (200, 100), (0, 100)
    shift = np.array([[1.0, 0.0, 3.0], [0.0, 1.0, 4.0], [0.0, 0.0, 1.0]])
    assert np.isclose(corner_distance(np.eye(3), shift, shape), 5.0)
    # Scaling about the top left moves the bottom right corner farthest: 0.1 x its distance.
    scale = np.diag([1.1, 1.1, 1.0])
    assert np.isclose(corner_distance(np.eye(3), scale, shape), 0.1 * np.hypot(200, 100))
    assert corner_distance(shift, shift, shape) == 0.0
