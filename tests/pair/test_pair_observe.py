"""What a matched pair shows to a viewer."""

from __future__ import annotations

import numpy as np

from pair.observe import log_match
from tests.observers import MATCH_ENTITIES, ListObserver


def test_log_match_splits_inliers_and_outliers(matched_pair):
    images, features, matches, h, inliers = matched_pair
    observer = ListObserver()
    log_match(observer, images, features, matches, h, inliers)
    logged = observer.by_path()
    assert set(logged) == set(MATCH_ENTITIES)
    assert logged["images"][1].shape == (384, 768)
    good, bad = logged["inliers"][1], logged["outliers"][1]
    assert len(good) == inliers.sum() and len(good) + len(bad) == len(matches)
    xy1, xy2 = matches.points(*features)
    np.testing.assert_allclose(good[:, 0], xy1[inliers])
    np.testing.assert_allclose(good[:, 1], xy2[inliers] + [384, 0])  # image 2 to the right
    outline = logged["outline"][1][0]
    np.testing.assert_allclose(outline[0], outline[-1])  # closed
    assert outline.shape == (5, 2)


def test_log_match_without_a_homography_has_no_outline(matched_pair):
    images, features, matches, _, _ = matched_pair
    observer = ListObserver()
    log_match(observer, images, features, matches)
    logged = observer.by_path()
    assert "outline" not in logged and len(logged["inliers"][1]) == 0
    assert len(logged["outliers"][1]) == len(matches)
