"""Guided matching: mutually best descriptor pairs near where a transform puts each keypoint."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, make_moving
from scipy.spatial import cKDTree

from register.config import RegisterConfig
from register.geometry import transform_points
from register.guided import Screen, _best_per, _best_per_row, guided_pairs, pairs_near, view_screen
from register.models import residuals
from register.prepare import find_views, prepare


@pytest.fixture(scope="module")
def view(camera):
    config = RegisterConfig()
    moving = make_moving(camera, KNOWN)
    pf, pm = prepare(camera, None, config, "fixed"), prepare(moving, None, config, "moving")
    return find_views(pf, pm, ("gray",), config)[0]


def test_pairs_near_the_true_transform_are_true_and_one_to_one(view):
    src, dst = guided_pairs(view, KNOWN, 6.0)
    assert len(src) > 200
    assert np.median(residuals(KNOWN, src, dst)) < 1.0
    assert len(np.unique(src, axis=0)) == len(src) and len(np.unique(dst, axis=0)) == len(dst)


def test_a_transform_far_off_finds_few_true_pairs(view):
    off = KNOWN.copy()
    off[0, 2] += 60.0
    src, dst = guided_pairs(view, off, 6.0)
    assert np.count_nonzero(residuals(KNOWN, src, dst) < 2.0) < 0.1 * max(1, len(src)) + 5
    empty, _ = guided_pairs(view, np.full((3, 3), np.nan), 6.0)
    assert empty.shape == (0, 2)


def test_best_per_row_is_the_sorted_choice_ties_to_the_first_slot():
    # The table form of the per-moving-keypoint choice must pick what sorting all candidates
    # picks (smallest distance, ties to the first slot), or guided matching would change.
    rng = np.random.default_rng(3)
    idx = rng.integers(0, 50, size=(300, 8))
    idx[rng.random(idx.shape) < 0.4] = 50  # no neighbour in those slots (cKDTree's "missing")
    idx[:20] = 50  # rows with no candidate at all
    found = idx < 50
    rows, slots = np.nonzero(found)
    dist = rng.integers(0, 4, size=len(rows)).astype(np.float32)  # many ties
    expected = _best_per(rows, rows, idx[rows, slots], dist)
    got = _best_per_row(idx, found, rows, slots, dist)
    for e, g in zip(expected, got, strict=True):
        np.testing.assert_array_equal(e, g)


def _with_duplicates(features, rng):
    """The features with a third of their descriptors copied onto other keypoints (exact ties)."""
    d = features.descriptors.copy()
    n = len(d)
    d[rng.integers(0, n, n // 3)] = d[rng.integers(0, n, n // 3)]
    return dataclasses.replace(features, descriptors=d)


@pytest.mark.parametrize("radius", [30.0, 10.0, 6.0])
@pytest.mark.parametrize("jitter", [0.0, 3.0])
def test_screened_pairs_are_the_unscreened_pairs(view, radius, jitter):
    # The screen only drops candidates that cannot be a row's nearest: the same pairs, in the
    # same order, exact descriptor ties (duplicated descriptors) included.
    rng = np.random.default_rng(5)
    moving, fixed = _with_duplicates(view.moving, rng), _with_duplicates(view.fixed, rng)
    matrix = KNOWN.copy()
    matrix[:2, 2] += rng.normal(size=2) * jitter
    predicted = transform_points(matrix, moving.xy)
    tree = cKDTree(fixed.xy)
    screen = Screen.of(moving, fixed)
    assert screen is not None
    plain = pairs_near(moving, fixed, tree, predicted, radius)
    screened = pairs_near(moving, fixed, tree, predicted, radius, screen)
    assert len(plain[0]) > 50
    for a, b in zip(plain, screened, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_view_screen_is_computed_once_and_not_for_binary_descriptors(view):
    assert view_screen(view) is view_screen(view)
    binary = dataclasses.replace(
        view.moving, descriptors=np.zeros((len(view.moving), 32), np.uint8), norm=cv2.NORM_HAMMING
    )
    assert Screen.of(binary, view.fixed) is None
