"""Local refinement: a smoothed thin-plate spline on top of the global model.

Scenes that are not planar (terrain and buildings seen from two viewpoints, curved
tissue) leave a smooth residual field that no 3x3 model removes. The local model is
``x_f = q + f(q)``, ``q = H x_m``: the global model ``H`` (moving -> fixed), then a
displacement ``f`` in the fixed frame, a thin-plate spline (Bookstein 1989) with an
affine part, smoothed (Wahba 1990) so that it follows the field, not the noise of
single matches.

The pure functions here fit and evaluate it (:func:`fit_tps`, :class:`LocalWarp`), choose
it by cross-validation (:func:`cross_validate`, :func:`local_wins`) and filter
correspondences by their neighbours (:func:`consistent`); the pipeline stage that
re-matches densely around the global model is :func:`register.pipeline.refine_local`.
``docs/register.md`` gives the reasons and the measured numbers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .metrics import transform_points

__all__ = [
    "LocalFit",
    "LocalWarp",
    "best_smoothing",
    "consistent",
    "cross_validate",
    "fit_tps",
    "grid_step",
    "local_wins",
    "remap_maps",
    "warp_from",
]

#: Rows of points evaluated at once (bounds the (rows, centres) kernel matrix to ~50 MB).
_CHUNK = 4096
#: The inverse of the local model is iterated until it moves less than this (pixels).
INVERSE_TOLERANCE = 0.01
#: Centres whose spread is thinner than this (spline units, a hundredth of the diagonal) in some
#: direction are collinear: the affine part is undetermined and no spline is fitted.
MIN_SPREAD = 0.05


def _kernel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Thin-plate kernel r^2 log r between (N, 2) and (K, 2) points: (N, K) float64."""
    d2 = np.maximum(
        (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T),
        0.0,
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        k = 0.5 * d2 * np.log(d2)
    return np.where(d2 > 0, k, 0.0)


def _binned(u: np.ndarray, r: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean position and displacement per square cell of side ``cell``, and the count per cell."""
    key = np.floor(u / cell).astype(np.int64)
    _, inverse, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    mean_u = np.stack([np.bincount(inverse, u[:, i]) for i in (0, 1)], 1) / count[:, None]
    mean_r = np.stack([np.bincount(inverse, r[:, i]) for i in (0, 1)], 1) / count[:, None]
    return mean_u, mean_r, count.astype(np.float64)


@dataclass(frozen=True, eq=False)
class LocalWarp:
    """The local model ``x_f = q + f(q)``, ``q = matrix @ x_m``, ``f`` a thin-plate spline.

    With ``u = q / scale`` and ``c_i = centres[i] / scale``:
    ``f(q) = [1, u_x, u_y] @ affine + sum_i weights[i] * phi(|u - c_i|)``, ``phi(r) = r^2 ln r``.

    Attributes
    ----------
    matrix : (3, 3) float64
        The global model, moving -> fixed, full-resolution pixels.
    centres : (K, 2) float64
        Spline centres, fixed-frame pixels.
    weights : (K, 2) float64
    affine : (3, 2) float64
    scale : float
        Pixels per spline unit (a hundredth of the fixed image's diagonal).
    smoothing : float
        The smoothing it was fitted with (per centre: ``smoothing / matches in its cell``).
    """

    matrix: np.ndarray
    centres: np.ndarray
    weights: np.ndarray
    affine: np.ndarray
    scale: float
    smoothing: float

    def displacement(self, q: np.ndarray) -> np.ndarray:
        """``f(q)`` for (N, 2) fixed-frame points: (N, 2) float64."""
        q = np.asarray(q, np.float64).reshape(-1, 2)
        out = np.empty_like(q)
        c = self.centres / self.scale
        for s in range(0, len(q), _CHUNK):
            u = q[s : s + _CHUNK] / self.scale
            out[s : s + _CHUNK] = np.c_[np.ones(len(u)), u] @ self.affine + _kernel(u, c) @ self.weights
        return out

    def __call__(self, xy_moving: np.ndarray) -> np.ndarray:
        """Moving points (N, 2) mapped into the fixed frame: (N, 2) float64."""
        q = transform_points(self.matrix, xy_moving)
        return q + self.displacement(q) if len(q) else q

    def inverse_grid(
        self,
        out_size: tuple[int, int],
        step: int,
        out_to_fixed: np.ndarray | None = None,
        moving_to_out: np.ndarray | None = None,
        iterations: int = 20,
    ) -> np.ndarray:
        """Where each point of a grid over an output image comes from in the moving image.

        The grid holds the output pixels ``(j * step, i * step)``, reaching one step past the
        last pixel on the right and at the bottom. An output pixel ``p`` is the fixed-frame
        point ``x = out_to_fixed @ p`` (identity: the output is the fixed image at full
        resolution); ``q + f(q) = x`` is solved by the fixed point ``q <- x - f(q)`` (``f`` is
        smooth and small; until a step moves less than :data:`INVERSE_TOLERANCE`), and the
        moving point ``moving_to_out @ matrix^-1 @ q`` is returned.

        Returns
        -------
        (rows, cols, 2) float32
            Moving (x, y) per grid point, for :func:`remap_maps`.
        """
        h, w = out_size
        gy, gx = np.mgrid[0 : (h - 1) // step + 2, 0 : (w - 1) // step + 2].astype(np.float64) * step
        p = np.stack([gx.ravel(), gy.ravel()], 1)
        x = p if out_to_fixed is None else transform_points(out_to_fixed, p)
        q = x.copy()
        for _ in range(iterations):  # converges while |grad f| < 1 (a spline that does not fold)
            step = x - self.displacement(q) - q
            q += step
            if not len(q) or np.abs(step).max() < INVERSE_TOLERANCE:
                break
        back = np.linalg.inv(self.matrix)
        if moving_to_out is not None:
            back = np.asarray(moving_to_out, np.float64) @ back
        return transform_points(back, q).reshape(*gx.shape, 2).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "thin_plate_spline",
            "formula": "x_f = q + f(q), q = matrix @ x_m; u = q / scale, c = centres / scale; "
            "f(q) = [1, u_x, u_y] @ affine + sum_i weights_i * phi(|u - c_i|), phi(r) = r^2 ln r",
            "scale": self.scale,
            "smoothing": self.smoothing,
            "centres": self.centres.tolist(),
            "weights": self.weights.tolist(),
            "affine": self.affine.tolist(),
        }


def grid_step(out_size: tuple[int, int], points: float = 1e5) -> int:
    """Spacing of the :meth:`LocalWarp.inverse_grid` for an output image: 8 px, or more so that
    the grid has about ``points`` points (the spline is smooth over tens of pixels)."""
    return max(8, math.ceil(math.sqrt(out_size[0] * out_size[1] / points)))


def remap_maps(
    grid: np.ndarray, step: int, rows: tuple[int, int], cols: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps of the output pixels ``rows[0]:rows[1]`` x ``cols[0]:cols[1]``, bilinear in
    :meth:`LocalWarp.inverse_grid`.

    Returns
    -------
    map_x, map_y : (rows, cols) float32
        Moving-image coordinates.
    """
    ys = np.arange(rows[0], rows[1], dtype=np.float32) / step
    xs = np.arange(cols[0], cols[1], dtype=np.float32) / step
    xx, yy = np.broadcast_to(xs, (len(ys), len(xs))), np.broadcast_to(ys[:, None], (len(ys), len(xs)))
    xx, yy = np.ascontiguousarray(xx), np.ascontiguousarray(yy)
    return (
        cv2.remap(grid[..., 0], xx, yy, cv2.INTER_LINEAR),
        cv2.remap(grid[..., 1], xx, yy, cv2.INTER_LINEAR),
    )


def fit_tps(
    q: np.ndarray,
    r: np.ndarray,
    smoothing: float,
    scale: float,
    cell: float | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed thin-plate spline through displacements ``r`` at fixed-frame points ``q``.

    Solves ``(Phi + diag(lambda)) w + P a = r``, ``P^T w = 0`` with ``P = [1, u]``
    (as ``scipy.interpolate.RBFInterpolator(kernel="thin_plate_spline", degree=1)``).
    With ``cell`` (spline units), the matches are first averaged per square cell and a cell
    of n matches gets ``lambda = smoothing / n``: the cost then depends on the area, not
    on the number of matches.

    Parameters
    ----------
    q, r : (N, 2)
        Fixed-frame points (pixels) and their displacements (pixels).
    smoothing : float
    scale : float
        Pixels per spline unit.
    cell : float or None
        Cell side in spline units; None: one centre per match.

    Returns
    -------
    centres (K, 2) pixels, weights (K, 2), affine (3, 2)
        All zero (``f = 0``) when the centres are fewer than 3 or collinear (spread under
        :data:`MIN_SPREAD`), where the affine part is undetermined.
    """
    u = np.asarray(q, np.float64) / scale
    r = np.asarray(r, np.float64)
    if cell is not None:
        u, r, count = _binned(u, r, cell)
    else:
        count = np.ones(len(u))
    k = len(u)
    spread = np.linalg.svd(u - u.mean(0), compute_uv=False) / math.sqrt(max(k, 1)) if k else np.zeros(2)
    if k < 3 or spread.min() < MIN_SPREAD:  # collinear: f = 0 (the global model alone)
        return u * scale, np.zeros((k, 2)), np.zeros((3, 2))
    system = np.zeros((k + 3, k + 3))
    system[:k, :k] = _kernel(u, u) + np.diag(smoothing / count)
    poly = np.c_[np.ones(k), u]
    system[:k, k:] = poly
    system[k:, :k] = poly.T
    rhs = np.zeros((k + 3, 2))
    rhs[:k] = r
    try:
        solution = np.linalg.solve(system, rhs)
    except np.linalg.LinAlgError:  # singular despite the spread: the least-squares solution
        solution = np.linalg.lstsq(system, rhs, rcond=None)[0]
    return u * scale, solution[:k], solution[k:]


def warp_from(
    matrix: np.ndarray, q: np.ndarray, r: np.ndarray, smoothing: float, scale: float, cell: float | None
) -> LocalWarp:
    """The :class:`LocalWarp` of :func:`fit_tps` on top of ``matrix``."""
    centres, weights, affine = fit_tps(q, r, smoothing, scale, cell)
    return LocalWarp(np.asarray(matrix, np.float64), centres, weights, affine, float(scale), float(smoothing))


def cross_validate(
    q: np.ndarray,
    r: np.ndarray,
    smoothings: Sequence[float],
    folds: int,
    scale: float,
    cell: float | None,
    seed: int = 0,
) -> tuple[float, dict[float, float]]:
    """Held-out median residual of the global model alone and of the spline per smoothing.

    The correspondences are split into ``folds`` random folds (seeded); each fold is
    predicted by the spline fitted to the others.

    Parameters
    ----------
    q, r : (N, 2)
        Fixed-frame points and their residual displacements under the global model (pixels).

    Returns
    -------
    global_px : float
        Median |r| (what the global model leaves).
    local_px : dict
        Smoothing -> median held-out |r - f(q)|.
    """
    q, r = np.asarray(q, np.float64), np.asarray(r, np.float64)
    global_px = float(np.median(np.linalg.norm(r, axis=1))) if len(r) else float("nan")
    fold = np.random.default_rng(seed).permutation(len(q)) % folds
    held = {float(s): np.zeros(len(q)) for s in smoothings}
    for f in range(folds):
        train, test = fold != f, fold == f
        for s in held:
            warp = warp_from(np.eye(3), q[train], r[train], s, scale, cell)
            held[s][test] = np.linalg.norm(r[test] - warp.displacement(q[test]), axis=1)
    return global_px, {s: float(np.median(v)) for s, v in held.items()}


def best_smoothing(held_out: dict[float, float]) -> float:
    """The smoothing of the smallest finite held-out error (the first one when none is finite)."""
    return min(held_out, key=lambda s: held_out[s] if math.isfinite(held_out[s]) else math.inf)


def local_wins(global_px: float, local_px: dict[float, float], relative: float, absolute: float) -> bool:
    """Whether the best held-out spline error beats the global model's by both margins."""
    values = [v for v in local_px.values() if math.isfinite(v)]
    if not values or not math.isfinite(global_px):
        return False
    best = min(values)
    return best <= (1.0 - relative) * global_px and global_px - best >= absolute


def consistent(
    src: np.ndarray, vectors: np.ndarray, neighbours: int, tolerance: float, rounds: int = 2
) -> np.ndarray:
    """Correspondences whose residual vector agrees with their neighbours'.

    A match is kept when its vector is within ``tolerance`` of the median vector of its
    ``neighbours`` nearest kept matches (by position ``src``), in ``rounds`` passes: a smooth
    field has locally similar vectors; a wrong match stands out from its neighbours.

    Parameters
    ----------
    src : (N, 2)
    vectors : (N, 2)
    neighbours : int
    tolerance : float
        Same unit as ``vectors``.

    Returns
    -------
    (N,) bool
    """
    keep = np.ones(len(src), bool)
    for _ in range(rounds):
        idx = np.flatnonzero(keep)
        if len(idx) <= neighbours:
            return keep
        _, nn = cKDTree(src[idx]).query(src, k=neighbours + 1)
        near = idx[nn]
        own = near == np.arange(len(src))[:, None]
        v = np.where(own[..., None], np.nan, vectors[near])
        keep = np.linalg.norm(vectors - np.nanmedian(v, axis=1), axis=1) < tolerance
    return keep


@dataclass(frozen=True, eq=False)
class LocalFit:
    """What the local stage decided, for the report.

    Attributes
    ----------
    warp : LocalWarp or None
        The local model, or None when the global model stays.
    reason : str
        Why (e.g. ``"held-out 1.86 -> 1.51 px"``, ``"global model explains the inliers"``).
    global_px, local_px : float
        Held-out median residual of the inliers under the global model and the best
        spline (NaN when not measured).
    correspondences : int
        Dense correspondences the spline was fitted to (0 when none).
    """

    warp: LocalWarp | None
    reason: str
    global_px: float = float("nan")
    local_px: float = float("nan")
    correspondences: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "used": self.warp is not None,
            "reason": self.reason,
            "heldout_global_px": self.global_px,
            "heldout_local_px": self.local_px,
            "correspondences": self.correspondences,
            "smoothing": None if self.warp is None else self.warp.smoothing,
        }
