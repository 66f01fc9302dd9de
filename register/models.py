"""Motion models: robust and least-squares fits, and the choice between them.

Every function takes correspondences ``src`` (moving) and ``dst`` (fixed) as
(N, 2) float32 pixels and returns a 3x3 float64 matrix mapping src to dst.
"""

from __future__ import annotations

import cv2
import numpy as np

from .config import MODELS

__all__ = ["fit_lsq", "fit_robust", "residuals", "select_model", "select_model_gric"]


def _h(affine: np.ndarray | None) -> np.ndarray | None:
    return None if affine is None else np.vstack([np.asarray(affine, np.float64), [0.0, 0.0, 1.0]])


def residuals(matrix: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(N,) distances between ``matrix`` applied to ``src`` and ``dst``."""
    if len(src) == 0:
        return np.zeros(0)
    p = cv2.perspectiveTransform(np.asarray(src, np.float64)[None], matrix)[0]
    return np.linalg.norm(p - dst, axis=1)


def _umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool) -> np.ndarray:
    # Umeyama (1991): the least-squares rotation (and scale) between two point sets.
    ms, md = src.mean(0), dst.mean(0)
    s, d = src - ms, dst - md
    u, sig, vt = np.linalg.svd(d.T @ s / len(src))
    e = np.diag([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    r = u @ e @ vt
    c = float(np.trace(np.diag(sig) @ e) / max(np.mean(np.sum(s**2, 1)), 1e-12)) if with_scale else 1.0
    m = np.eye(3)
    m[:2, :2] = c * r
    m[:2, 2] = md - c * r @ ms
    return m


def fit_lsq(src: np.ndarray, dst: np.ndarray, model: str) -> np.ndarray | None:
    """Least-squares fit of ``model``; None when there are too few points or they are degenerate."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    need = {"translation": 1, "rigid": 2, "similarity": 2, "affine": 3, "homography": 4}[model]
    if len(src) < need:
        return None
    if model == "translation":
        m = np.eye(3)
        m[:2, 2] = (dst - src).mean(0)
        return m
    if model in ("rigid", "similarity"):
        return _umeyama(src, dst, model == "similarity")
    if model == "affine":
        a = np.hstack([src, np.ones((len(src), 1))])
        sol, _, rank, _ = np.linalg.lstsq(a, dst, rcond=None)
        return _h(sol.T) if rank == 3 else None
    h, _ = cv2.findHomography(src, dst, 0)
    return None if h is None else h / h[2, 2]


def fit_robust(
    src: np.ndarray, dst: np.ndarray, model: str, threshold: float, max_iters: int = 5000
) -> tuple[np.ndarray | None, np.ndarray]:
    """Robust fit of ``model`` (USAC MAGSAC++ where OpenCV has it, else RANSAC).

    Returns
    -------
    matrix : (3, 3) float64 or None
    inliers : (N,) bool
    """
    n = len(src)
    none = np.zeros(n, bool)
    src = np.ascontiguousarray(src, np.float32).reshape(-1, 2)
    dst = np.ascontiguousarray(dst, np.float32).reshape(-1, 2)
    if n < {"translation": 2, "rigid": 3, "similarity": 3, "affine": 4, "homography": 5}[model]:
        return None, none
    if model == "homography":
        m, inl = cv2.findHomography(
            src, dst, cv2.USAC_MAGSAC, threshold, maxIters=max_iters, confidence=0.999
        )
        m = None if m is None else m / m[2, 2]
    elif model == "affine":
        a, inl = cv2.estimateAffine2D(
            src,
            dst,
            method=cv2.USAC_MAGSAC,
            ransacReprojThreshold=threshold,
            maxIters=max_iters,
            confidence=0.999,
        )
        m = _h(a)
    else:
        a, inl = cv2.estimateAffinePartial2D(
            src, dst, method=cv2.RANSAC, ransacReprojThreshold=threshold, maxIters=max_iters, confidence=0.999
        )
        m = _h(a)
        if m is not None and model != "similarity":
            keep = inl.ravel() > 0
            m = fit_lsq(src[keep], dst[keep], model)
            inl = (residuals(m, src, dst) <= threshold) if m is not None else None
    if m is None or inl is None or not np.all(np.isfinite(m)):
        return None, none
    return m, np.asarray(inl).ravel() > 0


def select_model(
    src: np.ndarray, dst: np.ndarray, candidates: tuple[str, ...] = tuple(MODELS)
) -> tuple[str, np.ndarray]:
    """The model with the lowest BIC on these (inlier) correspondences.

    BIC = n log(RSS / n) + k log(n), n = 2 N residual coordinates, k the model's degrees
    of freedom (:data:`MODELS`); a small floor on RSS/n (0.01 px^2) keeps exact fits finite.

    Returns
    -------
    model : str
    matrix : (3, 3) float64
    """
    n = 2 * len(src)
    best: tuple[float, str, np.ndarray] | None = None
    for name in candidates:
        m = fit_lsq(src, dst, name)
        if m is None or n <= MODELS[name]:
            continue
        rss = float(np.sum(residuals(m, src, dst) ** 2))
        bic = n * np.log(max(rss / n, 1e-2)) + MODELS[name] * np.log(n)
        if best is None or bic < best[0]:
            best = (bic, name, m)
    if best is None:
        return "translation", np.eye(3)
    return best[1], best[2]


def select_model_gric(
    src: np.ndarray, dst: np.ndarray, threshold: float, candidates: tuple[str, ...] = tuple(MODELS)
) -> tuple[str, np.ndarray, np.ndarray]:
    """The model with the lowest GRIC (Torr 1998) on all correspondences, outliers included.

    GRIC = sum_i min(e_i^2 / sigma^2, 2 (r - d)) + k log(r n), with r = 4 (two image points
    per correspondence), d = 2 (every model here maps the plane to the plane), k the
    model's degrees of freedom and n the number of correspondences. The capped residual
    term makes the choice robust: a model is not rewarded for the points it leaves out
    nor punished without bound for outliers. sigma comes from the homography's inliers
    (median residual / 1.177, the median of a Rayleigh distribution).

    Returns
    -------
    model : str
    matrix : (3, 3) float64
        Least-squares fit on the model's own inliers.
    inliers : (N,) bool
    """
    n = len(src)
    none = np.zeros(n, bool)
    general, inl = fit_robust(src, dst, "homography", threshold)
    if general is None or inl.sum() < 8:
        return "translation", np.eye(3), none
    sigma = max(0.1, float(np.median(residuals(general, src[inl], dst[inl]))) / 1.177)
    cap = 2.0 * (4 - 2)
    best: tuple[float, str, np.ndarray, np.ndarray] | None = None
    for name in candidates:
        m, keep = (general, inl) if name == "homography" else fit_robust(src, dst, name, threshold)
        if m is None or keep.sum() <= MODELS[name]:
            continue
        m = fit_lsq(src[keep], dst[keep], name) if name != "homography" else fit_lsq(src[inl], dst[inl], name)
        if m is None:
            continue
        e2 = (residuals(m, src, dst) / sigma) ** 2
        gric = float(np.sum(np.minimum(e2, cap))) + MODELS[name] * np.log(4 * n)
        if best is None or gric < best[0]:
            best = (gric, name, m, residuals(m, src, dst) <= threshold)
    if best is None:
        return "translation", np.eye(3), none
    return best[1], best[2], best[3]
