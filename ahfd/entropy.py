"""Paper 3.3: entropy-based region selection with an adaptive threshold and a per-block budget."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from ._parallel import scratch
from .config import EntropyConfig

__all__ = [
    "BlockEntropy",
    "block_budget",
    "block_entropy",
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


_LEVELS = {
    b: ((np.arange(256) * b) >> 8).astype(np.uint8) for b in (2, 4, 8, 16, 32, 64, 128, 256) if b < 256
}


@functools.lru_cache(maxsize=8)
def _bin_offsets(h: int, w: int, block_size: int, bins: int) -> np.ndarray:
    """(H * W,) int64: index of each pixel's block times ``bins`` (cached per image shape)."""
    bx = -(-w // block_size)
    rows = np.arange(h) // block_size
    cols = np.arange(w) // block_size
    offsets = ((rows[:, None] * bx + cols[None, :]) * bins).ravel()
    offsets.setflags(write=False)
    return offsets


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
    # Levels as integers 0..bins-1 (256 / bins grey levels each), offset by the block's first bin.
    if bins in _LEVELS:
        level = cv2.LUT(image_u8, _LEVELS[bins], dst=scratch("entropy.level", (h, w), np.uint8))
    else:
        level = (image_u8.astype(np.int64) * bins) >> 8
    index = np.add(
        _bin_offsets(h, w, block_size, bins), level.ravel(), out=scratch("entropy.index", (h * w,), np.int64)
    )
    counts = np.bincount(index, minlength=by * bx * bins).reshape(by * bx, bins)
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
