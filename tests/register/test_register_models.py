"""The model table: each model fits its own exact points, needs its minimum, and BIC/GRIC choose
the simplest model that fits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from register.models import (
    GENERAL,
    MODELS,
    WORKING,
    fit_cauchy,
    fit_lsq,
    fit_robust,
    residuals,
    select_model,
    select_model_gric,
)

TRUTH = {
    "translation": np.array([[1, 0, 5.0], [0, 1, -3.0], [0, 0, 1]]),
    "rigid": np.array([[np.cos(0.3), -np.sin(0.3), 5.0], [np.sin(0.3), np.cos(0.3), -3.0], [0, 0, 1]]),
    "similarity": np.array(
        [[1.2 * np.cos(0.3), -1.2 * np.sin(0.3), 5.0], [1.2 * np.sin(0.3), 1.2 * np.cos(0.3), 2], [0, 0, 1]]
    ),
    "affine": np.array([[1.1, 0.2, 5.0], [-0.1, 0.9, -3.0], [0, 0, 1]]),
    "homography": np.array([[1.1, 0.2, 5.0], [-0.1, 0.9, -3.0], [4e-4, -3e-4, 1]]),
}


def _same_mapping(found: np.ndarray, truth: np.ndarray, tol: float = 0.02) -> bool:
    """Whether the two transforms put the corners of the 500 px square within ``tol`` px."""
    box = np.float64([[0, 0], [500, 0], [500, 500], [0, 500]])
    return bool(residuals(found, box, mapped(truth, box)).max() <= tol)


def mapped(matrix: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = np.c_[xy, np.ones(len(xy))] @ matrix.T
    return p[:, :2] / p[:, 2:]


def _points(
    matrix: np.ndarray, n: int = 60, noise: float = 0.0, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    src = rng.uniform(0, 500, (n, 2))
    p = np.c_[src, np.ones(n)] @ matrix.T
    dst = p[:, :2] / p[:, 2:] + rng.normal(0, noise, (n, 2))
    return src.astype(np.float32), dst.astype(np.float32)


def test_every_model_of_the_table_has_a_known_answer_here():
    assert list(TRUTH) == list(MODELS)  # simplest first, as the table
    assert GENERAL in MODELS and WORKING in MODELS


@pytest.mark.parametrize("model", list(TRUTH))
def test_degrees_of_freedom_and_minimal_samples(model):
    spec = MODELS[model]
    assert spec.dof == {"translation": 2, "rigid": 3, "similarity": 4, "affine": 6, "homography": 8}.get(
        model, spec.dof
    )
    assert spec.min_points == math.ceil(spec.dof / 2)  # two equations per correspondence


@pytest.mark.parametrize("model", list(TRUTH))
def test_fit_lsq_is_exact(model):
    src, dst = _points(TRUTH[model])
    m = fit_lsq(src, dst, model)
    assert np.abs(residuals(m, src, dst)).max() < 1e-2
    assert _same_mapping(m, TRUTH[model])


@pytest.mark.parametrize("model", list(TRUTH))
def test_a_minimal_sample_is_fitted_exactly_and_one_point_less_is_refused(model):
    need = MODELS[model].min_points
    src, dst = _points(TRUTH[model], n=need, seed=4)
    assert _same_mapping(fit_lsq(src, dst, model), TRUTH[model])
    assert fit_lsq(src[: need - 1], dst[: need - 1], model) is None
    # A robust fit needs more than a minimal sample (something to reject).
    m, inliers = fit_robust(src, dst, model, 2.0)
    assert m is None and inliers.shape == (need,) and not inliers.any()


@pytest.mark.parametrize("model", list(TRUTH))
def test_fit_robust_is_exact_on_exact_points(model):
    src, dst = _points(TRUTH[model], n=40, seed=5)
    m, inliers = fit_robust(src, dst, model, 1.0)
    assert inliers.all()
    assert _same_mapping(m, TRUTH[model])


@pytest.mark.parametrize("model", list(TRUTH))
def test_fit_robust_ignores_outliers(model):
    src, dst = _points(TRUTH[model], n=100)
    dst[:30] += np.random.default_rng(1).uniform(-80, 80, (30, 2)).astype(np.float32)
    m, inl = fit_robust(src, dst, model, 2.0)
    assert inl[30:].all() and inl[:30].sum() <= 2
    assert np.median(residuals(m, src[30:], dst[30:])) < 0.1


@pytest.mark.parametrize("model", list(TRUTH))
def test_bic_picks_the_generating_model(model):
    src, dst = _points(TRUTH[model], n=200, noise=0.5)
    chosen, _ = select_model(src, dst)
    assert chosen == model


def test_too_few_points_and_empty_input():
    empty = np.zeros((0, 2), np.float32)
    assert fit_lsq(empty, empty, "affine") is None
    m, inl = fit_robust(empty, empty, "homography", 3.0)
    assert m is None and inl.shape == (0,)
    assert select_model(empty, empty)[0] == "translation"
    assert residuals(np.eye(3), empty, empty).shape == (0,)


@pytest.mark.parametrize("model", list(TRUTH))
def test_gric_picks_the_generating_model_despite_outliers(model):
    src, dst = _points(TRUTH[model], n=300, noise=0.5, seed=2)
    dst[:60] += np.random.default_rng(3).uniform(-60, 60, (60, 2)).astype(np.float32)
    chosen, _, inliers = select_model_gric(src, dst, 3.0)
    assert chosen == model
    assert inliers[60:].mean() > 0.97 and inliers[:60].mean() < 0.1


def test_gric_on_too_few_points():
    empty = np.zeros((0, 2), np.float32)
    chosen, _, inliers = select_model_gric(empty, empty, 3.0)
    assert chosen == "translation" and inliers.shape == (0,)


@pytest.mark.parametrize("model", list(TRUTH))
def test_integer_weights_count_as_repeated_points(model):
    src, dst = _points(TRUTH[model], n=30, noise=1.0, seed=6)
    times = np.random.default_rng(7).integers(1, 4, len(src))
    weighted = fit_lsq(src, dst, model, times.astype(np.float64))
    repeated = fit_lsq(np.repeat(src, times, 0), np.repeat(dst, times, 0), model, np.ones(times.sum()))
    assert _same_mapping(weighted, repeated, tol=1e-6)


@pytest.mark.parametrize("model", list(TRUTH))
def test_weighted_fits_are_exact_and_ignore_what_weighs_nothing(model):
    src, dst = _points(TRUTH[model], n=40, seed=8)
    weights = np.random.default_rng(9).uniform(0.2, 5.0, len(src))
    assert _same_mapping(fit_lsq(src, dst, model, weights), TRUTH[model])
    dst[:10] += 50.0  # ten outliers of (almost) no weight
    weights[:10] = 1e-12
    assert _same_mapping(fit_lsq(src, dst, model, weights), TRUTH[model])


@pytest.mark.parametrize("model", list(TRUTH))
def test_cauchy_fit_finds_the_truth_among_outliers(model):
    src, dst = _points(TRUTH[model], n=300, noise=0.5, seed=10)
    dst[:90] += np.random.default_rng(11).uniform(-60, 60, (90, 2)).astype(np.float32)
    oracle = fit_lsq(src[90:], dst[90:], model)  # least squares on the true inliers
    start = oracle.copy()
    start[:2, 2] += 1.5  # a start off by 1.5 px
    m = fit_cauchy(src, dst, model, start, 0.5)
    box = np.float64([[0, 0], [500, 0], [500, 500], [0, 500]])
    truth = mapped(TRUTH[model], box)
    assert residuals(m, box, truth).max() < residuals(oracle, box, truth).max() + 0.1


def test_cauchy_fit_moves_smoothly_where_a_hard_threshold_jumps():
    """A band of correspondences at the inlier threshold (a curved surface's rim under a plane
    model): moving it across the threshold by 0.1 px makes the least-squares fit on the inliers
    jump; the M-estimate moves with the data."""
    truth = TRUTH["affine"]
    src, dst = _points(truth, n=300, noise=0.3, seed=12)
    band = np.arange(40)
    fits = {}
    for residual in (2.95, 3.05):
        moved = dst.copy()
        moved[band] = mapped(truth, src[band]) + np.array([residual, 0.0])
        inliers = residuals(truth, src, moved) <= 3.0
        lsq = fit_lsq(src[inliers], moved[inliers], "affine")
        fits[residual] = lsq, fit_cauchy(src, moved, "affine", lsq, 0.3)
    box = np.float64([[0, 0], [500, 0], [500, 500], [0, 500]])
    jump = residuals(fits[2.95][0], box, mapped(fits[3.05][0], box)).max()
    step = residuals(fits[2.95][1], box, mapped(fits[3.05][1], box)).max()
    assert jump > 0.2  # the 40 correspondences left the least-squares fit
    assert step < 0.1 * jump


@settings(max_examples=40, deadline=None)
@given(
    st.floats(0.8, 1.25),
    st.floats(-0.2, 0.2),
    st.floats(-30.0, 30.0),
    st.floats(0.05, 5.0),
    st.sampled_from(list(TRUTH)),
)
def test_cauchy_fit_keeps_an_exact_fit(scale, shear, shift, sigma, model):
    truth = TRUTH[model].copy()
    if model in ("affine", "homography"):
        truth[:2, :2] = truth[:2, :2] @ np.array([[scale, shear], [0.0, 1.0]])
    truth[:2, 2] += shift
    src, dst = _points(truth, n=50, seed=13)
    m = fit_cauchy(src, dst, model, fit_lsq(src, dst, model), sigma)
    assert _same_mapping(m, truth)


def test_cauchy_fit_of_too_few_points_is_its_start():
    src, dst = _points(TRUTH["affine"], n=3)
    start = np.eye(3)
    assert np.array_equal(fit_cauchy(src, dst, "affine", start, 1.0), start)
