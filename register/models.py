"""Global motion models: the table :data:`MODELS`, their fits, and the choice between them.

Every function takes correspondences ``src`` (moving) and ``dst`` (fixed) as
(N, 2) float32 pixels and returns a 3x3 float64 matrix mapping src to dst.

A new model is one entry of :data:`MODELS` (its least-squares and robust fits, its
degrees of freedom, its ECC motion); the configuration, the command line's choices and
the model selection read the table.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "CAUCHY_SCALE",
    "GENERAL",
    "MODELS",
    "WORKING",
    "Model",
    "fit_cauchy",
    "fit_lsq",
    "fit_robust",
    "residuals",
    "select_model",
    "select_model_gric",
]

#: A least-squares fit: (src, dst) float64 with at least ``min_points`` rows, and (N,) positive
#: weights or None (all equal) -> matrix or None.
LeastSquares = Callable[[np.ndarray, np.ndarray, np.ndarray | None], np.ndarray | None]
#: A robust estimator: (src, dst float32, threshold px, max_iters) -> (matrix or None, inlier flags
#: as OpenCV returns them, or None).
Robust = Callable[[np.ndarray, np.ndarray, float, int], tuple[np.ndarray | None, np.ndarray | None]]


@dataclass(frozen=True)
class Model:
    """A global motion model (one entry of :data:`MODELS`).

    Attributes
    ----------
    dof : int
        Degrees of freedom (the BIC and GRIC penalties).
    min_points : int
        Correspondences of a minimal sample: fewer and the least-squares fit is undetermined;
        a robust fit needs more than this, to have something to reject.
    fit : callable
        Least-squares fit, weighted on request (:data:`LeastSquares`).
    robust : callable
        Robust estimator (:data:`Robust`), OpenCV's where it has one for the model.
    refit : bool
        The robust estimator fits a more general model: its inliers are refitted with ``fit``
        and counted again.
    ecc_motion : int or None
        ``cv2.MOTION_*`` of ECC refinement; None when ECC cannot keep the model's constraints.
    """

    dof: int
    min_points: int
    fit: LeastSquares
    robust: Robust
    refit: bool = False
    ecc_motion: int | None = None


def _h(affine: np.ndarray | None) -> np.ndarray | None:
    return None if affine is None else np.vstack([np.asarray(affine, np.float64), [0.0, 0.0, 1.0]])


def residuals(matrix: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(N,) distances between ``matrix`` applied to ``src`` and ``dst``."""
    if len(src) == 0:
        return np.zeros(0)
    p = cv2.perspectiveTransform(np.asarray(src, np.float64)[None], matrix)[0]
    return np.linalg.norm(p - dst, axis=1)


def _umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool, w: np.ndarray | None) -> np.ndarray:
    # Umeyama (1991): the least-squares rotation (and scale) between two point sets, each
    # correspondence weighted by w.
    w = np.full(len(src), 1.0 / len(src)) if w is None else w / w.sum()
    ms, md = w @ src, w @ dst
    s, d = src - ms, dst - md
    u, sig, vt = np.linalg.svd(d.T @ (w[:, None] * s))
    e = np.diag([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    r = u @ e @ vt
    c = float(np.trace(np.diag(sig) @ e) / max(w @ np.sum(s**2, 1), 1e-12)) if with_scale else 1.0
    m = np.eye(3)
    m[:2, :2] = c * r
    m[:2, 2] = md - c * r @ ms
    return m


def _lsq_translation(src: np.ndarray, dst: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    m = np.eye(3)
    m[:2, 2] = np.average(dst - src, axis=0, weights=w)
    return m


def _lsq_rigid(src: np.ndarray, dst: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    return _umeyama(src, dst, False, w)


def _lsq_similarity(src: np.ndarray, dst: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    return _umeyama(src, dst, True, w)


def _lsq_affine(src: np.ndarray, dst: np.ndarray, w: np.ndarray | None = None) -> np.ndarray | None:
    a = np.hstack([src, np.ones((len(src), 1))])
    root = np.ones((len(src), 1)) if w is None else np.sqrt(w)[:, None]
    sol, _, rank, _ = np.linalg.lstsq(root * a, root * dst, rcond=None)
    return _h(sol.T) if rank == 3 else None


def _normalising(xy: np.ndarray, w: np.ndarray) -> np.ndarray:
    # Hartley's normalisation, weighted: centroid to the origin, mean distance sqrt(2).
    c = w @ xy / w.sum()
    spread = max(float(w @ np.linalg.norm(xy - c, axis=1) / w.sum()), 1e-12)
    k = math.sqrt(2.0) / spread
    return np.array([[k, 0.0, -k * c[0]], [0.0, k, -k * c[1]], [0.0, 0.0, 1.0]])


def _lsq_homography(src: np.ndarray, dst: np.ndarray, w: np.ndarray | None = None) -> np.ndarray | None:
    if w is None:
        h, _ = cv2.findHomography(src, dst, 0)
        return None if h is None else h / h[2, 2]
    # Weighted normalised DLT (Hartley and Zisserman, algorithm 4.2): OpenCV's fit takes no weights.
    ts, td = _normalising(src, w), _normalising(dst, w)
    p = src @ ts[:2, :2].T + ts[:2, 2]
    q = dst @ td[:2, :2].T + td[:2, 2]
    one, zero = np.ones(len(p)), np.zeros((len(p), 3))
    ph = np.c_[p, one]
    rows = (
        np.vstack([np.c_[zero, -ph, q[:, 1:2] * ph], np.c_[ph, zero, -q[:, 0:1] * ph]])
        * np.sqrt(np.r_[w, w])[:, None]
    )
    _, sv, vt = np.linalg.svd(rows, full_matrices=False)
    if sv[-2] <= 1e-12 * sv[0]:
        return None
    h = np.linalg.solve(td, vt[-1].reshape(3, 3) @ ts)
    return None if abs(h[2, 2]) < 1e-12 else h / h[2, 2]


def _robust_homography(
    src: np.ndarray, dst: np.ndarray, threshold: float, max_iters: int
) -> tuple[np.ndarray | None, np.ndarray | None]:
    m, inl = cv2.findHomography(src, dst, cv2.USAC_MAGSAC, threshold, maxIters=max_iters, confidence=0.999)
    return (None if m is None else m / m[2, 2]), inl


def _robust_affine(
    src: np.ndarray, dst: np.ndarray, threshold: float, max_iters: int
) -> tuple[np.ndarray | None, np.ndarray | None]:
    a, inl = cv2.estimateAffine2D(
        src,
        dst,
        method=cv2.USAC_MAGSAC,
        ransacReprojThreshold=threshold,
        maxIters=max_iters,
        confidence=0.999,
    )
    return _h(a), inl


def _robust_similarity(
    src: np.ndarray, dst: np.ndarray, threshold: float, max_iters: int
) -> tuple[np.ndarray | None, np.ndarray | None]:
    a, inl = cv2.estimateAffinePartial2D(
        src, dst, method=cv2.RANSAC, ransacReprojThreshold=threshold, maxIters=max_iters, confidence=0.999
    )
    return _h(a), inl


#: The global motion models, simplest first. OpenCV has no robust estimator for translations
#: and rigid motions: the similarity's inliers are refitted. ECC's affine motion would add to
#: a similarity the shear it forbids, so similarities get no ECC.
MODELS: dict[str, Model] = {
    "translation": Model(2, 1, _lsq_translation, _robust_similarity, True, cv2.MOTION_TRANSLATION),
    "rigid": Model(3, 2, _lsq_rigid, _robust_similarity, True, cv2.MOTION_EUCLIDEAN),
    "similarity": Model(4, 2, _lsq_similarity, _robust_similarity),
    "affine": Model(6, 3, _lsq_affine, _robust_affine, ecc_motion=cv2.MOTION_AFFINE),
    "homography": Model(8, 4, _lsq_homography, _robust_homography, ecc_motion=cv2.MOTION_HOMOGRAPHY),
}
#: The most general model: GRIC's reference fit and the last guided round of ``model="auto"``.
GENERAL = "homography"
#: The model the search refines with when the model is chosen afterwards (``model="auto"``).
WORKING = "affine"
_SIMPLEST = next(iter(MODELS))


def fit_lsq(
    src: np.ndarray, dst: np.ndarray, model: str, weights: np.ndarray | None = None
) -> np.ndarray | None:
    """Least-squares fit of ``model``, each correspondence weighted by ``weights`` ((N,) positive,
    or None: all equal); None when there are too few points or they are degenerate."""
    spec = MODELS[model]
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    if len(src) < spec.min_points:
        return None
    return spec.fit(src, dst, None if weights is None else np.asarray(weights, np.float64))


#: Cauchy's scale for 95 % efficiency under Gaussian noise (Holland and Welsch 1977), in units
#: of the noise's standard deviation per coordinate.
CAUCHY_SCALE = 2.385


def fit_cauchy(
    src: np.ndarray,
    dst: np.ndarray,
    model: str,
    start: np.ndarray,
    sigma: float,
    iterations: int = 50,
    tolerance: float = 1e-4,
) -> np.ndarray:
    """M-estimate of ``model`` on every correspondence: Cauchy's loss of the residuals, at scale
    :data:`CAUCHY_SCALE` x ``sigma``, by iteratively reweighted least squares from ``start``.

    A least-squares fit to the inliers of a hard threshold jumps when a correspondence crosses
    the threshold; the M-estimate gives each one a weight that falls smoothly with its residual
    (1 / (1 + (r / c)^2)), so it moves with the data. For the homography the weighted fit is the
    normalised DLT, which minimises an algebraic error.

    Parameters
    ----------
    src, dst : (N, 2) array
        Moving and fixed points.
    model : str
        A key of :data:`MODELS`.
    start : (3, 3) array
        The fit to start from (the least-squares fit on the robust fit's inliers).
    sigma : float
        The noise's standard deviation per coordinate, px.
    iterations : int
        At most this many reweightings.
    tolerance : float
        Stop when no point moves by more than this many px between iterations.

    Returns
    -------
    (3, 3) float64
        ``start`` when a weighted fit is degenerate.
    """
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    c = CAUCHY_SCALE * sigma
    matrix = np.asarray(start, np.float64)
    if len(src) <= MODELS[model].min_points or not c > 0:
        return matrix
    at = cv2.perspectiveTransform(src[None], matrix)[0]
    for _ in range(iterations):
        weights = 1.0 / (1.0 + (np.linalg.norm(at - dst, axis=1) / c) ** 2)
        new = fit_lsq(src, dst, model, weights)
        if new is None or not np.all(np.isfinite(new)):
            return matrix
        moved_to = cv2.perspectiveTransform(src[None], new)[0]
        step = float(np.max(np.abs(moved_to - at)))
        matrix, at = new, moved_to
        if step <= tolerance:
            break
    return matrix


def fit_robust(
    src: np.ndarray, dst: np.ndarray, model: str, threshold: float, max_iters: int = 5000
) -> tuple[np.ndarray | None, np.ndarray]:
    """Robust fit of ``model`` (USAC MAGSAC++ where OpenCV has it, else RANSAC).

    Returns
    -------
    matrix : (3, 3) float64 or None
    inliers : (N,) bool
    """
    spec = MODELS[model]
    n = len(src)
    none = np.zeros(n, bool)
    src = np.ascontiguousarray(src, np.float32).reshape(-1, 2)
    dst = np.ascontiguousarray(dst, np.float32).reshape(-1, 2)
    if n <= spec.min_points:
        return None, none
    m, inl = spec.robust(src, dst, threshold, max_iters)
    if m is not None and inl is not None and spec.refit:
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
        dof = MODELS[name].dof
        if m is None or n <= dof:
            continue
        rss = float(np.sum(residuals(m, src, dst) ** 2))
        bic = n * np.log(max(rss / n, 1e-2)) + dof * np.log(n)
        if best is None or bic < best[0]:
            best = (bic, name, m)
    if best is None:
        return _SIMPLEST, np.eye(3)
    return best[1], best[2]


def select_model_gric(
    src: np.ndarray, dst: np.ndarray, threshold: float, candidates: tuple[str, ...] = tuple(MODELS)
) -> tuple[str, np.ndarray, np.ndarray]:
    """The model with the lowest GRIC (Torr 1998) on all correspondences, outliers included.

    GRIC = sum_i min(e_i^2 / sigma^2, 2 (r - d)) + k log(r n), with r = 4 (two image points
    per correspondence), d = 2 (every model here maps the plane to the plane), k the
    model's degrees of freedom and n the number of correspondences. The capped residual
    term makes the choice robust: a model is not rewarded for the points it leaves out
    nor punished without bound for outliers. sigma comes from the most general model's
    (:data:`GENERAL`) inliers (median residual / 1.177, the median of a Rayleigh distribution).

    Returns
    -------
    model : str
    matrix : (3, 3) float64
        The chosen model's M-estimate on every correspondence (:func:`fit_cauchy`, at that
        sigma), from its least-squares fit on its own inliers.
    inliers : (N,) bool
    """
    n = len(src)
    none = np.zeros(n, bool)
    general, inl = fit_robust(src, dst, GENERAL, threshold)
    if general is None or inl.sum() < 8:
        return _SIMPLEST, np.eye(3), none
    sigma = max(0.1, float(np.median(residuals(general, src[inl], dst[inl]))) / 1.177)
    cap = 2.0 * (4 - 2)
    best: tuple[float, str, np.ndarray] | None = None
    for name in candidates:
        dof = MODELS[name].dof
        robust, keep = (general, inl) if name == GENERAL else fit_robust(src, dst, name, threshold)
        if robust is None or keep.sum() <= dof:
            continue
        m = fit_lsq(src[keep], dst[keep], name)
        if m is None:
            continue
        e2 = (residuals(m, src, dst) / sigma) ** 2
        gric = float(np.sum(np.minimum(e2, cap))) + dof * np.log(4 * n)
        if best is None or gric < best[0]:
            best = (gric, name, m)
    if best is None:
        return _SIMPLEST, np.eye(3), none
    _, name, m = best
    m = fit_cauchy(src, dst, name, m, sigma)
    return name, m, residuals(m, src, dst) <= threshold
