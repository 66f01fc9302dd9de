"""Warping (:mod:`stitch.warp`): every entry of ``SURFACES`` round-trips, projection on a coarse
grid (:func:`stitch.warp.coarse_maps`) against OpenCV's exact maps, the canvas guard."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import skimage.data

from stitch import StitchConfig, Stitcher, StitchError
from stitch.warp import MAP_STEP, SURFACES, coarse_maps, project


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


def gradient(h: int, w: int) -> np.ndarray:
    """A smooth BGR image: blue along x, green along y."""
    y, x = np.mgrid[0:h, 0:w]
    return cv2.merge(
        [
            (x * 255 // (w - 1)).astype(np.uint8),
            (y * 255 // (h - 1)).astype(np.uint8),
            np.full((h, w), 90, np.uint8),
        ]
    )


@pytest.mark.parametrize("name", list(SURFACES))
def test_every_surface_round_trips(name: str) -> None:
    """Known answer for each surface: a warped pixel's source point warps back onto it, and the
    warped image shows the source's centre where the source's centre lands."""
    surface = SURFACES[name].opencv
    size = (160, 120)
    kmat, rot = camera(0.1, 200.0, size)
    scale = 200.0
    if surface == "affine":  # affine cameras: K the identity, R the map (a rotation: OpenCV's
        # affine warper inverts its 2 x 2 part by transposing it), scale 1
        c, s = np.cos(0.17), np.sin(0.17)
        kmat, rot = np.eye(3, dtype=np.float32), np.float32([[c, -s, 5], [s, c, -3], [0, 0, 1]])
        scale = 1.0
    warper = cv2.PyRotationWarper(surface, scale)
    roi, xmap, ymap = warper.buildMaps(size, kmat, rot)
    inside = np.argwhere((xmap > 10) & (xmap < 150) & (ymap > 10) & (ymap < 110))
    assert len(inside) > 0.2 * 160 * 120
    for v, u in inside[:: len(inside) // 25]:
        back = warper.warpPoint((float(xmap[v, u]), float(ymap[v, u])), kmat, rot)
        assert np.hypot(back[0] - roi[0] - u, back[1] - roi[1] - v) < 0.05
    image = gradient(120, 160)
    corner, warped, mask = project(warper, image, kmat, rot)
    cu, cv = warper.warpPoint((79.5, 59.5), kmat, rot)
    u, v = round(cu) - corner[0], round(cv) - corner[1]
    assert mask[v, u] == 255 and np.abs(warped[v, u].astype(int) - image[60, 80]).max() <= 6


def test_hugins_names_are_opencvs_surfaces() -> None:
    canonical = {k for k, s in SURFACES.items() if s.opencv == k}
    assert {s.opencv for s in SURFACES.values()} == canonical and len(canonical) == 16
    expected = {
        "rectilinear": "plane",
        "equirectangular": "spherical",
        "transverse_mercator": "transverseMercator",
    }
    for alias, surface in expected.items():
        assert StitchConfig(warper=alias).surface == surface
    assert StitchConfig().surface == "spherical" and StitchConfig(mode="scans").surface == "affine"


def test_oversized_canvas_is_refused(crops: list[np.ndarray]) -> None:
    with pytest.raises(StitchError, match=r"image1, image2, image3.*would be"):
        Stitcher(StitchConfig(mode="scans", max_canvas_side=300)).stitch(crops)
