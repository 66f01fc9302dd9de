"""Perturbations below the noise, for stability checks: a registration must not change under them.

Each entry of :data:`PERTURBATIONS` changes an image by less than its noise and says where its
points went, so that a registration of the perturbed image can be scored against the same ground
truth:

- ``noise``: +-1 grey level (uniform over -1, 0, +1 per pixel and channel, seeded), clipped to
  the dtype's range (floats: 1/255 of a [0, 1] image); the points stay;
- ``shift``: the content moved by (+0.25, +0.25) px (bilinear, ``cv2.warpAffine``, the border
  replicated); the points move with it.

Used by ``tests/register/test_register_stability.py`` and ``benchmarks/registration_pairs.py
--perturb`` (issue 16, item 4).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["PERTURBATIONS", "Perturbation", "perturb"]

#: The sub-pixel shift of ``shift``, pixels along x and y.
SHIFT_PX = 0.25


@dataclass(frozen=True)
class Perturbation:
    """A change below the noise: ``apply(image, seed)`` and where a point ``(N, 2)`` goes."""

    apply: Callable[[np.ndarray, int], np.ndarray]
    move_points: Callable[[np.ndarray], np.ndarray]
    description: str


def _noise(image: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    step = rng.integers(-1, 2, size=image.shape, dtype=np.int8)
    if image.dtype.kind == "f":
        return (image + step.astype(image.dtype) / 255.0).astype(image.dtype)
    info = np.iinfo(image.dtype)
    return np.clip(image.astype(np.int64) + step, info.min, info.max).astype(image.dtype)


def _shift(image: np.ndarray, seed: int) -> np.ndarray:
    h, w = image.shape[:2]
    matrix = np.array([[1.0, 0.0, SHIFT_PX], [0.0, 1.0, SHIFT_PX]])
    return cv2.warpAffine(image, matrix, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


#: Perturbations by name (the benchmark's ``--perturb`` choices).
PERTURBATIONS: dict[str, Perturbation] = {
    "noise": Perturbation(_noise, lambda xy: np.asarray(xy, np.float64), "+-1 grey level of noise"),
    "shift": Perturbation(
        _shift, lambda xy: np.asarray(xy, np.float64) + SHIFT_PX, f"shifted by {SHIFT_PX} px in x and y"
    ),
}


def perturb(
    name: str, moving: np.ndarray, moving_points: np.ndarray | None, seed: int = 0
) -> tuple[np.ndarray, np.ndarray | None]:
    """The moving image perturbed by ``PERTURBATIONS[name]``, and its points where they went.

    Parameters
    ----------
    name : str
        A key of :data:`PERTURBATIONS`.
    moving : ndarray
        ``(H, W)`` or ``(H, W, C)``, any integer or float dtype.
    moving_points : (N, 2) array or None
        (x, y) pixels of the moving image.
    seed : int
        Of the noise.

    Raises
    ------
    KeyError
        For a name not in the table (the benchmark checks its option first).
    """
    entry = PERTURBATIONS[name]
    points = None if moving_points is None else entry.move_points(moving_points)
    return entry.apply(moving, seed), points
