"""Upright descriptors as a stage of ``auto`` (issue 16, item 3): a colour fundus photograph
against a fluorescein angiogram.

The known-answer pair: one random vessel tree rendered once as a colour fundus photograph
(orange background with its own texture, vessels dark in green and weak in red) and once as a
grey angiogram (vessels bright, another texture), warped by ``KNOWN`` (a 6 degree rotation with
shear). The package before the upright stage (632e1ba) found it with 11 ratio-test matches
agreeing, one short of ``min_inliers`` (no feature evidence); the upright views have at least
``min_inliers`` agreeing matches of their own. Resting on the shared orientation, the result
is still low_confidence, with that reason.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, corner_error, make_moving

import register
from infra.timing import Timer
from register.config import RegisterConfig
from register.prepare import prepare
from register.search import UPRIGHT, Stage, agreeing, search_views, stages

SIZE = (400, 480)


def vessel_tree(seed: int) -> np.ndarray:
    """(H, W) float32 in [0, 1]: six branching vessels from the centre, widths 5 px and down."""
    rng = np.random.default_rng(seed)
    field = np.zeros(SIZE, np.float32)

    def branch(p: np.ndarray, angle: float, width: float, depth: int) -> None:
        pts = [p]
        for _ in range(int(rng.integers(8, 16))):
            angle += rng.normal(0, 0.25)
            p = p + 6 * np.array([np.cos(angle), np.sin(angle)])
            pts.append(p)
        line = np.round(np.array(pts) * 4).astype(np.int32)
        cv2.polylines(field, [line], False, 1.0, max(1, round(width * 4)), cv2.LINE_AA, shift=2)
        if depth > 0:
            for side in (-1, 1):
                branch(pts[-1], angle + side * rng.uniform(0.3, 0.8), width * 0.75, depth - 1)

    centre = np.array([SIZE[1] / 2, SIZE[0] / 2])
    for _ in range(6):
        branch(centre + rng.normal(0, 10, 2), rng.uniform(0, 2 * np.pi), 5.0, 4)
    return cv2.GaussianBlur(field, (0, 0), 1.0)


def texture(seed: int, amplitude: float) -> np.ndarray:
    t = cv2.GaussianBlur(np.random.default_rng(seed).normal(0, 1, SIZE).astype(np.float32), (0, 0), 2.0)
    return amplitude * t / t.std()


@pytest.fixture(scope="module")
def fundus_pair() -> tuple[np.ndarray, np.ndarray]:
    v = vessel_tree(0)
    bg = texture(11, 0.1)
    bgr = [0.15 + 0.3 * bg - 0.06 * v, 0.40 + 0.6 * bg - 0.25 * v, 0.75 + bg - 0.08 * v]
    fundus = np.round(np.clip(np.dstack(bgr), 0, 1) * 255).astype(np.uint8)
    angiogram = np.round(np.clip(0.35 + texture(23, 0.15) + 0.3 * v, 0, 1) * 255).astype(np.uint8)
    return fundus, make_moving(angiogram, KNOWN)


def test_fundus_against_angiogram_is_decided_by_agreeing_matches(fundus_pair):
    """Feature matches locate the transform, not mutual information; resting on upright
    descriptors (the images' shared orientation), it is low_confidence with that reason."""
    fixed, moving = fundus_pair
    r = register.register(fixed, moving)
    assert not r.hypothesis.startswith("mi:"), r.hypothesis
    assert r.status == "low_confidence" and any("upright descriptors" in why for why in r.reasons)
    assert corner_error(r.matrix, KNOWN, moving.shape[:2]) < 1.5


def test_the_upright_views_support_the_result_on_their_own(fundus_pair):
    config = RegisterConfig()
    pf, pm = (prepare(im, None, config, n) for im, n in zip(fundus_pair, ("fixed", "moving"), strict=True))
    views, found = search_views(pf, pm, config, Timer())
    upright = [v for v in views if v.upright]
    assert sorted(v.name for v in upright) == sorted(UPRIGHT)
    assert found.best is not None
    assert agreeing(upright, found.best.matrix, 2 * config.ransac_threshold) >= config.min_inliers
    # The upright views describe the rotation-invariant views' keypoints again.
    for v in upright:
        twin = next(w for w in views if w.name == v.name and not w.upright)
        np.testing.assert_allclose(v.moving.xy, twin.moving.xy, atol=1e-4)
        assert np.all(v.moving.angle == 0)


def test_auto_adds_upright_descriptors_before_colour():
    assert stages(("gray", "ridge", "inverted", "stain"), "auto") == [
        Stage(("gray",)),
        Stage(("ridge", "inverted")),
        Stage(("ridge", "inverted"), upright=True),
        Stage(("stain",)),
    ]
    assert stages(("gray",), "same") == [Stage(("gray",))]
