"""A hypothesis from the images' regions: where each image is bright or dark, aligned by ECC.

Two sections of one tissue under different stains share little texture that a descriptor
sees alike, but they share their shape: tissue against the empty glass and the lumina of
vessels and airways, which stay bright under any brightfield stain. Each image is split
into its two Otsu classes (Otsu 1979) and the class maps are aligned by ECC (Evangelidis
and Psarakis 2008), an affine, coarse to fine on strongly smoothed copies: the maps have
one polarity, so a correlation-based alignment applies across stains, and smoothing
widens its basin to about a quarter of the image. The result is only a start: guided
matching refines it and judges it like every other hypothesis (:mod:`register.search`).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["REGION_LEVELS", "region_hypothesis", "region_map"]

#: The pyramid levels of the alignment, coarse first: (image scale, smoothing sigma at that
#: scale in px). At 1/8 a sigma of 2 px is 16 px of the matching resolution.
REGION_LEVELS = ((0.125, 2.0), (0.25, 2.0))
#: ECC's stop: run to convergence, so that the start does not depend on where it stopped.
_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-6)


def region_map(gray: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """1.0 where ``gray`` (H, W) uint8 is above its Otsu threshold (within ``mask``), else 0.0: float32."""
    inside = gray[mask > 0] if mask is not None and np.any(mask) else gray.ravel()
    threshold, _ = cv2.threshold(inside.reshape(1, -1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return (gray > threshold).astype(np.float32)


def _level(region: np.ndarray, scale: float, sigma: float) -> np.ndarray:
    small = cv2.resize(region, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return cv2.GaussianBlur(small, (0, 0), sigma)


def _align(fixed: np.ndarray, moving: np.ndarray, mask: np.ndarray) -> tuple[float, np.ndarray] | None:
    """ECC of ``moving`` onto ``fixed`` over :data:`REGION_LEVELS`, on the moving pixels within
    ``mask`` (ECC's ``inputMask``): (correlation, 2x3 fixed -> moving)."""
    warp = np.eye(2, 3, dtype=np.float32)
    cc = 0.0
    for scale, sigma in REGION_LEVELS:
        a, b = _level(fixed, scale, sigma), _level(moving, scale, sigma)
        if min(a.shape) < 8 or min(b.shape) < 8 or a.std() == 0 or b.std() == 0:
            return None
        inside = cv2.resize(mask, (b.shape[1], b.shape[0]), interpolation=cv2.INTER_NEAREST)
        at_level = warp.copy()
        at_level[:, 2] *= scale
        try:
            cc, at_level = cv2.findTransformECC(a, b, at_level, cv2.MOTION_AFFINE, _CRITERIA, inside, 1)
        except cv2.error:  # no convergence: no hypothesis
            return None
        warp = at_level.copy()
        warp[:, 2] /= scale
    return float(cc), warp


def region_hypothesis(
    fixed: np.ndarray,
    moving: np.ndarray,
    fixed_mask: np.ndarray | None = None,
    moving_mask: np.ndarray | None = None,
) -> np.ndarray | None:
    """An affine (3, 3) float64, moving -> fixed pixels, that aligns the images' Otsu regions.

    Parameters
    ----------
    fixed, moving : (H, W) uint8
        Grey levels (sizes may differ).
    fixed_mask, moving_mask : (H, W) uint8, optional
        Where each image has content (the threshold is taken there).

    Returns
    -------
    (3, 3) float64 or None
        None when an image has one class only or ECC does not converge. The moving image's
        regions are tried as they are and inverted (contrast that inverts between the
        modalities); the alignment of higher correlation is returned.
    """
    a, b = region_map(fixed, fixed_mask), region_map(moving, moving_mask)
    inside = moving_mask if moving_mask is not None else np.full(moving.shape, 255, np.uint8)
    tried = [found for found in (_align(a, b, inside), _align(a, 1.0 - b, inside)) if found is not None]
    if not tried:
        return None
    _, warp = max(tried, key=lambda t: t[0])
    m = np.vstack([cv2.invertAffineTransform(warp).astype(np.float64), [0.0, 0.0, 1.0]])
    return m if np.all(np.isfinite(m)) else None
