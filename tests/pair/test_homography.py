"""The robust homography of a matched pair: settings, the fit, the verification test, a stored truth."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import ahfd
from ahfd.errors import InvalidParameterError
from ahfd.types import Matches
from pair import ESTIMATORS, HomographyConfig, estimate_homography, load_homography


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("estimator", "lmeds"),
        ("reproj_threshold", 0.0),
        ("reproj_threshold", float("inf")),
        ("reproj_threshold", float("nan")),
        ("max_iters", 0),
        ("confidence", 1.0),
        ("min_inliers", -1),
        ("inlier_share", 1.5),
    ],
)
def test_an_invalid_setting_names_its_field(field: str, value: object) -> None:
    with pytest.raises(InvalidParameterError, match=field):
        HomographyConfig(**{field: value})  # type: ignore[arg-type]


def test_every_estimator_is_accepted() -> None:
    assert {HomographyConfig(estimator=name).estimator for name in ESTIMATORS} == set(ESTIMATORS)


def test_verified_needs_more_than_min_inliers_plus_a_share_of_the_matches() -> None:
    config = HomographyConfig(min_inliers=8, inlier_share=0.3)
    assert config.needed(100) == pytest.approx(38.0)
    assert not config.verified(38, 100) and config.verified(39, 100)
    assert not HomographyConfig(min_inliers=8, inlier_share=0.0).verified(8, 1000)


@pytest.fixture(scope="module")
def warped_pair(astronaut_gray_384: np.ndarray, similarity_homography) -> tuple:
    truth = similarity_homography(384, 384, 12.0, 0.9)
    moved = cv2.warpPerspective(astronaut_gray_384, truth, (384, 384))
    f1, f2 = ahfd.extract(astronaut_gray_384), ahfd.extract(moved)
    return f1, f2, ahfd.match(f1, f2), truth


@pytest.mark.parametrize("estimator", list(ESTIMATORS))
def test_the_fit_recovers_a_known_homography(warped_pair: tuple, corner_error, estimator: str) -> None:
    f1, f2, matches, truth = warped_pair
    fit = estimate_homography(f1, f2, matches, HomographyConfig(estimator=estimator))
    assert fit.H is not None and fit.H.shape == (3, 3) and fit.H[2, 2] == pytest.approx(1.0)
    assert corner_error(fit.H, truth, 384, 384) < 1.5
    assert fit.inliers.dtype == bool and fit.inliers.shape == (len(matches),)
    assert fit.verified and fit.inliers.sum() > 0.5 * len(matches)


def test_fewer_than_four_matches_give_no_homography(warped_pair: tuple) -> None:
    f1, f2, matches, _ = warped_pair
    few = Matches(
        query=matches.query[:3],
        train=matches.train[:3],
        distance=matches.distance[:3],
        ratio=matches.ratio[:3],
        tau=matches.tau,
        candidates=matches.candidates,
    )
    fit = estimate_homography(f1, f2, few)
    assert fit.H is None and not fit.verified and fit.inliers.shape == (3,) and not fit.inliers.any()


def test_load_homography_reads_a_3x3_matrix(tmp_path: Path) -> None:
    path = tmp_path / "h.json"
    path.write_text(json.dumps({"H_1to2": [[1, 0, 5], [0, 1, -2], [0, 0, 1]], "other": 1}))
    np.testing.assert_allclose(load_homography(path), [[1, 0, 5], [0, 1, -2], [0, 0, 1]])


@pytest.mark.parametrize(
    ("text", "says"),
    [("{}", "H_1to2"), ("not json", "no readable"), ('{"H_1to2": [[1, 0], [0, 1]]}', "expected 3x3")],
)
def test_load_homography_names_the_file_when_it_cannot(tmp_path: Path, text: str, says: str) -> None:
    path = tmp_path / "h.json"
    path.write_text(text)
    with pytest.raises(InvalidParameterError, match=says) as caught:
        load_homography(path)
    assert str(path) in str(caught.value)
