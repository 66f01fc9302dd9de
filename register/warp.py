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

__all__ = ["INVERSE_TOLERANCE", "LocalWarp", "grid_step", "invert_on_grid", "remap_maps"]

#: The inverse of a local model is iterated until it moves less than this (pixels).
INVERSE_TOLERANCE = 0.01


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
    smooth and small; until a step moves less than :data:`INVERSE_TOLERANCE`), and the
    moving point ``moving_to_out @ matrix^-1 @ q`` is returned.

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
    for _ in range(iterations):  # converges while |grad f| < 1 (a field that does not fold)
        move = x - displacement(q) - q
        q += move
        if not len(q) or np.abs(move).max() < INVERSE_TOLERANCE:
            break
    back = np.linalg.inv(matrix)
    if moving_to_out is not None:
        back = np.asarray(moving_to_out, np.float64) @ back
    return transform_points(back, q).reshape(*gx.shape, 2).astype(np.float32)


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
