"""The largest interior rectangle (:mod:`stitch.crop`) against exhaustive search and known masks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stitch.crop import crop, crop_rectangle, largest_rectangle


def brute_force_area(valid: np.ndarray) -> int:
    """Largest all-True rectangle by trying every one (summed-area table)."""
    rows, cols = valid.shape
    table = np.pad(valid.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    best = 0
    for y0 in range(rows):
        for y1 in range(y0 + 1, rows + 1):
            for x0 in range(cols):
                for x1 in range(x0 + 1, cols + 1):
                    area = (y1 - y0) * (x1 - x0)
                    total = table[y1, x1] - table[y0, x1] - table[y1, x0] + table[y0, x0]
                    if area > best and total == area:
                        best = area
    return best


@pytest.mark.parametrize("seed", range(4))
def test_largest_rectangle_matches_exhaustive_search(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(40):
        valid = rng.random((rng.integers(1, 8), rng.integers(1, 8))) < rng.random()
        x, y, w, h = largest_rectangle(valid)
        assert w * h == brute_force_area(valid)
        assert valid[y : y + h, x : x + w].all()


def test_largest_rectangle_known_answers() -> None:
    assert largest_rectangle(np.zeros((3, 4), bool)) == (0, 0, 0, 0)
    assert largest_rectangle(np.ones((3, 4), bool)) == (0, 0, 4, 3)
    cross = np.zeros((7, 9), bool)
    cross[2:5, :] = True  # 9 x 3 = 27
    cross[:, 3:5] = True  # 2 x 7 = 14
    assert largest_rectangle(cross) == (0, 2, 9, 3)


def test_crop_rectangle_exact_at_full_resolution() -> None:
    """A wide bar crossed by a tall one, 3000 px wide: the bar, to the pixel."""
    mask = np.zeros((2001, 3000), np.uint8)
    mask[500:1500, 101:2901] = 255
    mask[0:2001, 1000:1500] = 255
    assert crop_rectangle(mask) == (101, 500, 2800, 1000)


def test_crop_rectangle_inside_a_tilted_quad() -> None:
    mask = np.zeros((1000, 2000), np.uint8)
    cv2.fillConvexPoly(mask, np.array([[100, 200], [1900, 50], [1950, 900], [50, 950]], np.int32), 255)
    x, y, w, h = crop_rectangle(mask)
    assert (mask[y : y + h, x : x + w] == 255).all() and w * h > 0.8 * 1800 * 700


def test_crop_rectangle_is_inside_mask() -> None:
    mask = np.zeros((100, 200), np.uint8)
    cv2.fillConvexPoly(mask, np.array([[10, 20], [190, 5], [195, 90], [5, 95]], np.int32), 255)
    x, y, w, h = crop_rectangle(mask)
    assert (mask[y : y + h, x : x + w] == 255).all() and w * h > 0.7 * 180 * 70


def test_crop_returns_the_rectangle_and_its_origin() -> None:
    mask = np.zeros((50, 80), np.uint8)
    mask[10:40, 5:70] = 255
    panorama = np.arange(50 * 80 * 3, dtype=np.int64).reshape(50, 80, 3).astype(np.uint16)
    cropped, origin = crop(panorama, mask)
    assert origin == (5, 10) and np.array_equal(cropped, panorama[10:40, 5:70])
    assert cropped.flags.c_contiguous
