"""The search: hypotheses with their origins, near-copies dropped, guided refinement, the choice."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, corner_error, make_moving

from infra.timing import Timer
from register.config import RegisterConfig
from register.prepare import find_views, prepare
from register.search import (
    FOLLOW_SHARE,
    Candidate,
    Hypothesis,
    Method,
    Origin,
    _begin,
    _finish,
    _leading,
    choose,
    distinct,
    hypotheses,
    moment_hypotheses,
    phase_hypothesis,
    refine_guided,
    search_views,
)

CONFIG = RegisterConfig()


def _candidate(start: Hypothesis, method: Method = Method.GUIDED, agreeing: int = 0, inliers: int = 0):
    empty = np.zeros((inliers, 2), np.float32)
    return Candidate(start, method, start.matrix, empty, empty, np.ones(inliers, bool), agreeing)


def test_the_report_names_of_candidates_keep_their_strings():
    gray = Hypothesis(Origin.FEATURES, np.eye(3), "gray")
    phase = Hypothesis(Origin.PHASE, np.eye(3))
    assert _candidate(gray).name == "gray" and _candidate(gray).representation == "gray"
    assert _candidate(phase).name == "phase" and _candidate(phase).representation is None
    by_mi = _candidate(Hypothesis(Origin.FEATURES, np.eye(3), "ridge"), Method.MUTUAL_INFORMATION)
    assert by_mi.name == "mi:ridge" and by_mi.representation is None
    assert _candidate(Hypothesis(Origin.IDENTITY, np.eye(3)), Method.MUTUAL_INFORMATION).name == "mi:identity"
    assert _candidate(Hypothesis(Origin.MOMENTS, np.eye(3))).name == "moments"


def test_phase_correlation_finds_a_translation(camera):
    shift = np.array([[1.0, 0.0, 13.0], [0.0, 1.0, -7.0], [0.0, 0.0, 1.0]])
    moving = make_moving(camera, shift)
    np.testing.assert_allclose(phase_hypothesis(camera, moving), shift, atol=0.5)


def test_mask_moments_align_centroid_axis_and_area():
    fixed = np.zeros((300, 300), np.uint8)
    cv2.ellipse(fixed, (150, 140), (90, 40), 20, 0, 360, 255, -1)
    c, s = 1.2 * np.cos(0.3), 1.2 * np.sin(0.3)
    truth = np.array([[c, -s, 30.0], [s, c, -20.0], [0.0, 0.0, 1.0]])
    moving = make_moving(fixed, truth)
    found = moment_hypotheses(fixed, moving)
    assert len(found) == 2  # the principal axis is ambiguous by 180 degrees
    # Pixelised shapes: the corners of the 300 px image land within a few pixels.
    assert min(corner_error(m, truth, (300, 300)) for m in found) < 5.0
    assert moment_hypotheses(np.full((10, 10), 255, np.uint8), moving) == []


def test_distinct_drops_near_copies_and_non_finite_transforms():
    a = Hypothesis(Origin.FEATURES, np.eye(3), "gray")
    near = Hypothesis(Origin.PHASE, np.array([[1.0, 0, 2.0], [0, 1.0, 0], [0, 0, 1.0]]))
    far = Hypothesis(Origin.MOMENTS, np.array([[1.0, 0, 40.0], [0, 1.0, 0], [0, 0, 1.0]]))
    broken = Hypothesis(Origin.MOMENTS, np.array([[1.0, 0, np.inf], [0, 1.0, 0], [0, 0, 1.0]]))
    assert distinct([a, near, far, broken], (100, 100), 5.0) == [a, far]


def test_choose_ranks_by_agreeing_matches_then_inliers():
    start = Hypothesis(Origin.FEATURES, np.eye(3), "gray")
    low, high, tied = (
        _candidate(start, agreeing=5),
        _candidate(start, agreeing=9),
        _candidate(start, agreeing=9, inliers=3),
    )
    assert choose([low, None, high, tied]) == (tied, high)
    assert choose([None]) == (None, None)


@pytest.fixture(scope="module")
def pair(camera):
    moving = make_moving(camera, KNOWN)
    pf, pm = prepare(camera, None, CONFIG, "fixed"), prepare(moving, None, CONFIG, "moving")
    return pf, pm, find_views(pf, pm, ("gray",), CONFIG)


def test_hypotheses_come_from_the_features_and_guided_matching_refines_them(pair):
    pf, pm, views = pair
    hyps = hypotheses(views, pf, pm, CONFIG)
    assert hyps and all(h.origin is Origin.FEATURES and h.representation == "gray" for h in hyps)
    refined = refine_guided(views, hyps[0], "affine", CONFIG)
    assert refined is not None and refined.method is Method.GUIDED and refined.name == "gray"
    assert corner_error(refined.matrix, KNOWN, pm.gray.shape) < 1.0
    assert np.count_nonzero(refined.inliers) > 100 and refined.agreeing > 100


def test_a_strong_grey_level_result_ends_the_auto_search_early(pair):
    pf, pm, _ = pair
    views, found = search_views(pf, pm, CONFIG, Timer())
    assert [v.name for v in views] == ["gray"]
    assert found.best is not None and found.best.name == "gray"
    views, _ = search_views(pf, pm, CONFIG.replace(modality="multi"), Timer())
    assert [v.name for v in views] == ["ridge", "inverted", "gray"]


def test_hypotheses_far_behind_the_leader_after_one_round_are_not_followed(pair):
    pf, pm, views = pair
    good = hypotheses(views, pf, pm, CONFIG)[0]
    off = np.array([[1.0, 0.0, 150.0], [0.0, 1.0, 90.0], [0.0, 0.0, 1.0]]) @ good.matrix
    starts = [Hypothesis(Origin.PHASE, off), good, Hypothesis(Origin.IDENTITY, KNOWN)]
    partials = [_begin(views, h, "affine", CONFIG) for h in starts]
    assert partials[0] is not None  # it has a first round, and is then left
    most = max(p.agreeing for p in partials if p is not None)
    assert most >= CONFIG.min_inliers
    kept = _leading(partials, CONFIG)
    # The transform far off agrees with almost nothing, so only the two near the truth go on,
    # in their order, and the search chooses among them what refining every hypothesis chooses.
    assert [p.start for p in kept] == [good, starts[2]]
    assert all(p.agreeing >= FOLLOW_SHARE * most for p in kept)
    full = choose([refine_guided(views, h, "affine", CONFIG) for h in starts])
    followed = choose([_finish(views, p, "affine", CONFIG) for p in kept])
    for a, b in zip(full, followed, strict=True):
        assert a is not None and b is not None and a.start is b.start
        np.testing.assert_allclose(a.matrix, b.matrix, atol=1e-9)


def test_every_hypothesis_is_followed_while_the_leader_is_weak():
    weak = [
        _candidate(Hypothesis(Origin.PHASE, np.eye(3)), agreeing=n) for n in (CONFIG.min_inliers - 1, 0, 1)
    ]
    assert _leading([*weak, None], CONFIG) == weak
