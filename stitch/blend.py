"""Stage 7, blend: merge the compensated warps on the panorama canvas (``cv2.detail`` blenders).

:data:`BLENDERS` is the table of blenders. ``blend_strength`` sets the transition width,
``sqrt(canvas area) * blend_strength / 100`` px, as in OpenCV's ``stitching_detailed``: the
multi-band blender gets ``log2(width) - 1`` bands, the feather blender a sharpness of
``1 / width``; under one pixel every blender is the plain one (no blending).

The blenders work in int16: 8-bit warps go in as they are where a blender takes them
(multi-band), else as int16; 16-bit warps go in as int16 halves (see
:func:`stitch.exposure.apply_gains`) on disjoint masks (:class:`Claims`), and
:func:`from_blender` brings the result back to the panorama's depth.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "BLENDERS",
    "Blender",
    "Claims",
    "bands_for",
    "blender_for",
    "feedable",
    "from_blender",
    "make_blender",
    "transition_width",
]


def bands_for(width: float) -> int:
    """Bands of the multi-band blender for a transition ``width`` px wide (at least 1)."""
    return max(1, int(math.log2(width)) - 1)


def _multiband(width: float) -> cv2.detail.Blender:
    blender = cv2.detail.MultiBandBlender()
    blender.setNumBands(bands_for(width))
    return blender


def _plain(width: float) -> cv2.detail.Blender:
    return cv2.detail.Blender.createDefault(cv2.detail.Blender_NO)


@dataclass(frozen=True)
class Blender:
    """A blender.

    Attributes
    ----------
    make : callable
        ``make(width) -> cv2.detail.Blender`` for a transition ``width`` px wide (at least 1).
    description : str
        How it merges the images, for the docs.
    """

    make: Callable[[float], cv2.detail.Blender]
    description: str


#: Blenders by the name ``--blender`` takes.
BLENDERS: dict[str, Blender] = {
    "multiband": Blender(
        _multiband, "multi-band (Burt and Adelson): wide for low, narrow for high frequencies"
    ),
    "feather": Blender(
        lambda width: cv2.detail.FeatherBlender(1.0 / width),
        "weights falling to 0 over the transition width towards each mask's edge",
    ),
    "none": Blender(_plain, "no blending: each pixel from one image"),
}


def transition_width(roi: tuple[int, int, int, int], strength: float) -> float:
    """The blender's transition width, px: ``strength`` percent of the canvas ``roi``'s (x, y, w, h) size."""
    return math.sqrt(roi[2] * roi[3]) * strength / 100.0


def make_blender(kind: str, width: float) -> cv2.detail.Blender:
    """The blender ``BLENDERS[kind]`` for a transition ``width`` px wide, or the plain one under a pixel."""
    return _plain(width) if width < 1 else BLENDERS[kind].make(width)


def blender_for(roi: tuple[int, int, int, int], kind: str, strength: float) -> cv2.detail.Blender:
    """The blender ``BLENDERS[kind]`` for a transition of ``strength`` percent of the canvas
    ``roi`` (x, y, w, h), or the plain one when that is under a pixel, prepared for ``roi``."""
    blender = make_blender(kind, transition_width(roi, strength))
    blender.prepare(roi)
    return blender


def feedable(blender: cv2.detail.Blender, image: np.ndarray) -> np.ndarray:
    """``image`` (uint8 or int16) as ``blender`` takes it: only the multi-band blender takes uint8."""
    if isinstance(blender, cv2.detail.MultiBandBlender):
        return image
    return image.astype(np.int16, copy=False)


def from_blender(result: np.ndarray, depth: type) -> np.ndarray:
    """The blender's int16 result as the panorama's depth, saturated.

    8 bit: the values are the pixels. 16 bit: the values are halves (see
    :func:`stitch.exposure.apply_gains`), doubled with the top bit copied into the lowest so
    that 0..32767 spans 0..65535.
    """
    out: np.ndarray = np.empty(result.shape, depth)  # clipped straight into it: no int16 temporary
    if depth == np.uint8:
        return np.clip(result, 0, 255, out=out, casting="unsafe")
    np.clip(result, 0, 32767, out=out, casting="unsafe")
    return np.bitwise_or(np.left_shift(out, 1), np.right_shift(out, 14), out=out)


class Claims:
    """Canvas pixels already given to an image, to make the blender's masks disjoint.

    The blender sums each image's (pyramid of) pixels times its weight before dividing
    by the summed weights; masks overlapping where the seams were dilated sum to 2 or 3.
    16-bit pixels are fed as int16 halves (:func:`stitch.exposure.apply_gains`), which leave
    no room for that: with disjoint masks (an overlapping pixel goes to the first image that
    has it) the weights sum to at most 1, and the union, hence the panorama's extent, is
    unchanged.
    """

    def __init__(self, canvas: tuple[int, int, int, int]) -> None:
        self.origin = (canvas[0], canvas[1])
        self.taken = np.zeros((canvas[3], canvas[2]), np.uint8)

    def claim(self, corner: tuple[int, int], mask: np.ndarray) -> np.ndarray:
        """``mask`` (at ``corner`` on the canvas) without the pixels claimed before; claims the rest."""
        x, y = corner[0] - self.origin[0], corner[1] - self.origin[1]
        taken = self.taken[y : y + mask.shape[0], x : x + mask.shape[1]]
        mine = cv2.bitwise_and(mask, cv2.bitwise_not(taken))
        cv2.bitwise_or(taken, mine, dst=taken)
        return mine
