"""Stage 6, seams: where each image gives way to the next, found on the low-resolution warps.

:data:`FINDERS` is the table of ``cv2.detail`` seam finders. Each returns one mask per
image at the seam scale; compositing dilates it and scales it to the composed warp.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import cv2
import numpy as np

from .warp import Warped

__all__ = ["FINDERS", "Finder", "SeamFinder", "find_seams"]


class Finder(Protocol):
    """What a seam finder does (``cv2.detail.GraphCutSeamFinder`` is no ``SeamFinder`` subclass)."""

    def find(self, src: Any, corners: Any, masks: Any) -> Sequence[Any]:
        """Seam masks of the warped images ``src`` at ``corners`` within their ``masks``."""
        ...


def _default(kind: int) -> Callable[[], Finder]:
    # NoSeamFinder() and VoronoiSeamFinder() themselves crash in find() (their Python binding,
    # OpenCV 5.1): the factory's objects do not.
    return lambda: cv2.detail.SeamFinder.createDefault(kind)


@dataclass(frozen=True)
class SeamFinder:
    """A seam finder.

    Attributes
    ----------
    make : callable
        ``make() -> Finder``, a ``cv2.detail`` seam finder.
    description : str
        How it places the seams, for the docs.
    """

    make: Callable[[], Finder]
    description: str


#: Seam finders by the name ``--seam-finder`` takes.
FINDERS: dict[str, SeamFinder] = {
    "gc_color": SeamFinder(
        lambda: cv2.detail.GraphCutSeamFinder("COST_COLOR"),
        "graph cut on the colour difference (the default)",
    ),
    "gc_colorgrad": SeamFinder(
        lambda: cv2.detail.GraphCutSeamFinder("COST_COLOR_GRAD"),
        "graph cut on the colour difference over the gradient",
    ),
    "dp_color": SeamFinder(
        lambda: cv2.detail.DpSeamFinder("COLOR"), "dynamic programming on the colour difference (fast)"
    ),
    "dp_colorgrad": SeamFinder(
        lambda: cv2.detail.DpSeamFinder("COLOR_GRAD"),
        "dynamic programming on the colour difference and gradient",
    ),
    "voronoi": SeamFinder(_default(cv2.detail.SeamFinder_VORONOI_SEAM), "the overlap split evenly (Voronoi)"),
    "no": SeamFinder(_default(cv2.detail.SeamFinder_NO), "no seams: every image keeps its whole overlap"),
}


def find_seams(low: Warped, kind: str) -> list[np.ndarray]:
    """Seam masks, (h, w) uint8 at the seam scale, one per warped image, by ``FINDERS[kind]``."""
    finder = FINDERS[kind].make()
    images = [im.astype(np.float32) for im in low.images]
    masks = finder.find(images, low.corners, [cv2.UMat(m) for m in low.masks])
    return [m.get() if isinstance(m, cv2.UMat) else np.asarray(m) for m in masks]
