"""Evaluation: plausible transforms, the status and its reasons, the result at full resolution."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from skimage import data

import register
from register.config import RegisterConfig
from register.evaluate import (
    NCC_MARGIN,
    Verdict,
    aligns_better,
    evaluate,
    full_resolution,
    more_alike,
    plausible,
    rivals,
    similarity,
)
from register.prepare import Prepared, prepare
from register.search import Candidate, Hypothesis, Method, Origin
from register.types import Overlap

CONFIG = RegisterConfig()
SHAPE = (200, 300)
GOOD, SAME = Overlap(0.9, 0.8, 0.5), Overlap(0.9, 0.3, 0.1)


def _prepared(scale: float = 1.0) -> Prepared:
    h, w = SHAPE
    full = (round(h / scale), round(w / scale))
    return Prepared(np.zeros(SHAPE, np.uint8), np.full(SHAPE, 255, np.uint8), scale, full)


def _candidate(inliers: int, agreeing: int, method: Method = Method.GUIDED, matrix=None) -> Candidate:
    rng = np.random.default_rng(0)
    src = rng.uniform(0, 200, (inliers, 2)).astype(np.float32)
    m = np.eye(3) if matrix is None else matrix
    start = Hypothesis(Origin.FEATURES, m, "gray")
    return Candidate(start, method, m, src, src.copy(), np.ones(inliers, bool), agreeing)


@pytest.mark.parametrize(
    ("matrix", "expected"),
    [
        (np.eye(3), True),
        (np.array([[1.1, 0.1, 5.0], [-0.1, 0.9, 3.0], [0, 0, 1.0]]), True),
        (np.diag([10.0, 10.0, 1.0]), False),  # scales 100x in area
        (np.array([[1.0, 0, 0], [0, 1.0, 0], [-0.01, 0, 1.0]]), False),  # part of the image behind the camera
        (np.full((3, 3), np.nan), False),
    ],
)
def test_plausible_known_answers(matrix, expected):
    assert plausible(matrix, SHAPE) is expected


def test_status_ok_low_confidence_and_failed_with_reasons():
    pf, pm = _prepared(), _prepared()
    ok = evaluate(pf, pm, _candidate(100, 100), (), np.eye(3), GOOD, SAME, CONFIG)
    assert ok == Verdict("ok", ())
    verdict = evaluate(pf, pm, _candidate(20, 100), (), np.eye(3), GOOD, SAME, CONFIG)
    status, reasons = verdict.status, verdict.reasons
    assert status == "low_confidence" and "confident_inliers=40" in reasons[0]
    verdict = evaluate(pf, pm, _candidate(5, 100), (), np.eye(3), GOOD, SAME, CONFIG)
    status, reasons = verdict.status, verdict.reasons
    assert status == "failed" and "min_inliers=12" in reasons[0]
    verdict = evaluate(pf, pm, None, (), np.eye(3), GOOD, SAME, CONFIG)
    status, reasons = verdict.status, verdict.reasons
    assert status == "failed" and "no hypothesis" in reasons[0]
    verdict = evaluate(pf, pm, _candidate(100, 100), (), np.eye(3), Overlap(0.01, 1, 1), SAME, CONFIG)
    status, _ = verdict.status, verdict.reasons
    assert status == "failed"


def test_an_almost_as_well_supported_different_transform_is_a_doubt():
    pf, pm = _prepared(), _prepared()
    shifted = np.array([[1.0, 0, 50.0], [0, 1.0, 0], [0, 0, 1.0]])
    runner_up = _candidate(90, 90, matrix=shifted)
    verdict = evaluate(pf, pm, _candidate(100, 100), [runner_up], np.eye(3), GOOD, SAME, CONFIG)
    status, reasons = verdict.status, verdict.reasons
    assert status == "low_confidence" and "(gray) is almost as well supported" in reasons[0]
    assert verdict.rivals == (runner_up,) and verdict.only_rivals
    thin = evaluate(pf, pm, _candidate(20, 100), [runner_up], np.eye(3), GOOD, SAME, CONFIG)
    assert thin.rivals == (runner_up,) and len(thin.reasons) == 2 and not thin.only_rivals


def test_the_rivals_are_the_different_transforms_almost_as_well_supported():
    best = _candidate(100, 100)
    near_copy = _candidate(99, 99, matrix=np.array([[1.0, 0, 2.0], [0, 1.0, 0], [0, 0, 1.0]]))
    shifted = _candidate(85, 85, matrix=np.array([[1.0, 0, 50.0], [0, 1.0, 0], [0, 0, 1.0]]))
    weak = _candidate(50, 50, matrix=np.array([[1.0, 0, -50.0], [0, 1.0, 0], [0, 0, 1.0]]))
    other = _candidate(82, 82, matrix=np.array([[1.0, 0, 0], [0, 1.0, 40.0], [0, 0, 1.0]]))
    assert rivals(best, [other, near_copy, None, shifted], CONFIG) == (shifted, other)  # best supported first
    assert rivals(best, [weak, near_copy], CONFIG) == ()
    assert rivals(best, [], CONFIG) == ()


def test_a_fit_to_what_the_winner_leaves_is_a_rival_with_half_its_support():
    pf, pm = _prepared(), _prepared()
    best = _candidate(100, 100)
    shifted = np.array([[1.0, 0, 50.0], [0, 1.0, 0], [0, 0, 1.0]])
    runner_up = _candidate(55, 55, matrix=shifted)
    leftover = dataclasses.replace(
        runner_up, start=dataclasses.replace(runner_up.start, origin=Origin.LEFTOVERS)
    )
    assert rivals(best, [runner_up], CONFIG) == () and rivals(best, [leftover], CONFIG) == (leftover,)
    assert rivals(best, [dataclasses.replace(leftover, agreeing=45)], CONFIG) == ()
    verdict = evaluate(pf, pm, best, [leftover], np.eye(3), GOOD, SAME, CONFIG)
    status, reasons = verdict.status, verdict.reasons
    assert status == "low_confidence" and "leftovers:gray" in reasons[0] and "second surface" in reasons[0]
    assert verdict.rivals == (leftover,)


def test_mutual_information_alone_is_never_ok():
    pf, pm = _prepared(), _prepared()
    by_mi = _candidate(0, 3, Method.MUTUAL_INFORMATION)
    verdict = evaluate(pf, pm, by_mi, (), np.eye(3), GOOD, SAME, CONFIG)
    status, reasons = verdict.status, verdict.reasons
    assert status == "low_confidence" and "mutual information alone" in reasons[0]
    verdict = evaluate(pf, pm, by_mi, (), np.eye(3), SAME, SAME, CONFIG)
    status, _ = verdict.status, verdict.reasons
    assert status == "failed"


def test_full_resolution_scales_back_and_a_failure_keeps_nothing():
    pf, pm = _prepared(0.5), _prepared(0.5)
    best = _candidate(30, 30)
    inliers = full_resolution(pf, pm, best, np.eye(3), "ok")
    np.testing.assert_allclose(inliers.matrix, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(inliers.moving_xy, 2.0 * best.src + 0.5, atol=1e-4)  # pixel centres
    assert inliers.rmse == pytest.approx(0.0, abs=1e-4)
    failed = full_resolution(pf, pm, best, np.diag([2.0, 2.0, 1.0]), "failed")
    assert np.array_equal(failed.matrix, np.eye(3)) and failed.moving_xy.shape == (0, 2)
    assert np.isnan(failed.rmse)


def _repeats_with_landmark(landmark: int, shift: int) -> tuple[np.ndarray, np.ndarray]:
    """Crops 512 px of a random 64 px tile repeated, with a patch of the camera as a landmark,
    ``shift`` px apart in x: (fixed, moving), moving -> fixed is a shift by ``shift``."""
    rng = np.random.default_rng(5)
    tile = cv2.GaussianBlur(rng.uniform(0, 255, (64, 64)).astype(np.float32), (0, 0), 1.5)
    canvas = np.tile(cv2.normalize(tile, None, 0, 255, cv2.NORM_MINMAX), (12, 12))
    canvas[300 : 300 + landmark, 300 : 300 + landmark] = data.camera()[
        200 : 200 + landmark, 200 : 200 + landmark
    ]
    canvas = canvas.astype(np.uint8)
    return canvas[64:576, 64:576].copy(), canvas[64:576, 64 + shift : 576 + shift].copy()


@pytest.mark.parametrize(("landmark", "inverted"), [(60, False), (120, False), (200, False), (120, True)])
def test_a_transform_off_by_one_repeat_of_a_pattern_is_in_doubt(landmark, inverted):
    # The detector finds the same keypoints in the repeats of both crops, so most matches agree
    # with the identity, where every repeat but the landmark aligns; the landmark's matches fit
    # the true shift, under which the crops are alike everywhere (|NCC| 1, negative when inverted).
    fixed, moving = _repeats_with_landmark(landmark, 64)
    moving = 255 - moving if inverted else moving
    result = register.register(fixed, moving)
    off = abs(result.matrix[0, 2] - 64) > 1
    assert not (off and result.status == "ok")
    assert not off or any("more alike" in r and "wrong repeat" in r for r in result.reasons)


def test_a_candidate_is_more_alike_only_where_it_aligns_the_images_better():
    fixed, moving = _repeats_with_landmark(120, 64)
    config = RegisterConfig()
    pf, pm = prepare(fixed, None, config, "fixed"), prepare(moving, None, config, "moving")
    pts = np.random.default_rng(1).uniform(50, 450, (200, 2)).astype(np.float32)
    start = Hypothesis(Origin.FEATURES, np.eye(3), "gray")

    def at(dx: float) -> Candidate:
        m = np.array([[1.0, 0.0, dx], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        return Candidate(
            start, Method.GUIDED, m, pts, pts + np.float32([dx, 0.0]), np.ones(len(pts), bool), 100
        )

    identity, truth, half = at(0.0), at(64.0), at(32.0)  # half a repeat: nothing aligns
    after = similarity(pf, pm, identity.matrix)
    found = more_alike(pf, pm, identity, [None, half, truth], after, config)
    assert found is not None and found[0] is truth and found[1].ncc > after.ncc + NCC_MARGIN
    assert more_alike(pf, pm, identity, [half], after, config) is None
    assert more_alike(pf, pm, truth, [identity], similarity(pf, pm, truth.matrix), config) is None
    verdict = evaluate(pf, pm, identity, [truth], identity.matrix, after, after, config)
    assert verdict.status == "low_confidence" and "(gray, 100 vs 100 agreeing matches)" in verdict.reasons[-1]


def test_aligning_better_needs_the_margin_a_higher_mi_and_an_overlap():
    base = Overlap(0.9, 0.70, 1.00)
    assert aligns_better(Overlap(0.9, 0.80, 1.10), base)
    assert aligns_better(Overlap(0.9, -0.80, 1.10), Overlap(0.9, -0.70, 1.00))  # inverted contrast
    assert not aligns_better(Overlap(0.9, 0.73, 1.10), base)  # within the margin
    assert not aligns_better(Overlap(0.9, 0.80, 0.95), base)  # MI lower
    assert not aligns_better(Overlap(0.01, 0.99, 2.00), base)  # a sliver of overlap
    assert not aligns_better(base, base)
