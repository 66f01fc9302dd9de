"""Cameras (:mod:`stitch.cameras`): the modes' table, OpenCV's matches, wave correction and the
reprojection error on known cameras."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest

from stitch.cameras import (
    MODES,
    affine_cameras,
    matches_info,
    reprojection_error,
    solve_cameras,
    wave_correct,
)
from stitch.errors import StitchError
from stitch.types import PairFit
from stitch.warp import SURFACES


@pytest.mark.parametrize("name", list(MODES))
def test_every_mode_names_opencv_classes_and_a_surface(name: str) -> None:
    mode = MODES[name]
    assert mode.model in ("homography", "affine") and mode.warper in SURFACES
    if mode.estimator is None:  # one least-squares fit of its own (affine_cameras)
        assert mode.adjuster is None and mode.model == "affine"
    else:
        assert mode.adjuster is not None
        assert callable(getattr(cv2.detail, mode.estimator)) and callable(getattr(cv2.detail, mode.adjuster))


def camera(focal: float, yaw: float) -> cv2.detail.CameraParams:
    cam = cv2.detail.CameraParams()
    cam.focal, cam.aspect, cam.ppx, cam.ppy = focal, 1.0, 100.0, 75.0
    cam.R = cv2.Rodrigues(np.float64([0.0, yaw, 0.0]))[0].astype(np.float32)
    return cam


def features(xy: np.ndarray, size: tuple[int, int] = (0, 0)) -> Any:
    """What the cameras read of ``ahfd.types.Features``: the keypoints and the image's (h, w)."""
    return SimpleNamespace(xy=xy.astype(np.float32), image_size=size)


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


def _similarity(angle_deg: float, scale: float, shift: tuple[float, float]) -> np.ndarray:
    t = np.radians(angle_deg)
    c, s_ = scale * np.cos(t), scale * np.sin(t)
    return np.array([[c, -s_, shift[0]], [s_, c, shift[1]], [0.0, 0.0, 1.0]])


def test_affine_cameras_place_a_chain_of_rotated_scans_exactly() -> None:
    """Four scans, each placed by a known similarity (image -> panorama), matched in a chain
    0-1-2-3 (pairs two and three steps from the best connected image: the order in which the
    pairwise motions compose matters once they rotate). The cameras map the panorama into each
    image, up to one common similarity: every image's corners land where the truth puts them."""
    size = (300, 400)  # (h, w)
    truth = [
        _similarity(0.0, 1.0, (0.0, 0.0)),
        _similarity(3.0, 1.0, (300.0, 10.0)),
        _similarity(-2.0, 1.02, (590.0, -15.0)),
        _similarity(4.0, 0.98, (880.0, 20.0)),
    ]
    rng = np.random.default_rng(0)
    panorama = rng.uniform(-50, 1300, (4000, 2))
    xy = []
    for s_ in truth:  # each image's keypoints: the panorama points it sees
        p = cv2.perspectiveTransform(panorama[None], np.linalg.inv(s_))[0]
        xy.append(p)
    inside = [(p[:, 0] >= 0) & (p[:, 0] < size[1]) & (p[:, 1] >= 0) & (p[:, 1] < size[0]) for p in xy]
    feats = [features(p, size) for p in xy]
    fits = []
    for i in range(3):
        both = np.flatnonzero(inside[i] & inside[i + 1]).astype(np.int32)
        hom = np.linalg.inv(truth[i + 1]) @ truth[i]
        fits.append(PairFit(i, i + 1, hom, both, both, len(both), 2.0))
    cameras = affine_cameras([0, 1, 2, 3], fits, feats, 1.0)
    found = [np.linalg.inv(c.R.astype(np.float64)) for c in cameras]  # image -> panorama
    common = truth[0] @ np.linalg.inv(found[0])  # the gauge: the panorama's frame is free
    box = np.float64([[0, 0], [size[1] - 1, 0], [size[1] - 1, size[0] - 1], [0, size[0] - 1]])[None]
    for f, t in zip(found, truth, strict=True):
        placed, true = cv2.perspectiveTransform(box, common @ f), cv2.perspectiveTransform(box, t)
        error = np.linalg.norm(placed - true, axis=2)
        assert error.max() < 1e-3  # the keypoints are float32
    assert reprojection_error(cameras, feats, [0, 1, 2, 3], fits, MODES["scans"], 1.0) < 1e-3
    # A pair below the confidence threshold does not count: image 3 is then joined to no one.
    weak = [*fits[:2], PairFit(2, 3, fits[2].hom, fits[2].query, fits[2].train, len(fits[2].query), 0.5)]
    with pytest.raises(StitchError, match="not all joined"):
        affine_cameras([0, 1, 2, 3], weak, feats, 1.0)


def test_scans_whose_pairs_contradict_each_other_are_refused() -> None:
    """Matches that no set of similarities reconciles (unrelated points paired up, as a repeated
    pattern matched at the wrong repeats gives) make the least-squares fit shrink the images it
    cannot place; such cameras are refused, naming an image, before they are used."""
    size = (300, 400)
    rng = np.random.default_rng(0)
    feats = [features(rng.uniform(0, 300, (300, 2)), size) for _ in range(3)]
    index = np.arange(300, dtype=np.int32)
    fits = [PairFit(i, j, np.eye(3), index, index, 300, 2.0) for i, j in ((0, 1), (1, 2), (0, 2))]
    cameras = affine_cameras([0, 1, 2], fits, feats, 1.0)
    scales = [1 / np.sqrt(abs(np.linalg.det(c.R[:2, :2]))) for c in cameras]
    assert max(scales) / min(scales) > 10  # the collapse the check is for
    with pytest.raises(StitchError, match=r"scale (a|b|c)\.png by .* contradict each other"):
        solve_cameras(MODES["scans"], [0, 1, 2], fits, feats, ["a.png", "b.png", "c.png"], 1.0)
