"""Typed, frozen results of the stitcher, and the pairwise fits its stages and observer share."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Dropped", "PairFit", "PairInfo", "StitchReport"]


@dataclass(frozen=True)
class Dropped:
    """An input image left out of the panorama.

    Attributes
    ----------
    image : str
        Its name.
    reason : str
        Why, in words a user can act on.
    """

    image: str
    reason: str


@dataclass(frozen=True)
class PairFit:
    """One matched pair: inlier correspondences and the motion ``x_j ~ H x_i``.

    Attributes
    ----------
    i, j : int
        Image indices, ``i < j``.
    hom : (3, 3) float64 or None
        Motion in the matcher's frame (centred for homographies); None without a fit.
    query, train : (K,) int32
        Keypoint indices of the inlier matches in image i and j.
    matches : int
        Putative matches.
    confidence : float
        ``inliers / (8 + 0.3 * matches)``.
    duplicate : bool
        Whether the two images show the same view.
    """

    i: int
    j: int
    hom: np.ndarray | None
    query: np.ndarray
    train: np.ndarray
    matches: int
    confidence: float
    duplicate: bool = False

    @property
    def inliers(self) -> int:
        """Number of inlier matches."""
        return int(self.query.shape[0])


@dataclass(frozen=True)
class PairInfo:
    """The pairwise registration of two images.

    Attributes
    ----------
    images : (str, str)
        Names of the two images.
    matches : int
        Putative AHFD matches.
    inliers : int
        Matches consistent with the fitted motion.
    confidence : float
        ``inliers / (8 + 0.3 * matches)`` (Brown and Lowe 2007); 0 for a pair
        that looks like a duplicate (confidence above 3).
    """

    images: tuple[str, str]
    matches: int
    inliers: int
    confidence: float


@dataclass(frozen=True)
class StitchReport:
    """How a stitch went.

    Attributes
    ----------
    status : {"ok", "partial"}
        ``"ok"`` only when every input image is in the output.
    mode : str
        Stitching mode.
    warper : str
        Projection surface used.
    images_used : tuple of str
        Images in the panorama, in input order.
    images_dropped : tuple of Dropped
        Images left out, with the reason.
    pairs : tuple of PairInfo
        Every pair that was matched.
    reprojection_error_px : float
        RMS distance, in full-resolution pixels, between inlier matches mapped through
        the final cameras.
    entropy_coverage : dict
        ``{image: share}`` for every input, in input order: the share of the work image's
        block entropy (AHFD's blocks) held by blocks with at least one AHFD keypoint
        (:func:`ahfd.entropy.entropy_coverage`), inside the feature mask if one is given.
    output : str or None
        Where the panorama was written (filled in by the caller that writes it).
    size : (int, int)
        (height, width) of the panorama.
    timings_s : dict
        Seconds per stage, and ``"total"``.
    """

    status: str
    mode: str
    warper: str
    images_used: tuple[str, ...]
    images_dropped: tuple[Dropped, ...]
    pairs: tuple[PairInfo, ...]
    reprojection_error_px: float
    entropy_coverage: dict[str, float]
    size: tuple[int, int]
    timings_s: dict[str, float] = field(default_factory=dict)
    output: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The report as JSON-ready builtins."""
        return _lists(dataclasses.asdict(self))


def _lists(value: Any) -> Any:
    """``value`` with tuples turned into lists, recursively."""
    if isinstance(value, dict):
        return {k: _lists(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_lists(v) for v in value]
    return value
