"""What a matched pair shows to a viewer: both images, the matches and the homography's outline."""

from __future__ import annotations

import cv2
import numpy as np

from ahfd.observe import INLIER_RGB, OUTLIER_RGB, OUTLINE_RGB, Observer, gray_u8, table
from ahfd.types import Features, Matches

from .views import ViewRetry, views_summary

__all__ = ["log_match", "side_by_side"]


def side_by_side(image1: np.ndarray, image2: np.ndarray) -> tuple[np.ndarray, float]:
    """Both images as 8-bit grey side by side, tops aligned; and image 2's x offset."""
    g1, g2 = gray_u8(image1), gray_u8(image2)
    h = max(g1.shape[0], g2.shape[0])
    canvas = np.zeros((h, g1.shape[1] + g2.shape[1]), np.uint8)
    canvas[: g1.shape[0], : g1.shape[1]] = g1
    canvas[: g2.shape[0], g1.shape[1] :] = g2
    return canvas, float(g1.shape[1])


def log_match(
    observer: Observer,
    images: tuple[np.ndarray, np.ndarray],
    features: tuple[Features, Features],
    matches: Matches,
    H: np.ndarray | None = None,  # noqa: N803 (the usual name of a homography)
    inliers: np.ndarray | None = None,
    verified: bool | None = None,
    views: ViewRetry | None = None,
) -> None:
    """Both images side by side (``images``), the matches as lines (``inliers``, ``outliers``),
    image 1's border mapped into image 2 by ``H`` (``outline``) and a ``summary``.

    Parameters
    ----------
    observer : Observer
    images : (ndarray, ndarray)
        The two images, any supported dtype and layout.
    features : (Features, Features)
    matches : Matches
    H : (3, 3), optional
        ``x2 ~ H x1``; without it there is no outline.
    inliers : (M,) bool, optional
        Inlier flag per match; without it every match is drawn as an outlier.
    verified : bool, optional
        Whether the caller trusts ``H`` (enough inliers); shown in the summary.
    views : ViewRetry, optional
        The view-synthesis retry, when it ran: a ``view synthesis`` row of the summary.
    """
    if not observer.enabled:
        return
    canvas, dx = side_by_side(*images)
    observer.image("images", canvas)
    xy1, xy2 = matches.points(*features)
    strips = np.stack([xy1, xy2 + np.array([dx, 0.0], np.float32)], axis=1).astype(np.float32)  # (M, 2, 2)
    good = np.zeros(len(matches), bool) if inliers is None else np.asarray(inliers, bool)
    observer.lines("inliers", strips[good], colors=INLIER_RGB, radii=0.6)
    observer.lines("outliers", strips[~good], colors=OUTLIER_RGB, radii=0.4)
    h1, w1 = features[0].image_size
    if H is not None:
        border = np.array(
            [[-0.5, -0.5], [w1 - 0.5, -0.5], [w1 - 0.5, h1 - 0.5], [-0.5, h1 - 0.5]], np.float64
        )
        warped = cv2.perspectiveTransform(border.reshape(-1, 1, 2), np.asarray(H, np.float64)).reshape(-1, 2)
        outline = np.vstack([warped, warped[:1]]).astype(np.float32) + np.array([dx, 0.0], np.float32)
        observer.lines("outline", [outline], colors=OUTLINE_RGB, radii=1.0)
    n, k = len(matches), int(good.sum())
    rows = [
        ("matches", f"{n} of {matches.candidates} candidates"),
        ("tau (ratio threshold)", f"{matches.tau:.3f}"),
        ("inliers", f"{k} ({k / n:.0%})" if n else "0"),
        ("homography", "none" if H is None else _matrix(H)),
    ]
    if verified is not None:
        rows.append(("verified", "yes" if verified else "no (too few inliers)"))
    if views is not None:
        rows.append(("view synthesis", "; ".join(views_summary(views))))
    observer.text("summary", table("Matching", rows))
    observer.scalar("summary/tau", matches.tau)
    observer.scalar("summary/inlier_share", k / n if n else 0.0)


def _matrix(h: np.ndarray) -> str:
    return "<br>".join("[" + ", ".join(f"{v:.5g}" for v in row) + "]" for row in np.asarray(h).tolist())
