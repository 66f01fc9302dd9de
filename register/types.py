"""Typed results of the registration."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .geometry import transform_points
from .local import LocalFit
from .synthesis import ViewRetry
from .transform import Transform
from .warp import LocalWarp

__all__ = ["STATUSES", "TRE", "Overlap", "Registration"]

#: ``ok``: the transform is supported by the evidence; ``low_confidence``: a transform was found
#: but the evidence is thin (see ``reasons``); ``failed``: no transform could be supported.
STATUSES = ("ok", "low_confidence", "failed")


@dataclass(frozen=True)
class Overlap:
    """Similarity of the fixed image and the (warped) moving image where both have content.

    Attributes
    ----------
    fraction : float
        Overlap area over the fixed image's content area.
    ncc : float
        Normalised cross-correlation of the grey levels in the overlap, in [-1, 1].
    mi : float
        Mutual information (nats, 32 x 32 bins) of the grey levels in the overlap.
    """

    fraction: float
    ncc: float
    mi: float

    def to_dict(self) -> dict[str, float]:
        return {"fraction": self.fraction, "ncc": self.ncc, "mi": self.mi}


@dataclass(frozen=True, eq=False)
class TRE:
    """Target registration error of corresponding points.

    Attributes
    ----------
    errors : (N,) float64
        Distance, fixed-image pixels, between each transformed moving point and its fixed point.
    median, mean, max : float
    rtre : float
        ``median`` over the fixed image's diagonal (relative TRE, as ANHIR reports it).
    """

    errors: np.ndarray
    median: float
    mean: float
    max: float
    rtre: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "points": int(self.errors.size),
            "median_px": self.median,
            "mean_px": self.mean,
            "max_px": self.max,
            "median_rtre": self.rtre,
            "errors_px": [round(float(e), 4) for e in self.errors],
        }


@dataclass(frozen=True, eq=False)
class Registration:
    """The result of :func:`register.register`.

    Attributes
    ----------
    matrix : (3, 3) float64
        Moving -> fixed, full-resolution pixel coordinates (OpenCV convention),
        ``matrix[2, 2] == 1``. The identity when the status is ``failed``.
    model : str
        Motion model of ``matrix`` (one of :data:`register.config.MODELS`; ``none`` when failed).
    status : str
        One of :data:`STATUSES`.
    reasons : tuple of str
        Why the status is not ``ok`` (empty when it is).
    modality : str
        ``same`` or ``multi``: which path produced the transform.
    hypothesis : str
        Which initial estimate won (:attr:`register.search.Candidate.name`): the representation
        whose matches gave it (``gray``, ``inverted``, ``ridge``) or its origin (``phase``,
        ``moments``; :class:`register.search.Origin`), ``mi:<start>`` when mutual information
        decided, ``none`` when nothing survived.
    fixed_size, moving_size : (int, int)
        Image sizes as (height, width).
    scale : float
        The fixed image's matching resolution over its full resolution (1.0: matched at full
        size); the moving image is matched at about the same number of pixels.
    matches : int
        Putative matches (ratio test) over every representation tried.
    inliers : int
        Correspondences that support ``matrix``.
    inlier_rmse : float
        RMS residual of the inliers, full-resolution pixels.
    before, after : Overlap
        Similarity with the identity transform and with ``matrix``.
    fixed_xy, moving_xy : (K, 2) float32
        The inlier correspondences, full-resolution pixels.
    timings_s : dict of str to float
        Seconds per stage and ``total``.
    tre : TRE or None
        When corresponding points were given (measured through the local model when there is one).
    local : LocalFit or None
        The local refinement's decision and, when used, its local model
        (:class:`register.warp.LocalWarp`, a thin-plate spline): the full mapping is then
        ``local.warp``, of which ``matrix`` is the global part. None when it was not tried
        (off, a model asked for with ``local="auto"``, a failed or mutual-information result).
    views : ViewRetry or None
        What the view-synthesis retry did (:mod:`register.synthesis`); None when it did not run
        (the features gave evidence, or ``views=False``).
    """

    matrix: np.ndarray
    model: str
    status: str
    reasons: tuple[str, ...]
    modality: str
    hypothesis: str
    fixed_size: tuple[int, int]
    moving_size: tuple[int, int]
    scale: float
    matches: int
    inliers: int
    inlier_rmse: float
    before: Overlap
    after: Overlap
    fixed_xy: np.ndarray = field(repr=False)
    moving_xy: np.ndarray = field(repr=False)
    timings_s: dict[str, float] = field(default_factory=dict)
    tre: TRE | None = None
    local: LocalFit | None = None
    views: ViewRetry | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def local_warp(self) -> LocalWarp | None:
        """The local model on top of ``matrix``, when the local refinement used one."""
        return None if self.local is None else self.local.warp

    @property
    def transform(self) -> Transform:
        """The full mapping, moving -> fixed (``matrix`` and the local model), as a :class:`Transform`."""
        return Transform(
            self.matrix,
            self.model,
            self.fixed_size,
            self.moving_size,
            self.local_warp,
            inliers=self.inliers,
            status=self.status,
        )

    def map_points(self, xy_moving: np.ndarray) -> np.ndarray:
        """Moving points (N, 2) in the fixed frame through the full mapping: (N, 2) float64."""
        warp = self.local_warp
        return warp.map_points(xy_moving) if warp is not None else transform_points(self.matrix, xy_moving)

    def transform_dict(self) -> dict[str, Any]:
        """The ``transform.json`` payload, stamped (:meth:`Transform.to_dict`; ``docs/register.md``)."""
        return self.transform.to_dict()

    def report_dict(self) -> dict[str, Any]:
        """The ``report.json`` payload (schema in ``docs/register.md``)."""
        return {
            "status": self.status,
            "reasons": list(self.reasons),
            "model": self.model,
            "modality": self.modality,
            "hypothesis": self.hypothesis,
            "matrix": self.matrix.tolist(),
            "fixed_size": list(self.fixed_size),
            "moving_size": list(self.moving_size),
            "match_scale": self.scale,
            "matches": self.matches,
            "inliers": self.inliers,
            "inlier_rmse_px": self.inlier_rmse,
            "before": self.before.to_dict(),
            "after": self.after.to_dict(),
            "tre": None if self.tre is None else self.tre.to_dict(),
            "local": None if self.local is None else self.local.to_dict(),
            "views": None if self.views is None else self.views.to_dict(),
            "timings_s": dict(self.timings_s),
        }
