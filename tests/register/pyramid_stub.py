"""An in-memory stand-in for ``infra.pyramid``'s ``Pyramid`` (the same protocol), for the tests of
``register.pyramid`` and ``register.tiled`` until the lazy reader lands.

It records the largest window read at each level, so that tests can check that level 0 is only
ever read a patch at a time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from infra.meta import ImageMeta, scale_matrix


@dataclass(eq=False)
class StubPyramid:
    """Levels halved with ``cv2.INTER_AREA`` down to ``min_side``; ``read`` clips its window."""

    images: list[np.ndarray]
    meta: ImageMeta = field(default_factory=ImageMeta)
    path: Path | None = None
    largest_read: dict[int, int] = field(default_factory=dict)

    @property
    def levels(self) -> tuple[tuple[int, int], ...]:
        return tuple((im.shape[0], im.shape[1]) for im in self.images)

    @property
    def dtype(self) -> np.dtype:
        return self.images[0].dtype

    @property
    def channels(self) -> int:
        return 1 if self.images[0].ndim == 2 else self.images[0].shape[2]

    def read(self, level: int = 0, window: tuple[int, int, int, int] | None = None) -> np.ndarray:
        image = self.images[level]
        h, w = image.shape[:2]
        y0, y1, x0, x1 = window if window is not None else (0, h, 0, w)
        y0, y1, x0, x1 = max(0, y0), min(h, y1), max(0, x0), min(w, x1)
        out = image[y0 : max(y0, y1), x0 : max(x0, x1)].copy()
        self.largest_read[level] = max(self.largest_read.get(level, 0), out.shape[0] * out.shape[1])
        return out

    def level_to_full(self, level: int) -> np.ndarray:
        (h0, w0), (h, w) = self.levels[0], self.levels[level]
        return scale_matrix(w / w0, h / h0)

    def level_for(self, max_pixels: float) -> int:
        for i, (h, w) in enumerate(self.levels):
            if h * w <= max_pixels:
                return i
        return len(self.levels) - 1


def array_pyramid(image: np.ndarray, meta: ImageMeta | None = None, min_side: int = 256) -> StubPyramid:
    """The stand-in of ``infra.pyramid.array_pyramid``."""
    images = [np.ascontiguousarray(image)]
    while min(images[-1].shape[:2]) // 2 >= min_side:
        h, w = images[-1].shape[:2]
        images.append(cv2.resize(images[-1], ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA))
    return StubPyramid(images, meta or ImageMeta())
