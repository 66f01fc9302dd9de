"""Cameras (:mod:`stitch.cameras`): the modes' table, OpenCV's matches, wave correction and the
reprojection error on known cameras."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest

from stitch.cameras import MODES, matches_info, reprojection_error, wave_correct
from stitch.types import PairFit
from stitch.warp import SURFACES


@pytest.mark.parametrize("name", list(MODES))
def test_every_mode_names_opencv_classes_and_a_surface(name: str) -> None:
    mode = MODES[name]
    assert mode.model in ("homography", "affine") and mode.warper in SURFACES
    assert callable(getattr(cv2.detail, mode.estimator)) and callable(getattr(cv2.detail, mode.adjuster))


def camera(focal: float, yaw: float) -> cv2.detail.CameraParams:
    cam = cv2.detail.CameraParams()
    cam.focal, cam.aspect, cam.ppx, cam.ppy = focal, 1.0, 100.0, 75.0
    cam.R = cv2.Rodrigues(np.float64([0.0, yaw, 0.0]))[0].astype(np.float32)
    return cam


def features(xy: np.ndarray) -> Any:
    """What the reprojection error reads of ``ahfd.types.Features``: the keypoints."""
    return SimpleNamespace(xy=xy.astype(np.float32))


def test_reprojection_error_known_answer() -> None:
    """Points of image 0 mapped through two known cameras: 0 px with the truth, 2 px with image 1's
    points all shifted by (2, 0); unconfident pairs are left out."""
    cams = [camera(300.0, 0.0), camera(300.0, 0.2)]
    xy = np.float64([[20, 30], [150, 40], [90, 120], [180, 140]])
    hom = cams[1].K() @ np.linalg.inv(cams[1].R.astype(np.float64)) @ cams[0].R @ np.linalg.inv(cams[0].K())
    mapped = cv2.perspectiveTransform(xy[None], hom)[0]
    index = np.arange(4, dtype=np.int32)
    pair = PairFit(0, 1, hom, index, index, 4, 2.0)
    feats = [features(xy), features(mapped)]
    mode = MODES["panorama"]
    assert reprojection_error(cams, feats, [0, 1], [pair], mode, 1.0) == pytest.approx(0.0, abs=1e-3)
    shifted = [features(xy), features(mapped + np.array([2.0, 0.0]))]
    assert reprojection_error(cams, shifted, [0, 1], [pair], mode, 1.0) == pytest.approx(2.0, abs=1e-3)
    assert np.isnan(reprojection_error(cams, feats, [0, 1], [pair], mode, 3.0))


def test_matches_info_holds_both_directions_of_confident_pairs() -> None:
    index = np.arange(3, dtype=np.int32)
    hom = np.float64([[1, 0, 5], [0, 1, -2], [0, 0, 1]])
    fits = [PairFit(0, 1, hom, index, index + 1, 9, 2.0), PairFit(1, 2, hom, index, index, 9, 0.5)]
    infos = matches_info([0, 1, 2], fits, 1.0)
    assert len(infos) == 9 and infos[0 * 3 + 1].confidence == 2.0
    np.testing.assert_allclose(infos[1 * 3 + 0].H @ infos[0 * 3 + 1].H, np.eye(3), atol=1e-12)
    assert [(m.queryIdx, m.trainIdx) for m in infos[1 * 3 + 0].matches] == [(1, 0), (2, 1), (3, 2)]
    assert not infos[1 * 3 + 2].matches and infos[1 * 3 + 2].confidence == 0  # unconfident: empty


def test_wave_correction_levels_a_rolled_panorama_and_skips_scans() -> None:
    cams = [camera(300.0, yaw) for yaw in (-0.3, 0.0, 0.3)]
    roll = cv2.Rodrigues(np.float64([0.0, 0.0, 0.2]))[0].astype(np.float32)
    for cam in cams:
        cam.R = roll @ cam.R
    untouched = [np.copy(c.R) for c in cams]
    assert all(
        np.array_equal(c.R, r)
        for c, r in zip(wave_correct(cams, MODES["scans"], "affine"), untouched, strict=True)
    )
    levelled = wave_correct(cams, MODES["panorama"], "spherical")
    ups = np.array([c.R[:, 1] for c in levelled])  # each camera's y axis in the panorama's frame
    assert np.abs(ups - ups[0]).max() < 1e-3
