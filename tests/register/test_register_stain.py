"""Stain- and modality-robust evidence (issue 16, item 3): the stain density, the colour stage of
``auto``, and the inliers' coverage in the status.

The known-answer pair: the hematoxylin of a real immunostained section
(``skimage.data.immunohistochemistry``, separated by colour deconvolution) stained again as H&E
over an eosin texture (fixed) and as a DAB immunostain with a hematoxylin counterstain of another
shade (moving, warped by ``KNOWN``). Only the nuclei are shared; grey levels and colours are not.
The package before the stain representation (8ec30e2) left it to mutual information
(low_confidence, corner error 2.9 px, "no feature evidence").
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, corner_error, make_moving
from skimage import data
from skimage.color import rgb2hed

import ahfd
import register
from register.config import RegisterConfig
from register.evaluate import MIN_COVERAGE, coverage, evaluate
from register.local_stage import _dense_features, dense_config
from register.prepare import Prepared, available, colour_layout, prepare
from register.represent import BY_MODALITY, grey_density, stain_density
from register.search import Candidate, Hypothesis, Method, Origin, stages
from register.types import Overlap

#: Stain vectors (optical density per R, G, B; Ruifrok & Johnston 2001), and a second hematoxylin shade.
HEMATOXYLIN = np.array([0.65, 0.70, 0.29])
EOSIN = np.array([0.07, 0.99, 0.11])
DAB = np.array([0.27, 0.57, 0.78])
HEMATOXYLIN_2 = np.array([0.55, 0.75, 0.36])


def stained(fields: list[np.ndarray], vectors: list[np.ndarray]) -> np.ndarray:
    """BGR uint8 of stains with the given densities (Beer-Lambert: light = exp(-sum of OD))."""
    od = sum(f[..., None] * (v / np.linalg.norm(v)) for f, v in zip(fields, vectors, strict=True))
    rgb = np.exp(-np.asarray(od))
    return np.clip(np.round(rgb[..., ::-1] * 255), 0, 255).astype(np.uint8)


def _unit(x: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(x, (1, 99.5))
    return np.clip((x - lo) / (hi - lo), 0, 1)


@pytest.fixture(scope="module")
def stain_pair() -> tuple[np.ndarray, np.ndarray]:
    hed = rgb2hed(data.immunohistochemistry())
    h, dab = _unit(hed[..., 0]), _unit(hed[..., 2])
    rng = np.random.default_rng(0)
    eosin = cv2.GaussianBlur(rng.uniform(0, 1, h.shape), (0, 0), 3.0)
    eosin = 0.2 + 2.0 * (eosin - eosin.min()) / (eosin.max() - eosin.min())
    fixed = stained([0.6 * h, eosin], [HEMATOXYLIN, EOSIN])
    moving = stained([0.5 * h, 2.0 * dab], [HEMATOXYLIN_2, DAB])
    return fixed, make_moving(moving, KNOWN)


def test_two_stains_register_on_agreeing_matches(stain_pair):
    fixed, moving = stain_pair
    r = register.register(fixed, moving)
    assert r.status == "ok", r.reasons
    assert not r.hypothesis.startswith("mi:")  # located by features, not by mutual information
    assert r.modality == "multi"
    assert corner_error(r.matrix, KNOWN, moving.shape[:2]) < 3.0


def test_the_local_stage_detects_again_on_the_stain_density_of_the_colour(stain_pair):
    # The dense features of a colour representation are made from the colour, as the search's
    # were: not from the grey levels' optical density, which the two stains do not share.
    config = RegisterConfig()
    fixed = prepare(stain_pair[0], None, config, "fixed")
    moving = prepare(stain_pair[1], None, config, "moving")
    _, fm = _dense_features(fixed, moving, "stain", config)
    made = ahfd.extract(stain_density(moving.colour(), moving.mask), dense_config(config), moving.mask)
    np.testing.assert_array_equal(fm.xy, made.xy)
    grey = ahfd.extract(grey_density(moving.gray, moving.mask), dense_config(config), moving.mask)
    assert len(grey.xy) != len(fm.xy) or not np.array_equal(grey.xy, fm.xy)


def test_the_stain_density_sees_hematoxylin_whatever_the_other_stain():
    h = np.zeros((40, 40))
    h[10:20, 10:20] = 1.0
    other = np.zeros((40, 40))
    other[20:30, 20:30] = 1.5  # a strong second stain where there is no hematoxylin
    for second in (EOSIN, DAB):
        img = stained([h, other], [HEMATOXYLIN, second]).astype(np.float32) / 255
        d = stain_density(img).astype(np.float32)
        assert d[12:18, 12:18].mean() > d[22:28, 22:28].mean() + 100
        assert abs(d[22:28, 22:28].mean() - d[32:38, 2:8].mean()) < 60  # the second stain reads as background


def test_grey_density_is_darker_where_the_image_is_lighter():
    gray = np.tile(np.arange(0, 256, 16, dtype=np.uint8), (8, 1))
    d = grey_density(gray).astype(int)
    assert np.all(np.diff(d[0]) <= 0) and d[0, 0] > d[0, -1]


def test_colour_stage_only_when_both_images_have_colour(stain_pair):
    fixed, moving = stain_pair
    config = RegisterConfig()
    pf, pm = prepare(fixed, None, config, "fixed"), prepare(moving, None, config, "moving")
    grey = prepare(
        cv2.cvtColor(cv2.cvtColor(moving, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR), None, config, "g"
    )
    assert pf.has_colour and pm.has_colour and not grey.has_colour  # a grey image saved as BGR is grey
    assert not colour_layout(np.zeros((8, 8), np.uint8))
    assert [s.names for s in stages(BY_MODALITY["auto"], "auto") if not s.upright] == [
        ("gray",),
        ("ridge", "inverted"),
        ("stain",),
    ]
    assert available(("gray", "stain"), pf, pm) == ["gray", "stain"]
    assert available(("gray", "stain"), pf, grey) == ["gray"]
    assert pf.colour().shape == (*pf.gray.shape, 3)
    assert not prepare(fixed, None, config.replace(channel=1), "fixed").has_colour  # the user chose a channel


def test_inliers_in_a_corner_of_the_overlap_are_a_doubt():
    shape = (200, 300)
    pf = Prepared(np.zeros(shape, np.uint8), np.full(shape, 255, np.uint8), 1.0, shape)
    rng = np.random.default_rng(0)

    def candidate(side: float) -> Candidate:
        pts = rng.uniform(0, side, (100, 2)).astype(np.float32)
        start = Hypothesis(Origin.FEATURES, np.eye(3), "gray")
        return Candidate(start, Method.GUIDED, np.eye(3), pts, pts.copy(), np.ones(100, bool), 100)

    good = Overlap(0.9, 0.8, 0.5)
    corner, spread = candidate(40.0), candidate(190.0)
    assert coverage(pf, corner, good) < MIN_COVERAGE < coverage(pf, spread, good)
    verdict = evaluate(pf, pf, corner, (), np.eye(3), good, Overlap(0.9, 0.3, 0.1), RegisterConfig())
    status, reasons = verdict.status, verdict.reasons
    assert status == "low_confidence" and "cover" in reasons[-1]
    assert (
        evaluate(pf, pf, spread, (), np.eye(3), good, Overlap(0.9, 0.3, 0.1), RegisterConfig()).status == "ok"
    )
