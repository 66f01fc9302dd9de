"""Similarity and error measures of a registration, each computed in one place."""

from __future__ import annotations

import cv2
import numpy as np

from .geometry import transform_points
from .types import TRE, Overlap

__all__ = [
    "mi_codes",
    "mutual_information",
    "mutual_information_coded",
    "ncc",
    "overlap",
    "tre",
    "tre_mapped",
]

#: Histogram bins per axis of the mutual information.
MI_BINS = 32


def ncc(a: np.ndarray, b: np.ndarray) -> float:
    """Normalised cross-correlation of two equally long samples; 0 when either is constant."""
    a = a.astype(np.float64) - a.mean() if a.size else a
    b = b.astype(np.float64) - b.mean() if b.size else b
    den = np.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b / den) if den > 0 else 0.0


def mutual_information(a: np.ndarray, b: np.ndarray, bins: int = MI_BINS) -> float:
    """Mutual information (nats) of two equally long uint8 samples, ``bins`` x ``bins`` histogram."""
    return mutual_information_coded(mi_codes(a, bins), b, bins)


def mi_codes(a: np.ndarray, bins: int = MI_BINS) -> np.ndarray:
    """The first sample's part of the joint-histogram index of :func:`mutual_information`
    (int32, same shape as ``a``): computed once for a fixed image that is sampled many times."""
    return (a.astype(np.int32) >> (8 - int(np.log2(bins)))) * bins


def mutual_information_coded(
    codes: np.ndarray, b: np.ndarray, bins: int = MI_BINS, valid: np.ndarray | None = None
) -> float:
    """:func:`mutual_information` of the samples whose :func:`mi_codes` are ``codes`` and ``b`` (uint8).

    With ``valid`` (bool, the shape of ``codes`` and ``b``), only the samples where it is true
    count: the same value as on ``codes[valid], b[valid]``, without gathering them.
    """
    shift = 8 - int(np.log2(bins))
    if valid is None:
        n = codes.size
        index = codes + (b.astype(np.int32) >> shift)
    else:
        n = int(np.count_nonzero(valid))
        index = codes + (b >> shift)
        index[~valid] = bins * bins  # one more bin for the samples left out, dropped below
    if n == 0:
        return 0.0
    joint = np.bincount(index.ravel(), minlength=bins * bins + 1)[: bins * bins]
    p = joint.reshape(bins, bins) / n
    pa, pb = p.sum(1, keepdims=True), p.sum(0, keepdims=True)
    nz = p > 0
    return float(np.sum(p[nz] * np.log(p[nz] / (pa @ pb)[nz])))


def overlap(
    fixed: np.ndarray,
    moving: np.ndarray,
    fixed_mask: np.ndarray,
    moving_mask: np.ndarray,
    matrix: np.ndarray | tuple[np.ndarray, np.ndarray],
) -> Overlap:
    """NCC and MI of ``fixed`` and ``moving`` warped by ``matrix`` (moving -> fixed) where both have content.

    Parameters
    ----------
    fixed, moving : (H, W) uint8
    fixed_mask, moving_mask : (H, W) uint8
        Non-zero where each image has content.
    matrix : (3, 3), or (map_x, map_y) of ``cv2.remap`` (fixed pixel -> moving pixel, float32)
    """
    h, w = fixed.shape
    if (
        isinstance(matrix, tuple)
        and len(matrix) == 2
        and np.ndim(matrix[0]) == 2
        and np.shape(matrix[0]) == (h, w)
    ):
        # cv2.remap maps (fixed pixel -> moving pixel)
        warped = cv2.remap(moving, *matrix, cv2.INTER_LINEAR)
        valid = cv2.remap(moving_mask, *matrix, cv2.INTER_NEAREST)
    else:
        m = np.asarray(matrix, np.float64)
        warped = cv2.warpPerspective(moving, m, (w, h), flags=cv2.INTER_LINEAR)
        valid = cv2.warpPerspective(moving_mask, m, (w, h), flags=cv2.INTER_NEAREST)
    both = (valid > 0) & (fixed_mask > 0)
    area = max(1, int(np.count_nonzero(fixed_mask)))
    a, b = fixed[both], warped[both]
    return Overlap(float(np.count_nonzero(both) / area), ncc(a, b), mutual_information(a, b))


def tre(
    matrix: np.ndarray, points_fixed: np.ndarray, points_moving: np.ndarray, fixed_size: tuple[int, int]
) -> TRE:
    """Target registration error of corresponding points (moving points mapped by ``matrix``).

    Parameters
    ----------
    matrix : (3, 3)
        Moving -> fixed.
    points_fixed, points_moving : (N, 2)
        Row i of both is the same physical point.
    fixed_size : (int, int)
        (height, width) of the fixed image, for the relative TRE.
    """
    return tre_mapped(transform_points(matrix, points_moving), points_fixed, fixed_size)


def tre_mapped(mapped_moving: np.ndarray, points_fixed: np.ndarray, fixed_size: tuple[int, int]) -> TRE:
    """Target registration error of moving points already mapped into the fixed frame (by any mapping).

    Parameters
    ----------
    mapped_moving, points_fixed : (N, 2)
    fixed_size : (int, int)
        (height, width) of the fixed image, for the relative TRE.
    """
    err = np.linalg.norm(np.asarray(mapped_moving, np.float64) - np.asarray(points_fixed, np.float64), axis=1)
    med = float(np.median(err)) if err.size else float("nan")
    diag = float(np.hypot(*fixed_size))
    return TRE(
        err,
        med,
        float(err.mean()) if err.size else float("nan"),
        float(err.max()) if err.size else float("nan"),
        med / diag,
    )
