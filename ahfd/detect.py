"""Paper 3.3-3.4: hybrid detection, duplicate removal and the entropy budget."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._kernels.compiled import kernel
from .config import DetectConfig, EntropyConfig
from .corners import detect_corners
from .entropy import (
    BlockEntropy,
    block_budget,
    block_entropy,
    entropy_threshold,
    select_by_budget,
    total_budget,
)
from .errors import InvalidParameterError
from .hessian import Blobs, pyramid_hessian
from .parallel import submit
from .types import BLOB, CORNER

__all__ = ["Detections", "dedupe", "detect", "rank_strength"]


@dataclass(frozen=True, eq=False)
class Detections:
    """Keypoints before description.

    Attributes
    ----------
    xy : (N, 2) float32
    scale : (N,) float32
    response : (N,) float32
        Rank of the keypoint's raw response within its branch, in (0, 1].
    branch : (N,) uint8
    entropy : BlockEntropy
        Block entropies the budget was computed from.
    entropy_threshold : float
        T_H used.
    selected : (By, Bx) bool
        Blocks that passed T_H (and the mask).
    """

    xy: np.ndarray
    scale: np.ndarray
    response: np.ndarray
    branch: np.ndarray
    entropy: BlockEntropy
    entropy_threshold: float
    selected: np.ndarray

    def __len__(self) -> int:
        return int(self.xy.shape[0])


def rank_strength(response: np.ndarray) -> np.ndarray:
    """Rank of each response among its set, scaled to (0, 1] (1 = strongest)."""
    n = response.size
    ranks = np.empty(n, np.float32)
    ranks[np.argsort(response, kind="stable")] = np.arange(1, n + 1, dtype=np.float32)
    return ranks / max(n, 1)


def dedupe(
    xy: np.ndarray, scale: np.ndarray, strength: np.ndarray, radius: float, scale_ratio: float
) -> np.ndarray:
    """Indices kept after merging duplicates (paper 3.4, D_t).

    Two keypoints are duplicates when they lie closer than
    ``radius * min(s1, s2)`` and their scales differ by less than
    ``scale_ratio``; the weaker one is dropped (ties: the later index).

    Parameters
    ----------
    xy : (N, 2) float32
    scale, strength : (N,) float32
    radius, scale_ratio : float

    Returns
    -------
    (K,) int64, sorted.
    """
    n = xy.shape[0]
    if n < 2 or radius <= 0:
        return np.arange(n, dtype=np.int64)
    if not (np.isfinite(xy).all() and np.isfinite(scale).all()):
        raise InvalidParameterError(
            "dedupe: keypoint positions and scales must be finite; drop the NaN or infinite ones first"
        )
    duplicate_losers = kernel("duplicate_losers")  # loaded on first use

    band = np.floor(np.log2(np.maximum(scale, 1e-6))).astype(np.int64)
    reach = max(1, int(np.ceil(np.log2(scale_ratio))))  # bands a similar pair can span
    dropped = duplicate_losers(
        np.ascontiguousarray(xy, np.float32),
        np.ascontiguousarray(scale, np.float32),
        np.ascontiguousarray(strength, np.float32),
        float(radius),
        float(scale_ratio),
        band,
        reach,
    )
    return np.nonzero(~dropped)[0]


def detect(
    image: np.ndarray,
    image_u8: np.ndarray,
    detect_config: DetectConfig | None = None,
    entropy_config: EntropyConfig | None = None,
    mask: np.ndarray | None = None,
) -> Detections:
    """Corners united with blobs, deduplicated, and kept by the entropy budget.

    Parameters
    ----------
    image : (H, W) float32 or uint8
        Preprocessed image in [0, 1] (blob branch), or ``image_u8`` itself when
        the image is exactly ``image_u8 / 255`` (the blob branch then sums in integers).
    image_u8 : (H, W) uint8
        The same image quantised (corner branch, entropy histogram).
    detect_config, entropy_config : optional
    mask : (H, W) bool, optional
        Detect only where True.

    Returns
    -------
    Detections
        Strongest first.
    """
    dc = detect_config or DetectConfig()
    ec = entropy_config or EntropyConfig()
    # The corner branch and the block entropies run beside the blob branch.
    corners_job = submit(
        detect_corners,
        image_u8,
        dc.corners,
        dc.corner_levels,
        dc.corner_scale_factor,
        dc.corner_scale,
        dc.fast_threshold,
    )
    entropy_job = submit(block_entropy, image_u8, ec.block_size, ec.entropy_bins)
    blobs = pyramid_hessian(image, dc.octaves, dc.hessian_threshold) if dc.blobs else Blobs.empty()
    b_xy, b_scale, b_resp = blobs.xy, blobs.scale, blobs.response
    corners = corners_job.result()
    c_strength = rank_strength(corners.response)
    # Corners may take at most corner_share of the budget: keep their strongest.
    c_keep = np.argsort(-c_strength, kind="stable")[: int(dc.corner_share * ec.max_keypoints)]
    xy = np.concatenate([corners.xy[c_keep], b_xy])
    scale = np.concatenate([corners.scale[c_keep], b_scale])
    strength = np.concatenate([c_strength[c_keep], rank_strength(b_resp)])
    branch = np.concatenate([np.full(c_keep.size, CORNER, np.uint8), np.full(b_xy.shape[0], BLOB, np.uint8)])

    h, w = image_u8.shape
    inside = (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
    if mask is not None:
        col = np.clip(np.rint(xy[:, 0]).astype(np.int64), 0, w - 1)
        row = np.clip(np.rint(xy[:, 1]).astype(np.int64), 0, h - 1)
        inside &= mask[row, col]
    keep = np.nonzero(inside)[0]
    keep = keep[dedupe(xy[keep], scale[keep], strength[keep], dc.dedupe_radius, dc.dedupe_scale_ratio)]

    entropy = entropy_job.result()
    threshold = entropy_threshold(entropy.entropy, ec)
    selected = entropy.entropy >= threshold
    if mask is not None:
        selected &= _mask_blocks(mask, entropy)
    block = entropy.block_index(xy[keep])
    budget = block_budget(entropy.entropy, selected, ec)
    keep = keep[select_by_budget(block, strength[keep], budget, total_budget(selected, ec))]
    return Detections(xy[keep], scale[keep], strength[keep], branch[keep], entropy, threshold, selected)


def _mask_blocks(mask: np.ndarray, entropy: BlockEntropy) -> np.ndarray:
    """Blocks with any pixel inside the mask."""
    by, bx = entropy.entropy.shape
    b = entropy.block_size
    padded = np.zeros((by * b, bx * b), bool)
    padded[: mask.shape[0], : mask.shape[1]] = mask
    return np.asarray(padded.reshape(by, b, bx, b).any(axis=(1, 3)))
