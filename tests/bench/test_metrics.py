"""Known answers of every benchmark metric, and exact homographies of the synthetic transformations."""

from __future__ import annotations

import numpy as np
import pytest

from bench import metrics
from bench.transforms import TRANSFORMS, apply, homography


def _points(n: int = 400, size: float = 300.0, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, size - 1, (n, 2))


SHAPE = (300, 300)


def test_project_identity_translation_and_perspective() -> None:
    xy = np.array([[0.0, 0.0], [10.0, 5.0]])
    np.testing.assert_allclose(metrics.project(xy, np.eye(3)), xy)
    t = np.array([[1, 0, 2.0], [0, 1, -3.0], [0, 0, 1]])
    np.testing.assert_allclose(metrics.project(xy, t), xy + np.array([2.0, -3.0]))
    p = np.array([[2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.0]])  # same map as identity, scaled
    np.testing.assert_allclose(metrics.project(xy, p), xy)
    behind = np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, -1]])
    assert np.isinf(metrics.project(xy, behind)).all()


def test_repeatability_identity_is_one() -> None:
    xy = _points()
    rep = metrics.repeatability(xy, xy, np.eye(3), SHAPE, SHAPE)
    assert rep.value == 1.0 and rep.pairs == len(xy)
    response = np.random.default_rng(1).random(len(xy))
    top = metrics.repeatability(
        xy, xy, np.eye(3), SHAPE, SHAPE, top=100, response1=response, response2=response
    )
    assert top.value == 1.0 and top.n1 == top.n2 == 100


def test_repeatability_is_one_to_one_and_never_above_one() -> None:
    xy = _points()
    doubled = np.vstack([xy, xy + 0.1])  # every keypoint twice
    rep = metrics.repeatability(doubled, xy, np.eye(3), SHAPE, SHAPE)
    assert rep.pairs == len(xy) and rep.value == 1.0
    assert len(np.unique(rep.i1)) == rep.pairs and len(np.unique(rep.i2)) == rep.pairs
    sparse = _points(50)  # random neighbours within 3 px are rare at this density
    far = metrics.repeatability(sparse, sparse + 10.0, np.eye(3), SHAPE, SHAPE)
    assert far.value < 0.1


def test_repeatability_counts_only_the_common_area() -> None:
    xy = np.array([[10.0, 10.0], [290.0, 290.0]])
    shift = np.array([[1, 0, 200.0], [0, 1, 200.0], [0, 0, 1]])  # only the first point stays in view
    rep = metrics.repeatability(xy, metrics.project(xy, shift)[:1], shift, SHAPE, SHAPE)
    assert (rep.n1, rep.n2, rep.pairs, rep.value) == (1, 1, 1, 1.0)


def test_one_to_one_is_a_maximum_matching() -> None:
    # Greedy / mutual nearest neighbour pairs a with x and leaves b alone; the maximum pairs both.
    p1 = np.array([[0.0, 0.0], [2.5, 0.0]])  # a, b
    xy2 = np.array([[1.0, 0.0], [-1.5, 0.0]])  # x (nearest to both), y (only near a)
    i1, i2 = metrics.one_to_one(p1, xy2, 3.0)
    assert len(i1) == 2 and set(zip(i1.tolist(), i2.tolist(), strict=True)) == {(0, 1), (1, 0)}


def test_accuracy_of_true_and_permuted_matches() -> None:
    xy = _points(500)
    idx = np.arange(len(xy))
    correct, error = metrics.correct_matches(xy, xy, idx, idx, np.eye(3))
    assert correct.all() and np.all(error == 0)
    perm = np.random.default_rng(2).permutation(len(xy))
    correct, _ = metrics.correct_matches(xy, xy, idx, perm, np.eye(3))
    assert correct.mean() < 0.02


def test_f_measure() -> None:
    assert metrics.f_measure(0.5, 0.25) == pytest.approx(2 * 0.5 * 0.25 / 0.75)
    assert metrics.f_measure(1.0, 1.0) == 1.0
    assert metrics.f_measure(0.0, 0.0) == 0.0


def test_pair_metrics_on_a_hand_made_case() -> None:
    # 10 keypoints, identical in both images: 10 ground-truth correspondences.
    xy = np.column_stack([np.arange(10) * 20.0 + 10, np.full(10, 50.0)])
    response = np.arange(10, 0, -1, dtype=float)
    # 5 accepted matches: 4 right, 1 wrong (0 -> 9) => precision 0.8, recall 4/10.
    query = np.array([0, 1, 2, 3, 4])
    train = np.array([9, 1, 2, 3, 4])
    gray = np.zeros(SHAPE, np.uint8)
    pm = metrics.pair_metrics(xy, xy, response, response, query, train, np.eye(3), np.eye(3), 4, gray, gray)
    p, r = 0.8, 0.4
    assert (pm.matches, pm.correct, pm.correspondences, pm.recalled) == (5, 4, 10, 4)
    assert pm.accuracy == pytest.approx(p) and pm.false_match_rate == pytest.approx(1 - p)
    assert pm.recall == pytest.approx(r)
    assert pm.fmk == pytest.approx(2 * p * r / (p + r))
    assert pm.repeatability == 1.0 and pm.localisation_error == 0.0 and pm.corner_error == 0.0
    assert pm.entropy_coverage == 0.0  # constant image


def test_pair_metrics_without_matches() -> None:
    xy = _points(20)
    gray = np.zeros(SHAPE, np.uint8)
    empty = np.zeros(0, np.int64)
    r = np.ones(20)
    pm = metrics.pair_metrics(xy, xy, r, r, empty, empty, np.eye(3), None, 0, gray, gray)
    assert (pm.matches, pm.accuracy, pm.false_match_rate, pm.recall, pm.fmk) == (0, 0.0, 0.0, 0.0, 0.0)
    assert np.isnan(pm.localisation_error) and np.isinf(pm.corner_error)


def test_entropy_coverage() -> None:
    constant = np.full((128, 128), 77, np.uint8)
    assert metrics.entropy_coverage(constant, _points(50, 128)) == 0.0
    texture = np.random.default_rng(3).integers(0, 256, (128, 128), dtype=np.uint8)
    centres = np.array([[x + 16.0, y + 16.0] for y in range(0, 128, 32) for x in range(0, 128, 32)])
    assert metrics.entropy_coverage(texture, centres) == pytest.approx(1.0)
    left = centres[centres[:, 0] < 64]
    assert metrics.entropy_coverage(texture, left) == pytest.approx(0.5, abs=0.02)
    assert metrics.entropy_coverage(texture, np.zeros((0, 2))) == 0.0


def test_corner_error() -> None:
    h = np.array([[0.9, 0.1, 5.0], [-0.1, 1.1, 3.0], [1e-4, 0, 1.0]])
    assert metrics.corner_error(h, h, (480, 640)) == 0.0
    t2 = np.array([[1, 0, 2.0], [0, 1, 0], [0, 0, 1]])
    assert metrics.corner_error(t2, np.eye(3), (480, 640)) == 2.0
    diagonal = np.array([[1, 0, 1.2], [0, 1, 1.6], [0, 0, 1]])
    assert metrics.corner_error(diagonal, np.eye(3), (480, 640)) == pytest.approx(2.0)
    assert metrics.corner_error(None, np.eye(3), (480, 640)) == float("inf")


def test_share_within() -> None:
    errors = np.array([0.5, 2.0, 4.0, np.inf])
    np.testing.assert_allclose(
        metrics.share_within(errors, np.array([0, 1, 3, 5, 10])), np.array([0, 0.25, 0.5, 0.75, 0.75])
    )
    assert metrics.share_within(np.array([]), np.array([1.0])).tolist() == [0.0]


def _blob(shape: tuple[int, int], centre: tuple[float, float], sigma: float = 3.0) -> np.ndarray:
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    g = np.exp(-((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / (2 * sigma**2))
    return np.rint(255 * g).astype(np.uint8)


def _centroid(image: np.ndarray) -> np.ndarray:
    w = np.clip(image.astype(float) - 0.4 * image.max(), 0, None)
    yy, xx = np.mgrid[: image.shape[0], : image.shape[1]]
    return np.array([(w * xx).sum(), (w * yy).sum()]) / w.sum()


@pytest.mark.parametrize("key", list(TRANSFORMS))
def test_transform_homography_maps_a_marked_pixel(key: str) -> None:
    shape = (240, 320)
    marked = (110.0, 80.0)  # off-centre, so rotation and scale move it
    source = _blob(shape, marked)
    warped, hom = apply(TRANSFORMS[key], source, seed=0, source_name="blob")
    assert warped.shape == source.shape and warped.dtype == np.uint8
    np.testing.assert_allclose(hom, homography(TRANSFORMS[key], shape))
    expected = metrics.project(np.array([marked]), hom)[0]
    np.testing.assert_allclose(_centroid(warped), expected, atol=0.15)


def test_transforms_are_about_the_centre_and_deterministic() -> None:
    shape = (240, 320)
    centre = np.array([[(320 - 1) / 2, (240 - 1) / 2]])
    for t in TRANSFORMS.values():
        np.testing.assert_allclose(metrics.project(centre, homography(t, shape)), centre, atol=1e-9)
    image = np.random.default_rng(4).integers(0, 256, shape, dtype=np.uint8)
    a, _ = apply(TRANSFORMS["noise"], image, seed=1, source_name="x")
    b, _ = apply(TRANSFORMS["noise"], image, seed=1, source_name="x")
    c, _ = apply(TRANSFORMS["noise"], image, seed=2, source_name="x")
    assert np.array_equal(a, b) and not np.array_equal(a, c)
