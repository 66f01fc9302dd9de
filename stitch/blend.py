"""Stage 7, blend: merge the compensated warps on the panorama canvas (``cv2.detail`` blenders).

:data:`BLENDERS` is the table of blenders. ``blend_strength`` sets the transition width,
``sqrt(canvas area) * blend_strength / 100`` px, as in OpenCV's ``stitching_detailed``: the
multi-band blender gets ``log2(width) - 1`` bands, the feather blender a sharpness of
``1 / width``; under one pixel every blender is the plain one (no blending).

OpenCV's multi-band blender runs on one core; on a canvas of a megapixel or more it runs as
strips blended side by side on OpenCV's threads (:class:`StripBlender`), which give the
same pixels.

The blenders work in int16: 8-bit warps go in as they are where a blender takes them
(multi-band), else as int16; 16-bit warps go in as int16 halves (see
:func:`stitch.exposure.apply_gains`) on disjoint masks (:class:`Claims`), and
:func:`from_blender` brings the result back to the panorama's depth.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from ahfd.parallel import pmap

__all__ = [
    "BLENDERS",
    "MIN_STRIP_PIXELS",
    "STRIP_MARGIN_CELLS",
    "Blender",
    "Claims",
    "StripBlender",
    "bands_for",
    "blender_for",
    "feedable",
    "from_blender",
    "make_blender",
    "strip_count",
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


def blender_for(
    roi: tuple[int, int, int, int], kind: str, strength: float, threads: int = 1
) -> cv2.detail.Blender | StripBlender:
    """The blender ``BLENDERS[kind]`` for a transition of ``strength`` percent of the canvas
    ``roi`` (x, y, w, h), or the plain one when that is under a pixel, prepared for ``roi``;
    the multi-band blender as a :class:`StripBlender` of up to ``threads`` strips when the
    canvas is long enough for more than one."""
    width = transition_width(roi, strength)
    blender = make_blender(kind, width)
    if isinstance(blender, cv2.detail.MultiBandBlender):
        count = strip_count(roi, width, threads)
        if count > 1:
            return StripBlender(roi, width, count)
    blender.prepare(roi)
    return blender


#: Cells of the multi-band blender's coarsest level (2^bands px) that a strip's blender sees
#: beyond its strip on each side. With 3, the strips' pixels were those of one blender for the
#: whole canvas on the four public sets; with 2, about 0.03 % of boat's differed by a grey
#: level near the cut (the coarsest Gaussian reaches 2 cells).
STRIP_MARGIN_CELLS = 3


#: Canvases under this many pixels are blended whole: their feeds take milliseconds.
MIN_STRIP_PIXELS = 2**20


def strip_count(roi: tuple[int, int, int, int], width: float, threads: int) -> int:
    """Strips of the multi-band blend of canvas ``roi``: up to ``threads``, each strip at
    least twice as long as the margins its blender adds (else the margins cost more than the
    threads save); one under :data:`MIN_STRIP_PIXELS`."""
    if roi[2] * roi[3] < MIN_STRIP_PIXELS:
        return 1
    margin = STRIP_MARGIN_CELLS * 2 ** bands_for(width)
    return max(1, min(threads, max(roi[2], roi[3]) // (4 * margin)))


class StripBlender:
    """The multi-band blender of a canvas, as strips blended side by side on threads.

    OpenCV's multi-band blender feeds and blends on one core. Here the canvas is cut across
    its longer side into ``count`` strips on the blender's 2^bands grid; each strip has a
    blender of its own, prepared for the strip and :data:`STRIP_MARGIN_CELLS` cells beyond it
    (clipped to the canvas), with the whole canvas's bands. Each image is fed, cropped to
    each strip's region, to every strip's blender at once on the shared pool
    (:func:`ahfd.parallel.pmap`; OpenCV releases the GIL), and the
    panorama is the strips' results without their margins. The regions' pyramids lie on the
    canvas's grid, so they are the whole canvas's but within a few 2^k px of a region's
    border at level k, which the margin keeps off the strip.

    Parameters
    ----------
    roi : (int, int, int, int)
        The canvas (x, y, w, h).
    width : float
        The transition width of the whole canvas, px (:func:`transition_width`).
    count : int
        Strips (at least 2).
    """

    def __init__(self, roi: tuple[int, int, int, int], width: float, count: int) -> None:
        self.roi = roi
        self.axis = 0 if roi[2] >= roi[3] else 1  # cut across x (0) or y (1)
        start, length = roi[self.axis], roi[2 + self.axis]
        grid = 2 ** bands_for(width)
        margin = STRIP_MARGIN_CELLS * grid
        cuts = [start + (length * k // count) // grid * grid for k in range(count)] + [start + length]
        self.strips = list(itertools.pairwise(cuts))
        self.regions = [(max(start, a - margin), min(start + length, b + margin)) for a, b in self.strips]
        self.blenders = []
        for lo, hi in self.regions:
            blender = _multiband(width)
            blender.prepare(self._rect(lo, hi))
            self.blenders.append(blender)

    def _rect(self, lo: int, hi: int) -> tuple[int, int, int, int]:
        x, y, w, h = self.roi
        return (lo, y, hi - lo, h) if self.axis == 0 else (x, lo, w, hi - lo)

    def _cut(self, lo: int, hi: int) -> tuple[slice, ...]:
        """The index of an array's ``lo:hi`` along the cut axis (columns or rows)."""
        return (slice(None), slice(lo, hi)) if self.axis == 0 else (slice(lo, hi),)

    def feed(self, img: np.ndarray, mask: np.ndarray, tl: tuple[int, int]) -> None:
        """Feed ``img`` and its ``mask`` at canvas corner ``tl`` to every strip it meets."""
        first, size = tl[self.axis], img.shape[1 - self.axis]

        def one(k: int) -> None:
            lo, hi = max(self.regions[k][0], first), min(self.regions[k][1], first + size)
            if lo < hi:
                cut = self._cut(lo - first, hi - first)
                corner = (lo, tl[1]) if self.axis == 0 else (tl[0], lo)
                self.blenders[k].feed(img[cut], mask[cut], corner)

        pmap(one, range(len(self.blenders)))

    def blend(self, dst: None = None, dst_mask: None = None) -> tuple[np.ndarray, np.ndarray]:
        """The blended canvas (int16, zero outside the mask) and its mask, as ``cv2.detail.Blender.blend``."""
        done = pmap(lambda b: b.blend(None, None), self.blenders)  # type: ignore[call-overload]
        w, h = self.roi[2:]
        result, result_mask = np.zeros((h, w, 3), np.int16), np.zeros((h, w), np.uint8)
        origin = self.roi[self.axis]
        for (a, b), (lo, _), (part, part_mask) in zip(self.strips, self.regions, done, strict=True):
            into, out = self._cut(a - origin, b - origin), self._cut(a - lo, b - lo)
            result[into], result_mask[into] = part[out], part_mask[out]
        return result, result_mask


def feedable(blender: cv2.detail.Blender | StripBlender, image: np.ndarray) -> np.ndarray:
    """``image`` (uint8 or int16) as ``blender`` takes it: only the multi-band blender takes uint8."""
    if isinstance(blender, (cv2.detail.MultiBandBlender, StripBlender)):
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
