"""Local models: the :class:`LocalWarp` protocol and the grid their inverse is sampled on.

A local model refines the global 3x3 model where the scene is not planar: ``x_f = q + f(q)``,
``q = matrix @ x_m``, with ``f`` a smooth displacement field in the fixed frame. Everything
downstream of the fit (the warped image, the transform file, the viewer, the similarity
"after", the TRE) goes through this protocol; the models themselves are the entries of
:data:`register.local.LOCAL_MODELS`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, ClassVar, Protocol

import cv2
import numpy as np

from .geometry import transform_points

__all__ = [
    "INVERSE_TOLERANCE",
    "POINTS_TOLERANCE",
    "LocalWarp",
    "grid_step",
    "invert_on_grid",
    "remap_maps",
    "solve_field",
]

#: Each point of a local model's inverse grid is iterated until its step is below this (pixels):
#: measured on the benchmark's local models, the inverse is then within 0.0006 px of exact.
INVERSE_TOLERANCE = 0.002
#: Points are inverted through a local model until ``q + f(q)`` is this close to them (pixels).
POINTS_TOLERANCE = 1e-5
#: Fixed-point steps before :func:`solve_field` switches to Newton's method, and steps in all.
_FIXED_POINT_STEPS, _MAX_STEPS = 8, 60
#: Finite-difference step (pixels) of the Jacobian of ``f`` in Newton's method.
_JACOBIAN_STEP = 1e-3


class LocalWarp(Protocol):
    """A local model on top of a global one: ``x_f = q + f(q)``, ``q = matrix @ x_m``.

    Attributes
    ----------
    kind : str
        Its name in :data:`register.local.LOCAL_MODELS` and in ``transform.json`` (``local.kind``).
    matrix : (3, 3) float64
        The global model, moving -> fixed, full-resolution pixels.
    smoothing : float
        The regularisation it was fitted with (chosen by cross-validation).
    """

    kind: ClassVar[str]

    @property
    def matrix(self) -> np.ndarray: ...

    @property
    def smoothing(self) -> float: ...

    @classmethod
    def fit(
        cls,
        matrix: np.ndarray,
        q: np.ndarray,
        r: np.ndarray,
        smoothing: float,
        scale: float,
        cell: float | None,
    ) -> LocalWarp:
        """The model on top of ``matrix`` whose field ``f`` follows displacements ``r`` at ``q``.

        Parameters
        ----------
        matrix : (3, 3)
            Global model, moving -> fixed.
        q, r : (N, 2)
            Fixed-frame points (``matrix`` applied to moving points) and the displacements
            to their fixed points, pixels.
        smoothing : float
            Regularisation (larger: smoother).
        scale : float
            Pixels per model unit (a hundredth of the fixed image's diagonal).
        cell : float or None
            Matches are averaged per square cell of this side (model units) first; None: not.
        """
        ...

    @classmethod
    def from_dict(cls, payload: Mapping[str, Any], matrix: np.ndarray) -> LocalWarp:
        """The model from its :meth:`to_dict` payload and the global ``matrix`` it refines."""
        ...

    def displacement(self, q: np.ndarray) -> np.ndarray:
        """``f(q)`` for (N, 2) fixed-frame points: (N, 2) float64."""
        ...

    def map_points(self, xy_moving: np.ndarray) -> np.ndarray:
        """Moving points (N, 2) in the fixed frame: (N, 2) float64."""
        ...

    def inverse_grid(
        self,
        out_size: tuple[int, int],
        step: int,
        out_to_fixed: np.ndarray | None = None,
        moving_to_out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Moving (x, y) of each point of a grid over an output image: (rows, cols, 2) float32
        (see :func:`invert_on_grid`)."""
        ...

    def rescaled(self, moving_resize: np.ndarray, fixed_resize: np.ndarray) -> LocalWarp:
        """The same mapping between the two images resized: ``x' = resize @ x`` in each frame.

        Parameters
        ----------
        moving_resize, fixed_resize : (3, 3)
            Axis-aligned scale and shift, ``[[sx, 0, tx], [0, sy, ty], [0, 0, 1]]`` (for
            ``cv2.resize``: ``t = 0.5 s - 0.5``). The model's matrix becomes
            ``fixed_resize @ matrix @ moving_resize^-1`` and its field follows exactly.
        """
        ...

    def to_dict(self) -> dict[str, Any]:
        """JSON types, with ``kind``: the ``local`` entry of ``transform.json``."""
        ...


def invert_on_grid(
    displacement: Callable[[np.ndarray], np.ndarray],
    matrix: np.ndarray,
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
    smooth and small), each point until its own step is below :data:`INVERSE_TOLERANCE`
    (``f`` is evaluated only where the points still move), and the moving point
    ``moving_to_out @ matrix^-1 @ q`` is returned.

    Parameters
    ----------
    displacement : callable
        ``f``: (N, 2) fixed-frame points -> (N, 2) displacements.
    matrix : (3, 3)
        The global model, moving -> fixed.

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
    active = np.arange(len(q))
    for _ in range(iterations):  # converges while |grad f| < 1 (a field that does not fold)
        if not len(active):
            break
        move = x[active] - displacement(q[active]) - q[active]
        q[active] += move
        active = active[~(np.abs(move).max(1) < INVERSE_TOLERANCE)]  # NaN stays active
    back = np.linalg.inv(matrix)
    if moving_to_out is not None:
        back = np.asarray(moving_to_out, np.float64) @ back
    return transform_points(back, q).reshape(*gx.shape, 2).astype(np.float32)


def solve_field(
    displacement: Callable[[np.ndarray], np.ndarray], x: np.ndarray, tolerance: float = POINTS_TOLERANCE
) -> np.ndarray:
    """The points ``q`` with ``q + f(q) = x``: the inverse of a local model's field, point by point.

    Fixed-point steps ``q <- x - f(q)`` first (one evaluation of ``f`` each; they converge as
    fast as ``|grad f|`` is small), then Newton's method with a finite-difference Jacobian for
    the points left, until ``|q + f(q) - x| < tolerance`` everywhere; each step works on the
    points not yet converged only.

    Parameters
    ----------
    displacement : callable
        ``f``: (N, 2) fixed-frame points -> (N, 2) displacements.
    x : (N, 2)
        Fixed-frame points, pixels.

    Returns
    -------
    (N, 2) float64
        ``q``; NaN for a point that did not converge (where the field folds).
    """
    x = np.asarray(x, np.float64).reshape(-1, 2)
    q = x.copy()
    active = np.arange(len(x))
    for step in range(_MAX_STEPS):
        if not len(active):
            return q
        qa = q[active]
        fq = displacement(qa)
        residual = qa + fq - x[active]
        moving = ~(np.abs(residual).max(1) < tolerance)  # NaN stays in, and ends NaN
        active, qa, fq, residual = active[moving], qa[moving], fq[moving], residual[moving]
        if step < _FIXED_POINT_STEPS:
            q[active] = qa - residual
            continue
        h = _JACOBIAN_STEP
        jx = (displacement(qa + np.array([h, 0.0])) - fq) / h
        jy = (displacement(qa + np.array([0.0, h])) - fq) / h
        a, b, c, d = 1.0 + jx[:, 0], jy[:, 0], jx[:, 1], 1.0 + jy[:, 1]
        det = a * d - b * c
        ok = np.abs(det) > 1e-12
        det = np.where(ok, det, 1.0)
        newton = (
            np.c_[d * residual[:, 0] - b * residual[:, 1], a * residual[:, 1] - c * residual[:, 0]]
            / det[:, None]
        )
        q[active] = qa - np.where(ok[:, None], newton, residual)
    if len(active):  # a last check of the final step
        bad = np.abs(q[active] + displacement(q[active]) - x[active]).max(1) >= tolerance
        q[active[bad | ~np.isfinite(q[active]).all(1)]] = np.nan
    return q


def grid_step(out_size: tuple[int, int], points: float = 1e5) -> int:
    """Spacing of the inverse grid (:meth:`LocalWarp.inverse_grid`) for an output image: 8 px, or
    more so that the grid has about ``points`` points (a local model is smooth over tens of pixels)."""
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
