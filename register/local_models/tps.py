"""The thin-plate spline local model: a smoothed spline displacement on top of the global model.

``x_f = q + f(q)``, ``q = H x_m``: the global model ``H`` (moving -> fixed), then a
displacement ``f`` in the fixed frame, a thin-plate spline (Bookstein 1989) with an
affine part, smoothed (Wahba 1990) so that it follows the field, not the noise of
single matches. :class:`ThinPlateSpline` is :data:`MODEL`, the entry ``thin_plate_spline`` of
:data:`register.local_models.LOCAL_MODELS` (the default), and follows
:class:`register.warp.LocalWarp`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ahfd.parallel import pmap, scratch

from ..geometry import transform_points
from ..warp import invert_on_grid

__all__ = ["MIN_SPREAD", "MODEL", "ThinPlateSpline", "fit_tps", "fit_tps_smoothings"]

#: Rows of points evaluated at once, one task of the shared pool each (bounds each thread's
#: (rows, centres) kernel matrix to ~12 MB; a fixed size, so results do not depend on the threads).
_CHUNK = 1024
#: Centres whose spread is thinner than this (spline units, a hundredth of the diagonal) in some
#: direction are collinear: the affine part is undetermined and no spline is fitted.
MIN_SPREAD = 0.05
#: The formula of ``transform.json``'s ``local`` entry.
FORMULA = (
    "x_f = q + f(q), q = matrix @ x_m; u = q / scale, c = centres / scale; "
    "f(q) = [1, u_x, u_y] @ affine + sum_i weights_i * phi(|u - c_i|), phi(r) = r^2 ln r"
)


def _kernel(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Thin-plate kernel r^2 log r between (N, 2) and (K, 2) points: (N, K) float64.

    ``0.5 d2 ln d2`` with ``d2 = max(|a|^2 + |b|^2 - 2 a.b, 0)``, 0 where ``d2`` is not positive:
    the same operations on the same values as written out, in ``out`` (N, K) and a per-thread
    scratch buffer, since fresh arrays of this size cost more in page faults than the arithmetic
    (measured: 5000 x 500 points 49 ms against 6 ms, before the logarithm).
    """
    k = np.matmul(a, b.T, out=out)
    d2 = scratch("tps_d2", k.shape, np.float64)
    np.add((a * a).sum(1)[:, None], (b * b).sum(1)[None, :], out=d2)
    k *= 2.0
    d2 -= k
    np.maximum(d2, 0.0, out=d2)
    with np.errstate(divide="ignore", invalid="ignore"):
        np.log(d2, out=k)
        d2 *= 0.5  # exact: d2 is 0 or far from the subnormals (a difference of normal numbers)
        k *= d2
    k[~(d2 > 0)] = 0.0
    return k


def _binned(u: np.ndarray, r: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean position and displacement per square cell of side ``cell``, and the count per cell."""
    key = np.floor(u / cell).astype(np.int64)
    # One integer per cell, ordered as the (column, row) pairs are (np.unique's rows, sorted
    # lexicographically, without its slow row comparison).
    key -= key.min(0) if len(key) else 0
    flat = key[:, 0] * (int(key[:, 1].max(initial=0)) + 1) + key[:, 1]
    _, inverse, count = np.unique(flat, return_inverse=True, return_counts=True)
    mean_u = np.stack([np.bincount(inverse, u[:, i]) for i in (0, 1)], 1) / count[:, None]
    mean_r = np.stack([np.bincount(inverse, r[:, i]) for i in (0, 1)], 1) / count[:, None]
    return mean_u, mean_r, count.astype(np.float64)


def _displacements(splines: Sequence[ThinPlateSpline], q: np.ndarray) -> list[np.ndarray]:
    """``f(q)`` of splines with the same centres and scale, the kernel matrix computed once per
    chunk of :data:`_CHUNK` points (the chunks spread over the shared pool)."""
    q = np.asarray(q, np.float64).reshape(-1, 2)
    scale = np.asarray(splines[0].scale, np.float64)
    c = splines[0].centres / scale

    def chunk(s: int) -> list[np.ndarray]:
        u = q[s : s + _CHUNK] / scale
        poly = np.c_[np.ones(len(u)), u]
        kernel = _kernel(u, c, scratch("tps_kernel", (len(u), len(c)), np.float64))
        return [poly @ spline.affine + kernel @ spline.weights for spline in splines]

    parts = pmap(chunk, range(0, len(q), _CHUNK))
    if not parts:
        return [np.empty_like(q) for _ in splines]
    return [np.concatenate(p) for p in zip(*parts, strict=True)]


@dataclass(frozen=True, eq=False)
class ThinPlateSpline:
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
    scale : float or (float, float)
        Pixels per spline unit (a hundredth of the fixed image's diagonal); a pair (x, y) after
        :meth:`rescaled` by different factors in x and y (``u = q / scale`` per axis).
    smoothing : float
        The smoothing it was fitted with (per centre: ``smoothing / matches in its cell``).
    """

    kind: ClassVar[str] = "thin_plate_spline"

    matrix: np.ndarray
    centres: np.ndarray
    weights: np.ndarray
    affine: np.ndarray
    scale: float | tuple[float, float]
    smoothing: float

    @classmethod
    def fit(
        cls,
        matrix: np.ndarray,
        q: np.ndarray,
        r: np.ndarray,
        smoothing: float,
        scale: float,
        cell: float | None,
    ) -> ThinPlateSpline:
        """The spline of :func:`fit_tps` on top of ``matrix`` (see :meth:`register.warp.LocalWarp.fit`)."""
        centres, weights, affine = fit_tps(q, r, smoothing, scale, cell)
        return cls(np.asarray(matrix, np.float64), centres, weights, affine, float(scale), float(smoothing))

    @classmethod
    def from_dict(cls, payload: Mapping[str, Any], matrix: np.ndarray) -> ThinPlateSpline:
        """The spline of a :meth:`to_dict` payload, on top of ``matrix`` (``transform.json``'s)."""
        scale = payload["scale"]
        return cls(
            np.asarray(matrix, np.float64),
            np.asarray(payload["centres"], np.float64).reshape(-1, 2),
            np.asarray(payload["weights"], np.float64).reshape(-1, 2),
            np.asarray(payload["affine"], np.float64).reshape(3, 2),
            (float(scale[0]), float(scale[1])) if isinstance(scale, (list, tuple)) else float(scale),
            float(payload["smoothing"]),
        )

    def displacement(self, q: np.ndarray) -> np.ndarray:
        """``f(q)`` for (N, 2) fixed-frame points: (N, 2) float64."""
        return _displacements([self], q)[0]

    @classmethod
    def fit_predict(
        cls,
        q: np.ndarray,
        r: np.ndarray,
        at: np.ndarray,
        smoothings: Sequence[float],
        scale: float,
        cell: float | None,
    ) -> list[np.ndarray]:
        """``f(at)`` of the spline fitted to ``(q, r)`` with each of ``smoothings`` (on the identity).

        The same values as ``fit(np.eye(3), q, r, s, scale, cell).displacement(at)`` for each
        ``s``, with the cells, the kernel matrix of the centres and that of ``at`` computed once
        (cross-validation, :func:`register.local.cross_validate`).
        """
        splines = [
            cls(np.eye(3), centres, weights, affine, float(scale), float(s))
            for s, (centres, weights, affine) in zip(
                smoothings, fit_tps_smoothings(q, r, smoothings, scale, cell), strict=True
            )
        ]
        return _displacements(splines, at)

    def map_points(self, xy_moving: np.ndarray) -> np.ndarray:
        """Moving points (N, 2) mapped into the fixed frame: (N, 2) float64."""
        q = transform_points(self.matrix, xy_moving)
        return q + self.displacement(q) if len(q) else q

    def inverse_grid(
        self,
        out_size: tuple[int, int],
        step: int,
        out_to_fixed: np.ndarray | None = None,
        moving_to_out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Moving (x, y) per point of a grid over an output image (:func:`register.warp.invert_on_grid`)."""
        return invert_on_grid(self.displacement, self.matrix, out_size, step, out_to_fixed, moving_to_out)

    def rescaled(self, moving_resize: np.ndarray, fixed_resize: np.ndarray) -> ThinPlateSpline:
        """The same mapping between the images resized (:meth:`register.warp.LocalWarp.rescaled`), exactly.

        In the resized fixed frame ``q' = S q`` (``S`` = ``fixed_resize``, linear part ``A``) the field
        is ``f'(q') = A f(S^-1 q')``: the centres move with ``S``, the scale is multiplied by ``A``'s
        diagonal (so ``u - c_i`` is unchanged), the affine part's constant absorbs the shift, and the
        weights and affine part are multiplied by ``A``.
        """
        fixed_resize = np.asarray(fixed_resize, np.float64)
        gain, shift = np.diag(fixed_resize)[:2], fixed_resize[:2, 2]
        scale = np.asarray(self.scale, np.float64) * gain
        affine = self.affine.copy()
        affine[0] -= (shift / scale) @ affine[1:]
        new_scale: float | tuple[float, float] = (
            float(scale[0]) if scale[0] == scale[1] else (float(scale[0]), float(scale[1]))
        )
        return ThinPlateSpline(
            fixed_resize @ self.matrix @ np.linalg.inv(np.asarray(moving_resize, np.float64)),
            self.centres * gain + shift,
            self.weights * gain,
            affine * gain,
            new_scale,
            self.smoothing,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "formula": FORMULA,
            "scale": list(self.scale) if isinstance(self.scale, tuple) else self.scale,
            "smoothing": self.smoothing,
            "centres": self.centres.tolist(),
            "weights": self.weights.tolist(),
            "affine": self.affine.tolist(),
        }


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
    return fit_tps_smoothings(q, r, (smoothing,), scale, cell)[0]


def fit_tps_smoothings(
    q: np.ndarray,
    r: np.ndarray,
    smoothings: Sequence[float],
    scale: float,
    cell: float | None,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`fit_tps` for each of ``smoothings`` on the same points: the cells and the kernel
    matrix are computed once (only the diagonal depends on the smoothing).

    Returns
    -------
    list of (centres, weights, affine)
        One per smoothing, in order; the centres are one shared array.
    """
    u = np.asarray(q, np.float64) / scale
    r = np.asarray(r, np.float64)
    if cell is not None:
        u, r, count = _binned(u, r, cell)
    else:
        count = np.ones(len(u))
    k = len(u)
    centres = u * scale
    spread = np.linalg.svd(u - u.mean(0), compute_uv=False) / math.sqrt(max(k, 1)) if k else np.zeros(2)
    if k < 3 or spread.min() < MIN_SPREAD:  # collinear: f = 0 (the global model alone)
        return [(centres, np.zeros((k, 2)), np.zeros((3, 2))) for _ in smoothings]
    kernel = _kernel(u, u)
    poly = np.c_[np.ones(k), u]
    rhs = np.zeros((k + 3, 2))
    rhs[:k] = r
    out = []
    for smoothing in smoothings:
        system = np.zeros((k + 3, k + 3))
        system[:k, :k] = kernel + np.diag(smoothing / count)
        system[:k, k:] = poly
        system[k:, :k] = poly.T
        try:
            solution = np.linalg.solve(system, rhs)
        except np.linalg.LinAlgError:  # singular despite the spread: the least-squares solution
            solution = np.linalg.lstsq(system, rhs, rcond=None)[0]
        out.append((centres, solution[:k], solution[k:]))
    return out


#: This module's entry in :data:`register.local_models.LOCAL_MODELS`.
MODEL = ThinPlateSpline
