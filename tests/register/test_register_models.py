"""The model table: each model fits its own exact points, needs its minimum, and BIC/GRIC choose
the simplest model that fits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from register.models import (
    GENERAL,
    MODELS,
    WORKING,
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
