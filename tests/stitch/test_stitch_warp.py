"""Projection on a coarse grid (:func:`stitch.pipeline.coarse_maps`) against OpenCV's exact maps."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import skimage.data

from stitch.pipeline import MAP_STEP, coarse_maps, project


def camera(yaw: float, focal: float, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Camera matrix and rotation (float32) of a camera turned by ``yaw`` radians."""
    w, h = size
    kmat = np.float32([[focal, 0, w / 2], [0, focal, h / 2], [0, 0, 1]])
    rot, _ = cv2.Rodrigues(np.float64([0.05, yaw, 0.02]))
    return kmat, rot.astype(np.float32)


@pytest.mark.parametrize("surface", ["spherical", "cylindrical", "plane"])
def test_coarse_maps_match_exact_maps(surface: str) -> None:
    size, focal = (1500, 1000), 1400.0
    kmat, rot = camera(0.4, focal, size)
    warper = cv2.PyRotationWarper(surface, focal)
    roi, xmap, ymap = warper.buildMaps(size, kmat, rot)
    maps = coarse_maps(warper, cv2.PyRotationWarper(surface, focal / MAP_STEP), size, kmat, rot)
    assert maps.corner == (roi[0], roi[1]) and maps.size == (xmap.shape[1], xmap.shape[0])
    assert maps.affine() is None
    xs, ys = maps.full()
    inside = (xmap >= 0) & (xmap <= size[0] - 1) & (ymap >= 0) & (ymap <= size[1] - 1)
    assert np.hypot(xs - xmap, ys - ymap)[inside].max() < 0.01


def test_affine_surface_is_warped_without_maps() -> None:
    image = cv2.resize(cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR), (1200, 900))
    affine = np.float32([[0.98, -0.17, 40], [0.17, 0.98, -25], [0, 0, 1]])  # rotation and shift
    kmat = np.eye(3, dtype=np.float32)
    warper = cv2.PyRotationWarper("affine", 1.0)
    coarse = cv2.PyRotationWarper("affine", 1.0 / MAP_STEP)
    maps = coarse_maps(warper, coarse, (1200, 900), kmat, affine)
    assert maps.affine() is not None
    corner, warped, mask = project(warper, image, kmat, affine, coarse)
    roi, xmap, ymap = warper.buildMaps((1200, 900), kmat, affine)
    exact = cv2.remap(image, xmap, ymap, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    inside = cv2.erode(mask, np.ones((3, 3), np.uint8)) > 0
    assert corner == (roi[0], roi[1]) and warped.shape == exact.shape
    assert np.abs(warped.astype(int) - exact)[inside].max() <= 1
