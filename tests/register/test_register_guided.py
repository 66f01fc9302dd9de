"""Guided matching: mutually best descriptor pairs near where a transform puts each keypoint."""

from __future__ import annotations

import numpy as np
import pytest
from register_cases import KNOWN, make_moving

from register.config import RegisterConfig
from register.guided import guided_pairs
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
