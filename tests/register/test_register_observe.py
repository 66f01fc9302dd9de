"""What a registration shows to a viewer."""

from __future__ import annotations

import numpy as np
import pytest

from register.io import checkerboard
from register.observe import _log_images as log_registration
from tests.observers import ListObserver


def test_log_registration_logs_images_checkerboard_inliers_and_metrics(camera):
    warped = np.roll(camera, 3, axis=1)
    observer = ListObserver()
    fixed_xy, moving_xy = np.float32([[10, 20], [30, 40]]), np.float32([[11, 21], [31, 41]])
    log_registration(observer, camera, warped, warped, (fixed_xy, moving_xy), {"ncc": (0.4, 0.9)})
    logged = observer.by_path()
    assert set(logged) == {
        "fixed",
        "moving",
        "warped",
        "checkerboard",
        "fixed/inliers",
        "moving/inliers",
        "metrics",
        "metrics/ncc/before",
        "metrics/ncc/after",
    }
    np.testing.assert_array_equal(logged["moving/inliers"][1], moving_xy)
    assert logged["metrics/ncc/after"][1] == 0.9 and "0.4 -> 0.9" in logged["metrics"][1]
    board = logged["checkerboard"][1]
    side = camera.shape[1] // 8  # 8 tiles along the longer side
    np.testing.assert_array_equal(board[:side, :side], camera[:side, :side])
    np.testing.assert_array_equal(board[:side, side : 2 * side], warped[:side, side : 2 * side])
    with pytest.raises(ValueError, match="one size"):
        checkerboard(camera, camera[:100])
