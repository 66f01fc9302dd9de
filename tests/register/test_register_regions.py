"""register.regions: the alignment of the images' Otsu regions, and its place in ``register``.

The known-answer pair: a section's shape (tissue with lumina on empty glass, a smoothed
random field thresholded) under two "stains" whose textures share nothing (independent
noise fields), the moving one warped by ``KNOWN``. The regions are the same.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, corner_error, make_moving

from infra.timing import Timer
from register.config import RegisterConfig
from register.prepare import find_views, prepare
from register.refine import by_regions, estimate
from register.regions import region_hypothesis, region_map
from register.search import Found, Origin

SIZE = (420, 520)


def _shape(seed: int = 5) -> np.ndarray:
    """1.0 for tissue, 0.0 for glass and lumina: a large smooth body with holes."""
    rng = np.random.default_rng(seed)
    h, w = SIZE
    yy, xx = np.mgrid[0:h, 0:w]
    body = ((xx - 0.55 * w) / (0.36 * w)) ** 2 + ((yy - 0.5 * h) / (0.34 * h)) ** 2 < 1.0
    holes = cv2.GaussianBlur(rng.normal(size=SIZE), (0, 0), 9.0)
    return (body & (holes < np.percentile(holes, 80))).astype(np.float32)


def _stain(tissue: np.ndarray, seed: int, ink: tuple[float, float, float]) -> np.ndarray:
    """BGR uint8: the tissue in colour ``ink`` with a texture of its own, the rest near white."""
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.uniform(0, 1, SIZE), (0, 0), 1.5)
    texture = (texture - texture.min()) / (texture.max() - texture.min())
    density = tissue * (0.5 + 0.8 * texture) + 0.03 * rng.uniform(0, 1, SIZE)
    light = np.exp(-density[..., None] * np.asarray(ink)[None, None, :])
    return np.clip(np.round(light * 255), 0, 255).astype(np.uint8)


#: The alignment is a start for guided matching (widest radius 30 px), smoothed by 8-16 px.
REACH = 8.0


@pytest.fixture(scope="module")
def pair() -> tuple[np.ndarray, np.ndarray]:
    tissue = _shape()
    fixed = _stain(tissue, 1, (0.4, 1.1, 0.5))  # purple-ish
    moving = _stain(tissue, 2, (1.0, 0.7, 0.3))  # brown-ish, another texture
    return fixed, make_moving(moving, KNOWN)


def _gray(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


#: Where the warped moving image has pixels (outside, the warp leaves black, not glass).
VALID = make_moving(np.full(SIZE, 255, np.uint8), KNOWN)


def test_the_regions_give_the_known_affine(pair):
    fixed, moving = pair
    found = region_hypothesis(_gray(fixed), _gray(moving), None, VALID)
    assert found is not None
    assert corner_error(found, KNOWN, SIZE) < REACH


def test_inverted_contrast_gives_the_same_alignment(pair):
    fixed, moving = pair
    found = region_hypothesis(_gray(fixed), 255 - _gray(moving), None, VALID)
    assert found is not None and corner_error(found, KNOWN, SIZE) < REACH


def test_one_class_gives_no_hypothesis():
    flat = np.full(SIZE, 128, np.uint8)
    assert np.ptp(region_map(flat)) == 0
    assert region_hypothesis(flat, flat) is None


def test_the_threshold_is_taken_inside_the_mask():
    gray = np.zeros(SIZE, np.uint8)
    gray[:, : SIZE[1] // 2] = 250  # the left half is white glass outside the mask
    gray[100:200, 300:400] = 100
    gray[:, SIZE[1] // 2 :] += 20
    mask = np.zeros(SIZE, np.uint8)
    mask[:, SIZE[1] // 2 :] = 255
    region = region_map(gray, mask)
    assert region[150, 350] == 1.0 and region[150, 450] == 0.0  # tissue and background apart
    unmasked = region_map(gray)  # the glass alone would be the bright class
    assert unmasked[150, 350] == 0.0 and unmasked[150, 450] == 0.0


#: Moving -> fixed: 10 degrees about the centre and (30, -20) px, beyond the reach of mutual
#: information from the identity (it ends 87 px off without the regions).
TURNED = np.array(
    [
        [np.cos(np.radians(10)), -np.sin(np.radians(10)), 0.0],
        [np.sin(np.radians(10)), np.cos(np.radians(10)), 0.0],
        [0.0, 0.0, 1.0],
    ]
)
TURNED[:2, 2] = np.array([260.0, 210.0]) - TURNED[:2, :2] @ [260.0, 210.0] + [30.0, -20.0]


def test_without_feature_evidence_the_regions_compete():
    # What ``estimate`` does when the search found nothing: the regions' alignment, refined by
    # guided matching, is the candidate (mutual information does not beat it).
    tissue = _shape()
    fixed = _stain(tissue, 1, (0.4, 1.1, 0.5))
    moving = make_moving(_stain(tissue, 2, (1.0, 0.7, 0.3)), TURNED)
    config = RegisterConfig()
    pf, pm = prepare(fixed, None, config, "fixed"), prepare(moving, None, config, "moving")
    views = find_views(pf, pm, ("gray", "ridge"), config)
    candidate = by_regions(views, pf, pm, config)
    assert candidate is not None and candidate.start.origin is Origin.REGIONS
    start = corner_error(candidate.start.matrix, TURNED, SIZE)
    assert corner_error(candidate.matrix, TURNED, SIZE) < min(start, REACH)  # guided matching sharpened it
    found = estimate(views, pf, pm, Found(None, None, []), config, Timer())
    assert corner_error(found.matrix, TURNED, SIZE) < 3.0
