"""A robust homography between two matched images: settings, the fit and a stored ground truth.

:func:`estimate_homography` fits ``x2 ~ H x1`` to matched keypoints with
``cv2.findHomography`` and judges it with the test of Brown and Lowe (2007) that
OpenCV's stitcher uses (:meth:`HomographyConfig.verified`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ahfd.errors import InvalidParameterError
from ahfd.types import Features, Matches

__all__ = [
    "ESTIMATORS",
    "Estimate",
    "HomographyConfig",
    "estimate_homography",
    "load_homography",
    "plausible",
]

#: Robust estimators of ``cv2.findHomography``, by name (the ``estimator`` field and ``--estimator``).
ESTIMATORS: dict[str, int] = {"magsac": cv2.USAC_MAGSAC, "ransac": cv2.RANSAC}


@dataclass(frozen=True)
class HomographyConfig:
    """Robust homography estimation with ``cv2.findHomography``.

    Attributes
    ----------
    estimator : {"magsac", "ransac"}
        Robust estimator: USAC MAGSAC++ or classic RANSAC.
    reproj_threshold : float
        Inlier threshold on the reprojection error, in pixels.
    max_iters : int
        Iteration cap of the estimator.
    confidence : float
        Confidence at which the estimator may stop early.
    min_inliers : int
        A fit is verified when it has more than ``min_inliers + inlier_share * matches``
        inliers (Brown and Lowe 2007, as in OpenCV's stitcher).
    inlier_share : float
        Share of the matches that must be inliers, on top of ``min_inliers``.

    Raises
    ------
    InvalidParameterError
        Naming the field: an unknown estimator, a threshold <= 0, fewer than one
        iteration, a confidence outside (0, 1), a negative ``min_inliers`` or an
        ``inlier_share`` outside [0, 1].
    """

    estimator: str = "magsac"
    reproj_threshold: float = 3.0
    max_iters: int = 10000
    confidence: float = 0.999
    min_inliers: int = 8
    inlier_share: float = 0.3

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS:
            raise InvalidParameterError(
                f"estimator={self.estimator!r} is invalid: choose one of {', '.join(ESTIMATORS)}"
            )
        if not 0 < self.reproj_threshold < math.inf:
            raise InvalidParameterError(
                f"reproj_threshold={self.reproj_threshold!r} is invalid: use a finite number > 0 px "
                "(3 is typical)"
            )
        if self.max_iters < 1 or not 0 < self.confidence < 1:
            raise InvalidParameterError("max_iters must be >= 1 and confidence in (0, 1)")
        if self.min_inliers < 0 or not 0 <= self.inlier_share <= 1:
            raise InvalidParameterError(
                f"min_inliers={self.min_inliers!r}, inlier_share={self.inlier_share!r}: use >= 0 and 0..1"
            )

    def verified(self, inliers: int, matches: int) -> bool:
        """Whether ``inliers`` of ``matches`` make a trustworthy homography.

        Parameters
        ----------
        inliers : int
            Inliers of the fit.
        matches : int
            Matches the fit was made from.

        Returns
        -------
        bool
            ``inliers > min_inliers + inlier_share * matches``.
        """
        return inliers > self.min_inliers + self.inlier_share * matches

    def needed(self, matches: int) -> float:
        """The inlier count a fit to ``matches`` matches must exceed to be verified."""
        return self.min_inliers + self.inlier_share * matches


@dataclass(frozen=True)
class Estimate:
    """A robust homography fit to matches.

    Attributes
    ----------
    H : (3, 3) float64 or None
        ``x2 ~ H x1`` with ``H[2, 2] == 1``; None when no model was found.
    inliers : (M,) bool
        Inlier flag per match.
    verified : bool
        Whether enough matches are inliers (:meth:`HomographyConfig.verified`).
    """

    H: np.ndarray | None
    inliers: np.ndarray
    verified: bool = False


def estimate_homography(
    f1: Features, f2: Features, matches: Matches, config: HomographyConfig | None = None
) -> Estimate:
    """Fit ``x2 ~ H x1`` to matched keypoints with ``cv2.findHomography``.

    Parameters
    ----------
    f1, f2 : Features
        The features of image 1 and image 2.
    matches : Matches
        Matches from ``f1`` (query) to ``f2`` (train).
    config : HomographyConfig, optional
        Estimator and verification settings (the defaults when omitted).

    Returns
    -------
    Estimate
        ``H`` normalised to ``H[2, 2] == 1``; no ``H`` and no inliers when there are
        fewer than 4 matches or the estimator finds no model.
    """
    config = config or HomographyConfig()
    none = Estimate(None, np.zeros(len(matches), bool))
    if len(matches) < 4:
        return none
    p1, p2 = matches.points(f1, f2)
    h, mask = cv2.findHomography(
        p1,
        p2,
        ESTIMATORS[config.estimator],
        config.reproj_threshold,
        maxIters=config.max_iters,
        confidence=config.confidence,
    )
    if h is None or abs(h[2, 2]) < 1e-12:
        return none
    inliers = mask.ravel().astype(bool)
    return Estimate(h / h[2, 2], inliers, config.verified(int(inliers.sum()), len(matches)))


def plausible(H: np.ndarray | None, size: tuple[int, int]) -> bool:  # noqa: N803 (a homography)
    """Whether ``H`` maps image 1 onto a real view of it: in front of the camera, not folded.

    A homography fitted to few matches can pass the inlier count while sending part of
    image 1 through the line at infinity (the warped corners' third coordinate changes
    sign) or folding it (the warped outline is no longer a convex quadrilateral of the same
    orientation); no camera sees a plane that way.

    Parameters
    ----------
    H : (3, 3) float64 or None
        ``x2 ~ H x1``.
    size : (int, int)
        (height, width) of image 1.

    Returns
    -------
    bool
        False for no ``H``.
    """
    if H is None:
        return False
    h, w = size
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [w - 1, h - 1, 1], [0, h - 1, 1]], np.float64)
    warped = corners @ np.asarray(H, np.float64).T
    if not np.all(warped[:, 2] > 1e-9):
        return False
    xy = warped[:, :2] / warped[:, 2:]
    edges = np.roll(xy, -1, axis=0) - xy
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    # The image's corners turn clockwise on screen (y down): positive cross products.
    return bool(np.all(turns > 0))


def load_homography(path: Path, key: str = "H_1to2") -> np.ndarray:
    """The 3x3 homography stored under ``key`` in a JSON file.

    Parameters
    ----------
    path : Path
        A JSON object holding the matrix as a list of 3 rows (as ``samples/pair/H_1to2.json``).
    key : str, optional
        Name of the matrix in the object.

    Returns
    -------
    (3, 3) float64

    Raises
    ------
    InvalidParameterError
        Naming the file: unreadable, not JSON, no ``key``, or not 3x3.
    """
    try:
        h = np.array(json.loads(Path(path).read_text(encoding="utf-8"))[key], np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InvalidParameterError(
            f"{path}: no readable {key!r} homography ({exc}); regenerate with python samples/make_samples.py"
        ) from None
    if h.shape != (3, 3):
        raise InvalidParameterError(f"{path}: {key!r} has shape {h.shape}, expected 3x3")
    return h
