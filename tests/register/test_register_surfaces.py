"""Second surfaces: the leftovers' fits, and a scene of two surfaces registered end to end."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from register_cases import KNOWN, displaced
from skimage import data

import register
from infra.timing import Timer
from register.config import RegisterConfig
from register.models import residuals
from register.prepare import prepare, to_match
from register.search import search_views
from register.surfaces import leftovers

#: Offset (px) between the two surfaces, and the width (px) of the ramp between them.
STEP_PX, RAMP_PX = 30.0, 15.0


def _step(q: np.ndarray) -> np.ndarray:
    return np.c_[STEP_PX / (1 + np.exp(-(q[:, 0] - 256.0) / RAMP_PX)), np.zeros(len(q))]


@pytest.fixture(scope="module")
def stepped():
    """``skimage.data.gravel()`` and a moving image of two surfaces: its pixel x shows
    fixed(H x + step(H x)); true points on both (fixed, moving); the true roof transform."""
    fixed = data.gravel()
    moving, points_fixed, points_moving = displaced(fixed, KNOWN, _step, 40, 30)
    roof = np.array([[1.0, 0.0, STEP_PX], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ KNOWN
    return fixed, moving, (points_fixed, points_moving), roof


def test_the_leftovers_fit_the_surface_that_the_winner_leaves(stepped):
    fixed, moving, _, roof = stepped
    config = RegisterConfig()
    pf, pm = prepare(fixed, None, config, "fixed"), prepare(moving, None, config, "moving")
    views, found = search_views(pf, pm, config, Timer())
    best = found.best
    assert best is not None and best.agreeing >= config.confident_inliers
    # Every candidate of the search lies on one surface ...
    for candidate in (best, found.runner_up):
        if candidate is not None:
            on_best = residuals(candidate.matrix, best.src[best.inliers], best.dst[best.inliers])
            assert np.median(on_best) < 2 * config.ransac_threshold
    # ... and the leftovers' fit on the other.
    fits = leftovers(views, best, "homography", config)
    assert fits
    truth = to_match(roof, pf, pm)
    other = max(fits, key=lambda c: c.score)
    assert np.median(residuals(truth, other.src[other.inliers], other.dst[other.inliers])) < 2.0
    assert other.agreeing >= 0.8 * best.agreeing
    thin = dataclasses.replace(best, agreeing=config.confident_inliers - 1)
    assert leftovers(views, thin, "homography", config) == ()


def test_a_scene_of_two_surfaces_is_registered_on_both(stepped):
    fixed, moving, points, _ = stepped
    result = register.register(fixed, moving, points=points)
    assert result.status == "ok" and result.local_warp is not None
    assert "second surface" in result.local.reason
    assert result.tre.median < 1.0  # the homography alone leaves one half 30 px off
    alone = register.register(fixed, moving, RegisterConfig(local="off"), points=points)
    assert alone.status == "low_confidence"
    assert any("second surface" in r or "almost as well supported" in r for r in alone.reasons)
    assert np.mean(np.linalg.norm(alone.map_points(points[1]) - points[0], axis=1) > 10) > 0.3


def test_a_sharp_step_that_no_spline_follows_is_in_doubt():
    # Two planes 40 px apart, joined over 5 px: the better textured half has 0.57 of the matches.
    fixed = data.camera()

    def sharp(q: np.ndarray) -> np.ndarray:
        return np.c_[40.0 / (1 + np.exp(-(q[:, 0] - 256.0) / 5.0)), np.zeros(len(q))]

    moving, points_fixed, points_moving = displaced(fixed, KNOWN, sharp, 40, 30)
    result = register.register(fixed, moving, points=(points_fixed, points_moving))
    assert result.status == "low_confidence"
    assert any("second surface" in r for r in result.reasons)
    assert result.local is not None and "does not follow its rivals" in result.local.reason
    assert np.mean(np.linalg.norm(result.map_points(points_moving) - points_fixed, axis=1) > 10) > 0.3
