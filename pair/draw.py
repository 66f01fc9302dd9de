"""Drawings of one image's keypoints and of a matched pair, as 8-bit BGR images."""

from __future__ import annotations

import cv2
import numpy as np

from ahfd.image import to_gray_float
from ahfd.types import BLOB, CORNER, Features

from .run import PairResult

__all__ = [
    "BRANCH_COLORS",
    "DRAWING_MAX_SIDE",
    "DRAWN_MATCHES",
    "display_bgr",
    "draw_keypoints",
    "draw_matches",
]

#: Longest side of a match drawing, and most inlier lines drawn (the most distinctive).
DRAWING_MAX_SIDE = 800
DRAWN_MATCHES = 100
#: BGR colours of the drawings: keypoints by branch, and match lines.
BRANCH_COLORS = {CORNER: (0, 140, 255), BLOB: (255, 200, 0)}
MATCH_COLOR = (60, 220, 60)


def display_bgr(image: np.ndarray) -> np.ndarray:
    """An 8-bit BGR grey version of any supported image, as the background of drawings.

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray
        Any dtype and channel count :func:`ahfd.image.to_gray_float` accepts.

    Returns
    -------
    (H, W, 3) uint8
    """
    gray = np.rint(to_gray_float(image) * 255.0).astype(np.uint8)
    return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)


def draw_keypoints(image: np.ndarray, f: Features) -> np.ndarray:
    """Keypoints over the grey image: circles of radius 3.75 s with orientation, coloured by branch.

    Parameters
    ----------
    image : ndarray
        The image ``f`` was extracted from.
    f : Features

    Returns
    -------
    (H, W, 3) uint8
        Orange corners, cyan blobs, and the count of each branch in the top left corner.
    """
    canvas = display_bgr(image)
    keypoints = f.keypoints()
    flags = cv2.DrawMatchesFlags_DRAW_OVER_OUTIMG | cv2.DrawMatchesFlags_DRAW_RICH_KEYPOINTS
    for branch, color in BRANCH_COLORS.items():
        mine = [k for k in keypoints if k.class_id == branch]
        cv2.drawKeypoints(canvas, mine, canvas, color, flags)
    c = f.counts()
    for row, (branch, label) in enumerate(((CORNER, f"corners {c['corner']}"), (BLOB, f"blobs {c['blob']}"))):
        org = (8, 20 + 20 * row)
        cv2.putText(canvas, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(canvas, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.55, BRANCH_COLORS[branch], 1, cv2.LINE_AA)
    return canvas


def draw_matches(pair: PairResult) -> np.ndarray:
    """Both images side by side with the most distinctive inliers (all matches when there is no H).

    Parameters
    ----------
    pair : PairResult

    Returns
    -------
    (H, W, 3) uint8
        At most :data:`DRAWN_MATCHES` lines, the lowest ratios first; downscaled so that
        its longer side is at most :data:`DRAWING_MAX_SIDE`.
    """
    images, features, matches, fit = pair.images, pair.features, pair.matches, pair.fit
    chosen = np.nonzero(fit.inliers)[0] if fit.H is not None else np.arange(len(matches))
    chosen = chosen[np.argsort(matches.ratio[chosen], kind="stable")][:DRAWN_MATCHES]
    dmatches = [
        cv2.DMatch(int(matches.query[i]), int(matches.train[i]), float(matches.distance[i])) for i in chosen
    ]
    canvas = cv2.drawMatches(
        display_bgr(images[0]),
        features[0].keypoints(),
        display_bgr(images[1]),
        features[1].keypoints(),
        dmatches,
        None,
        matchColor=MATCH_COLOR,
        singlePointColor=MATCH_COLOR,
        flags=cv2.DrawMatchesFlags_NOT_DRAW_SINGLE_POINTS,
    )
    scale = DRAWING_MAX_SIDE / max(canvas.shape[:2])
    if scale < 1:
        canvas = cv2.resize(canvas, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return canvas
