"""Intensity-based refinement by mutual information (Viola & Wells 1997; Maes et al. 1997).

Used where features give no evidence (stain changes, sensors that share no local
texture): an affine transform is optimised for the mutual information of the grey
levels, coarse to fine, from each feature-free hypothesis.

Each level's grey levels are flattened first (:func:`register.represent.flat_field`): a
fundus camera's shading (darker towards the edge of its field, a flare at one side) is the
same in both images and aligned at the identity, and mutual information of the raw grey
levels follows it. Measured on ``skimage.data.retina`` cut twice 41-53 px apart with such a
shading and a non-monotonic tone curve on one cut (``tests/register/test_register_intensity.py``),
started 8.5 px from the truth: 43-56 px from the truth on raw grey levels (drawn towards the
identity), 0.3-0.4 px flattened.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.optimize import minimize

from .geometry import resize_matrix
from .metrics import mi_codes, mutual_information_coded
from .represent import flat_field

__all__ = ["FLAT_PX", "MI_GAIN", "MI_MODEL", "flattened", "refine_mi"]

#: Longer side (px) of the images at each pyramid level, coarse first.
MI_LEVELS = (160, 320)
#: Shortest side (px) an image may have at a level; levels below are skipped.
MIN_SIDE = 8
#: Sigma (px of each level) of the local mean that :func:`register.represent.flat_field`
#: removes: 5 % of the coarse level's longer side, 2.5 % of the fine one's; vessels and
#: tissue at these levels are a few pixels across. 6 and 12 gave the same statuses on the
#: public pairs that reach mutual information, and TREs within 0.6 px (``docs/register.md``).
FLAT_PX = 8.0
#: Minimum overlap (share of the fixed image's content) an MI candidate must keep.
MIN_OVERLAP = 0.3
#: The motion model :func:`refine_mi` optimises (a name of :data:`register.models.MODELS`).
MI_MODEL = "affine"
#: A mutual-information result must raise MI by this factor (over the identity, or over the
#: feature result it would replace).
MI_GAIN = 1.1


def _affine(p: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """3x3 from parameters (tx, ty px; rotation, log sx, log sy, shear in units of 1/radius)."""
    tx, ty, rot, lsx, lsy, sh = p
    a = np.array([[math.exp(lsx / radius), sh / radius], [0.0, math.exp(lsy / radius)]])
    c, s = math.cos(rot / radius), math.sin(rot / radius)
    m = np.eye(3)
    m[:2, :2] = np.array([[c, -s], [s, c]]) @ a
    m[:2, 2] = centre + np.array([tx, ty]) - m[:2, :2] @ centre
    return m


def _params(m: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Inverse of :func:`_affine` for the affine part of ``m`` (QR: rotation times upper triangle)."""
    q, r = np.linalg.qr(m[:2, :2])
    d = np.diag(np.sign(np.diag(r)))
    q, r = q @ d, d @ r
    rot = math.atan2(q[1, 0], q[0, 0])
    t = m[:2, :2] @ centre + m[:2, 2] - centre
    lsx, lsy = math.log(abs(r[0, 0])), math.log(abs(r[1, 1]))
    return np.array([t[0], t[1], rot * radius, lsx * radius, lsy * radius, r[0, 1] * radius])


def _cost(
    p: np.ndarray,
    fixed_codes: np.ndarray,
    moving: np.ndarray,
    fixed_valid: np.ndarray,
    moving_mask: np.ndarray,
    centre: np.ndarray,
    radius: float,
    min_area: float,
) -> float:
    """Negative MI of the overlap under parameters ``p``; 0 when the overlap is below ``min_area``.

    ``fixed_codes`` is :func:`register.metrics.mi_codes` of the fixed level, computed once.
    """
    a = _affine(p, centre, radius)[:2]
    size = fixed_codes.shape[::-1]
    warped = cv2.warpAffine(moving, a, size, flags=cv2.INTER_LINEAR)
    valid = (cv2.warpAffine(moving_mask, a, size, flags=cv2.INTER_NEAREST) > 0) & fixed_valid
    if np.count_nonzero(valid) < min_area:
        return 0.0
    return -mutual_information_coded(fixed_codes, warped, valid=valid)


def flattened(gray: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``gray`` flattened at the sigma of :func:`refine_mi`'s finest level, scaled to ``gray``'s
    size (without that level's resampling and smoothing): the image on which MI results are
    compared.

    Parameters
    ----------
    gray, mask : (H, W) uint8

    Returns
    -------
    (H, W) uint8
    """
    return flat_field(gray, mask, FLAT_PX * max(1.0, max(gray.shape) / MI_LEVELS[-1]))


def _level(image: np.ndarray, mask: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """One pyramid level of :func:`refine_mi`: the image resized, flattened and smoothed, and its mask."""
    small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    inside = cv2.resize(mask, small.shape[::-1], interpolation=cv2.INTER_NEAREST)
    return cv2.GaussianBlur(flat_field(small, inside, FLAT_PX), (0, 0), 1.0), inside


def refine_mi(
    fixed: np.ndarray, moving: np.ndarray, fixed_mask: np.ndarray, moving_mask: np.ndarray, matrix: np.ndarray
) -> tuple[np.ndarray, float]:
    """Affine transform (moving -> fixed) maximising mutual information, started from ``matrix``.

    Parameters
    ----------
    fixed, moving : (H, W) uint8
    fixed_mask, moving_mask : (H, W) uint8
    matrix : (3, 3)
        Start; only its affine part is used.

    Returns
    -------
    matrix : (3, 3) float64
    mi : float
        Mutual information at the finest level (0 when the overlap fell below :data:`MIN_OVERLAP`).
    """
    m = np.asarray(matrix, np.float64) / matrix[2, 2]
    m = m.copy()
    m[2] = (0.0, 0.0, 1.0)
    if abs(np.linalg.det(m[:2, :2])) < 1e-6 or np.linalg.det(m[:2, :2]) < 0:
        return m, 0.0  # a fold or a collapse: nothing to start from
    best = 0.0
    for side in MI_LEVELS:
        s_f = min(1.0, side / max(fixed.shape))
        s_m = min(1.0, side / max(moving.shape))
        if min(min(fixed.shape) * s_f, min(moving.shape) * s_m) < MIN_SIDE:
            continue  # an image this elongated has no usable level at this size
        f, fixed_inside = _level(fixed, fixed_mask, s_f)
        mv, mm = _level(moving, moving_mask, s_m)
        fm = fixed_inside > 0
        area = max(1, int(fm.sum()))
        sf, sm = resize_matrix(s_f), resize_matrix(s_m)
        level = sf @ m @ np.linalg.inv(sm)
        centre = np.array([f.shape[1] / 2, f.shape[0] / 2])
        radius = 0.5 * math.hypot(*f.shape)

        p0 = _params(level, centre, radius)
        res = minimize(
            _cost,
            p0,
            args=(mi_codes(f), mv, fm, mm, centre, radius, MIN_OVERLAP * area),
            method="Powell",
            options={"xtol": 0.05, "ftol": 1e-4, "maxfev": 600},
        )
        level = _affine(res.x, centre, radius)
        best = -float(res.fun)
        m = np.linalg.inv(sf) @ level @ sm
    return m, best
