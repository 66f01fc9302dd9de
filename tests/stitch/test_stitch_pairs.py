"""Pairwise fits and the match graph (:mod:`stitch.pairs`): which pairs are matched, which
images are dropped and why."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import skimage.data
from stitch_cases import CROP_H, CROP_W

from stitch import StitchConfig, Stitcher, StitchError
from stitch.pairs import ESTIMATORS, candidate_pairs, largest_component
from stitch.types import PairFit


def test_candidate_pairs() -> None:
    assert candidate_pairs(4, None) == [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    assert candidate_pairs(4, 2) == [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3)]


def fit(i: int, j: int, confidence: float, duplicate: bool = False) -> PairFit:
    inliers = np.arange(10, dtype=np.int32)
    return PairFit(i, j, np.eye(3), inliers, inliers, 20, confidence, duplicate)


def test_largest_component_known_answer() -> None:
    """0-1 and 2-3-4 confident, 1-2 not, 4 a duplicate of 3: {2, 3} wins over {0, 1} by order."""
    fits = [fit(0, 1, 2.0), fit(1, 2, 0.5), fit(2, 3, 2.0), fit(3, 4, 2.5, duplicate=True), fit(0, 5, 0.1)]
    names = ["a", "b", "c", "d", "e", "f"]
    keep, dropped = largest_component(6, fits, names, 1.0)
    assert keep == [0, 1]  # the first of the two largest groups
    assert [d.image for d in dropped] == ["c", "d", "e", "f"]
    assert "duplicate of d" in dropped[2].reason and "no confident overlap" in dropped[3].reason
    with pytest.raises(StitchError, match=r"best pair, d and e, has confidence 2\.50 < 3"):
        largest_component(6, fits, names, 3.0)


def test_copies_of_one_view_are_named_as_such() -> None:
    with pytest.raises(StitchError, match=r"nothing to stitch: b is the same view as a; .*not copies"):
        largest_component(2, [fit(0, 1, 5.0, duplicate=True)], ["a", "b"], 1.0)


@pytest.mark.parametrize("estimator", list(ESTIMATORS))
def test_every_estimator_joins_the_crops(crops: list[np.ndarray], estimator: str) -> None:
    _, report = Stitcher(StitchConfig(estimator=estimator)).stitch(crops[:2])
    assert report.status == "ok" and report.pairs[0].inliers > 20


def test_range_width_limits_pairs(crops: list[np.ndarray]) -> None:
    _, report = Stitcher(StitchConfig(mode="scans", range_width=1)).stitch(crops)
    assert [p.images for p in report.pairs] == [("image1", "image2"), ("image2", "image3")]


def test_unrelated_image_is_dropped(crops: list[np.ndarray]) -> None:
    noise = np.random.default_rng(0).integers(0, 256, (CROP_H, CROP_W, 3), dtype=np.uint8)
    _, report = Stitcher(StitchConfig(mode="scans")).stitch([*crops[:2], noise], names=["a", "b", "noise"])
    assert report.status == "partial" and report.images_used == ("a", "b")
    assert [d.image for d in report.images_dropped] == ["noise"]


def test_duplicate_is_dropped(crops: list[np.ndarray]) -> None:
    _, report = Stitcher(StitchConfig(mode="scans")).stitch(
        [crops[0], crops[1], crops[1].copy()], names=["a", "b", "b2"]
    )
    assert report.images_used == ("a", "b")
    assert "duplicate of b" in report.images_dropped[0].reason


def test_no_overlap_names_images() -> None:
    astro = cv2.resize(skimage.data.astronaut(), (256, 256))
    rocket = cv2.resize(skimage.data.rocket(), (256, 256))
    with pytest.raises(StitchError, match=r"astro\.png, rocket\.png.*overlap"):
        Stitcher(StitchConfig(mode="scans")).stitch([astro, rocket], names=["astro.png", "rocket.png"])


def test_masks_restrict_features_and_coverage(crops: list[np.ndarray]) -> None:
    """A mask hiding all but the left 40 px of the middle crop: its coverage is taken inside
    the mask; a mask hiding it all is refused, naming the image."""
    left = np.zeros((CROP_H, CROP_W), np.uint8)
    left[:, :40] = 255
    config = StitchConfig(mode="scans")
    _, free = Stitcher(config).stitch(crops)
    _, masked = Stitcher(config).stitch(crops, masks=[None, left, None])
    with_mask = [p.matches for p in masked.pairs if "image2" in p.images]
    without = [p.matches for p in free.pairs if "image2" in p.images]
    assert all(m < n for m, n in zip(with_mask, without, strict=True))
    assert masked.entropy_coverage["image2"] > 0.5
    with pytest.raises(StitchError, match="image2: its mask covers nothing"):
        Stitcher(config).stitch(crops[:2], masks=[None, np.zeros((CROP_H, CROP_W), np.uint8)])
