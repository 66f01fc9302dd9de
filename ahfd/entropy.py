"""Paper 3.3: entropy-based region selection with an adaptive threshold and a per-block budget."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from .config import EntropyConfig

__all__ = [
    "BlockEntropy",
    "block_budget",
    "block_entropy",
    "entropy_coverage",
    "entropy_threshold",
    "select_by_budget",
    "total_budget",
]


@dataclass(frozen=True, eq=False)
class BlockEntropy:
    """Shannon entropy of non-overlapping blocks.

    Attributes
    ----------
    entropy : (By, Bx) float32
        Entropy in bits of each block's intensity histogram. Partial blocks at
        the right and bottom edges are included.
    block_size : int
        Block side in pixels.
    """

    entropy: np.ndarray
    block_size: int

    def block_index(self, xy: np.ndarray) -> np.ndarray:
        """Flat block index of each point; ``xy``: (N, 2) float32 -> (N,) int64."""
        by, bx = self.entropy.shape
        col = np.clip((xy[:, 0] / self.block_size).astype(np.int64), 0, bx - 1)
        row = np.clip((xy[:, 1] / self.block_size).astype(np.int64), 0, by - 1)
        return row * bx + col


@functools.lru_cache(maxsize=8)
def _block_coordinates(h: int, w: int, block_size: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) uint8 images of each pixel's block row and column (cached per image shape)."""
    rows = np.repeat((np.arange(h) // block_size).astype(np.uint8)[:, None], w, 1)
    cols = np.repeat((np.arange(w) // block_size).astype(np.uint8)[None, :], h, 0)
    rows.setflags(write=False)
    cols.setflags(write=False)
    return rows, cols


def block_histograms(image_u8: np.ndarray, block_size: int, bins: int = 32) -> np.ndarray:
    """Intensity histogram of every ``block_size`` block: (By * Bx, bins) counts.

    Bin i holds grey levels ``[256 i / bins, 256 (i + 1) / bins)``. One
    ``cv2.calcHist`` over (block row, block column, intensity) counts them
    all (measured 3.5x faster than a ``np.bincount`` of per-pixel indices);
    grids of more than 256 blocks a side fall back to that bincount.
    """
    h, w = image_u8.shape
    by, bx = -(-h // block_size), -(-w // block_size)
    if max(by, bx) <= 256:
        rows, cols = _block_coordinates(h, w, block_size)
        hist = cv2.calcHist([rows, cols, image_u8], [0, 1, 2], None, [by, bx, bins], [0, by, 0, bx, 0, 256])
        return hist.reshape(by * bx, bins)
    block = (np.arange(h) // block_size)[:, None] * bx + (np.arange(w) // block_size)[None, :]
    index = block * bins + ((image_u8.astype(np.int64) * bins) >> 8)
    return np.bincount(index.ravel(), minlength=by * bx * bins).reshape(by * bx, bins).astype(np.float32)


def block_entropy(image_u8: np.ndarray, block_size: int, bins: int = 32) -> BlockEntropy:
    """Entropy ``H = -sum p_i log2 p_i`` of every ``block_size`` block (paper eq. 2).

    Parameters
    ----------
    image_u8 : (H, W) uint8
    block_size : int
    bins : int
        Intensity bins of the histogram (256 / bins grey levels each).
    """
    h, w = image_u8.shape
    by, bx = -(-h // block_size), -(-w // block_size)
    counts = block_histograms(image_u8, block_size, bins).astype(np.float64)
    p = counts / counts.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log2(p), 0.0)
    return BlockEntropy(terms.sum(axis=1).reshape(by, bx).astype(np.float32), block_size)


def entropy_threshold(entropy: np.ndarray, config: EntropyConfig) -> float:
    """T_H (paper 3.7): ``max(min_entropy, mean - k * std)`` unless overridden.

    The threshold follows the image's own entropy distribution: on a scene of
    uniformly rich texture almost every block passes, while flat sky, blank
    paper or background around a slide are dropped.
    """
    if config.entropy_threshold is not None:
        return float(config.entropy_threshold)
    if entropy.size == 0:
        return float(config.min_entropy)
    adaptive = float(entropy.mean() - config.entropy_k * entropy.std())
    return max(float(config.min_entropy), adaptive)


def total_budget(selected: np.ndarray, config: EntropyConfig) -> int:
    """Keypoints wanted in all: ``keypoints_per_block`` per selected block, capped."""
    return int(min(config.max_keypoints, np.ceil(config.keypoints_per_block * np.count_nonzero(selected))))


def block_budget(entropy: np.ndarray, selected: np.ndarray, config: EntropyConfig) -> np.ndarray:
    """Keypoints each block may keep: (By*Bx,) int64.

    A selected block's share of :func:`total_budget` is proportional to its
    entropy, at least one, and ``block_budget_slack`` times that share at most
    so that unused budget of weak blocks can flow to strong ones.
    """
    weights = np.where(selected, entropy, 0.0).ravel().astype(np.float64)
    total = weights.sum()
    if total <= 0:
        return np.zeros(weights.shape, dtype=np.int64)
    share = total_budget(selected, config) * weights / total
    budget = np.ceil(share * config.block_budget_slack).astype(np.int64)
    return np.where(weights > 0, np.maximum(budget, 1), 0)


def select_by_budget(
    block: np.ndarray, strength: np.ndarray, budget: np.ndarray, max_keypoints: int
) -> np.ndarray:
    """Indices of the keypoints kept: the strongest of each block within its budget.

    Parameters
    ----------
    block : (N,) int64
        Block index of each keypoint.
    strength : (N,) float
        Higher is better.
    budget : (B,) int64
        Keypoints allowed per block.
    max_keypoints : int
        Overall cap, applied to the strongest survivors.

    Returns
    -------
    (K,) int64
        Indices into the inputs, strongest first.
    """
    if block.size == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort((-strength, block))  # by block, strongest first within a block
    sorted_block = block[order]
    first = np.searchsorted(sorted_block, sorted_block, side="left")
    rank = np.arange(order.size) - first
    kept = order[rank < budget[sorted_block]]
    kept = kept[np.argsort(-strength[kept], kind="stable")]
    return kept[:max_keypoints]


def entropy_coverage(gray_u8: np.ndarray, xy: np.ndarray, block_size: int = 32) -> float:
    """Share of the image's block entropy held by blocks with at least one keypoint.

    Uses :func:`block_entropy` (32 histogram bins) on the grey
    uint8 image. A constant image has no entropy at all; its coverage is
    defined as 0.

    Parameters
    ----------
    gray_u8 : (H, W) uint8
    xy : (N, 2)
    block_size : int

    Returns
    -------
    float in [0, 1]
    """
    blocks = block_entropy(gray_u8, block_size)
    entropy = blocks.entropy.ravel().astype(np.float64)
    total = entropy.sum()
    xy = np.asarray(xy, np.float32).reshape(-1, 2)
    h, w = gray_u8.shape[:2]
    xy = xy[(xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)]
    if total <= 0 or xy.shape[0] == 0:
        return 0.0
    occupied = np.zeros(entropy.size, bool)
    occupied[blocks.block_index(xy)] = True
    return float(entropy[occupied].sum() / total)
