"""Paper 3.5: orientation and the (modified) SURF descriptor, batched over keypoints.

Intensities are read from a half-octave pyramid: a keypoint of scale s
samples the level whose pixel is about s wide, on a grid of spacing s that is
rotated by the keypoint's angle. Central (Sobel) differences on that patch are
the Haar responses of SURF (span 2 s) already expressed in the keypoint's
frame, so no per-sample rotation is needed. One compiled kernel
(:func:`ahfd._kernels.describe.describe_keypoints`) does this keypoint by keypoint
without the GIL; the functions here prepare its tables and split the work.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from ._kernels.compiled import kernel
from .parallel import pmap, threads
from .types import SIZE_PER_SCALE

__all__ = [
    "MSURF",
    "SURF64",
    "SURF_LENGTH",
    "DescriptorLayout",
    "IntensityPyramid",
    "binary_descriptors",
    "orientations",
    "oriented_descriptors",
    "surf_descriptors",
]

#: Levels of every :class:`IntensityPyramid` (``level_of`` never picks a higher one).
LEVELS = 17
#: Length of a SURF-family descriptor: 4 x 4 subregions of (sum dx, sum dy, sum |dx|, sum |dy|).
SURF_LENGTH = 64


@dataclass(frozen=True, eq=False)
class IntensityPyramid:
    """An image and its lazily built downsamplings by 2 ** (k / 2).

    Attributes
    ----------
    image : (H, W) float32
        Full-resolution level 0.
    """

    image: np.ndarray
    _levels: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.image.shape[:2]

    def build(self) -> tuple[np.ndarray, ...]:
        """All :data:`LEVELS` levels, built now if not yet (then threads only read them)."""
        return tuple(self.level(k) for k in range(LEVELS))

    def level(self, k: int) -> np.ndarray:
        """Level k, (round(H / 2**(k/2)), round(W / 2**(k/2))) float32, C-contiguous."""
        if k not in self._levels:
            h, w = self.shape
            f = 2.0 ** (k / 2.0)
            size = (max(2, round(w / f)), max(2, round(h / f)))
            if k == 0:
                self._levels[0] = np.ascontiguousarray(self.image, np.float32)
            else:
                # Build from the nearest finer octave: cheaper and as smooth.
                src = self.level(k - 2) if k >= 2 else self.level(0)
                self._levels[k] = cv2.resize(src, size, interpolation=cv2.INTER_AREA)
        return self._levels[k]


# Where level_of moves on: s = 2 ** ((k + 0.5) / 2), from IEEE square roots (the same on every machine).
_QUARTER_OCTAVE = math.sqrt(math.sqrt(2.0))
_LEVEL_BOUNDS = np.array(
    [2.0 ** (k // 2) * _QUARTER_OCTAVE * (math.sqrt(2.0) if k % 2 else 1.0) for k in range(LEVELS - 1)]
)


def level_of(scale: np.ndarray) -> np.ndarray:
    """Pyramid level whose pixel is closest to s wide: k = round(2 log2 s), clipped to the levels.

    Found by comparing s with the boundaries between levels rather than from a
    logarithm, whose last bit depends on the CPU (numpy's SIMD log2): a scale on
    a boundary samples the same level on every machine.

    Parameters
    ----------
    scale : (N,) float32

    Returns
    -------
    (N,) int64 in [0, LEVELS - 1]
    """
    return np.searchsorted(_LEVEL_BOUNDS, np.asarray(scale, np.float64), side="right").astype(np.int64)


# Orientation (Bay et al.): responses in a disc of radius 6 s at step s, Gaussian 2.5 s,
# the longest vector sum in a sliding window of pi / 3 (36 bins of 10 degrees).
_ORI_GRID = np.arange(-7, 8, dtype=np.float32)  # 15 samples: 13 x 13 interior responses
_ORI_R2 = _ORI_GRID[:, None] ** 2 + _ORI_GRID[None, :] ** 2
_ORI_ROWS, _ORI_COLS = np.nonzero(_ORI_R2 < 36)  # inside the disc, so never a patch border
_ORI_WEIGHT = np.exp(-_ORI_R2[_ORI_ROWS, _ORI_COLS] / (2 * 2.5**2)).astype(np.float32)
# The disc row by row, in the order of _ORI_WEIGHT: (row, first column, end column, first index).
_ORI_SEGMENTS = np.array(
    [
        [i, _ORI_COLS[first], _ORI_COLS[first] + count, first]
        for i, first, count in zip(*np.unique(_ORI_ROWS, return_index=True, return_counts=True), strict=True)
    ],
    np.int64,
)


@dataclass(frozen=True, eq=False)
class DescriptorLayout:
    """Sample grid and subregion weights of a SURF-family descriptor.

    Attributes
    ----------
    grid : (m,) float32
        Response positions along one axis, in units of s.
    weights : (4, m) float32
        Weight of each response in each of the 4 subregions along that axis
        (separable: the 2-D weight is ``weights[a, i] * weights[b, j]``).
    region_weight : (4, 4) float32
        Weight of each subregion vector.
    """

    grid: np.ndarray
    weights: np.ndarray
    region_weight: np.ndarray


def _surf64() -> DescriptorLayout:
    # Bay et al.: 20 s window, 4x4 subregions of 5x5 samples, Gaussian 3.3 s over the window.
    grid = (np.arange(20) - 9.5).astype(np.float32)
    member = (np.arange(20)[None, :] // 5) == np.arange(4)[:, None]
    gauss = np.exp(-(grid**2) / (2 * 3.3**2))
    return DescriptorLayout(grid, (member * gauss).astype(np.float32), np.ones((4, 4), np.float32))


def _msurf() -> DescriptorLayout:
    # After Agrawal et al. 2008 (M-SURF) on SURF's 20 s window: subregions of
    # 8x8 samples overlapping by half, each Gaussian-weighted (2 s) about its
    # centre, and the 4x4 subregion vectors weighted by a Gaussian of 1.5 cells,
    # so a sample moving across a subregion border changes the vector smoothly.
    grid = (np.arange(20) - 9.5).astype(np.float32)
    starts = np.array([0, 4, 8, 12])
    idx = np.arange(20)
    member = (idx[None, :] >= starts[:, None]) & (idx[None, :] < starts[:, None] + 8)
    centres = (grid[starts] + grid[starts + 7]) / 2
    gauss = np.exp(-((grid[None, :] - centres[:, None]) ** 2) / (2 * 2.0**2))
    cell = np.arange(4) - 1.5
    region = np.exp(-(cell[:, None] ** 2 + cell[None, :] ** 2) / (2 * 1.5**2))
    return DescriptorLayout(grid, (member * gauss).astype(np.float32), region.astype(np.float32))


#: The original SURF-64 layout (Bay et al. 2008).
SURF64 = _surf64()
#: The modified SURF layout AHFD uses: overlapping, Gaussian-weighted subregions.
MSURF = _msurf()


def _run(
    pyr: IntensityPyramid,
    xy: np.ndarray,
    scale: np.ndarray,
    angle: np.ndarray | None,
    layout: DescriptorLayout | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Orientations (when ``angle`` is None) and descriptors (when ``layout`` is given).

    The keypoints are split into one slice per thread of the pool; the kernel
    releases the GIL, and each keypoint's result does not depend on the split.

    Returns
    -------
    angle : (N,) float32
    descriptors : (N, SURF_LENGTH) float32, or (0, SURF_LENGTH) without a layout
    """
    describe_keypoints = kernel("describe_keypoints")  # loaded on first use

    xy = np.ascontiguousarray(xy, np.float32).reshape(-1, 2)
    scale = np.ascontiguousarray(scale, np.float32).reshape(-1)
    n = xy.shape[0]
    orient = angle is None
    angle = np.zeros(n, np.float32) if orient else np.array(angle, np.float32).reshape(-1)
    out = np.zeros((n if layout is not None else 0, SURF_LENGTH), np.float32)
    if n == 0:
        return angle, out
    levels = pyr.build()
    h, w = pyr.shape
    rx = np.array([lv.shape[1] / w for lv in levels], np.float32)
    ry = np.array([lv.shape[0] / h for lv in levels], np.float32)
    level = level_of(scale)
    layout = layout or MSURF  # only its tables are passed when there is no output
    # One sample of border each side, with no weight: the Sobel responses there are not valid.
    g = layout.grid
    grid = np.concatenate([[g[0] - 1], g, [g[-1] + 1]]).astype(np.float32)
    weights = np.zeros((4, grid.size), np.float32)
    weights[:, 1:-1] = layout.weights
    spans = np.array([[np.flatnonzero(row)[0], np.flatnonzero(row)[-1] + 1] for row in weights], np.int64)

    def part(bounds: tuple[int, int]) -> None:
        lo, hi = bounds
        describe_keypoints(
            levels,
            rx,
            ry,
            xy[lo:hi],
            scale[lo:hi],
            level[lo:hi],
            angle[lo:hi],
            orient,
            _ORI_GRID,
            _ORI_SEGMENTS,
            _ORI_WEIGHT,
            grid,
            weights,
            spans,
            layout.region_weight,
            out[lo:hi] if out.shape[0] else out,
        )

    cuts = np.linspace(0, n, min(threads(), max(1, n // 64)) + 1).astype(int)
    pmap(part, list(itertools.pairwise(cuts.tolist())))
    return angle, out


def orientations(pyr: IntensityPyramid, xy: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """SURF dominant orientation: the longest sum of Haar responses in a pi/3 window.

    Responses (Gaussian 2.5 s) in a disc of radius 6 s sampled at step s; each
    goes to the nearest of 36 bins of its direction, and the angle is that of
    the longest vector sum of 6 neighbouring bins (Bay et al. 2008).

    Parameters
    ----------
    pyr : IntensityPyramid
    xy : (N, 2) float32
    scale : (N,) float32

    Returns
    -------
    (N,) float32
        Degrees in [0, 360), OpenCV convention (y down).
    """
    return _run(pyr, xy, scale, None, None)[0]


def surf_descriptors(
    pyr: IntensityPyramid,
    xy: np.ndarray,
    scale: np.ndarray,
    angle: np.ndarray,
    layout: DescriptorLayout = MSURF,
) -> np.ndarray:
    """64-D SURF-family descriptors, unit length (paper eq. 4).

    Parameters
    ----------
    pyr : IntensityPyramid
    xy : (N, 2) float32
    scale : (N,) float32
    angle : (N,) float32
        Degrees.
    layout : DescriptorLayout
        :data:`MSURF` (AHFD) or :data:`SURF64` (faithful SURF).

    Returns
    -------
    (N, 64) float32
        Per subregion (row-major 4x4): sum dx, sum dy, sum |dx|, sum |dy|,
        with dx along the keypoint's orientation.
    """
    return _run(pyr, xy, scale, angle, layout)[1]


def oriented_descriptors(
    pyr: IntensityPyramid, xy: np.ndarray, scale: np.ndarray, layout: DescriptorLayout = MSURF
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`orientations`, then :func:`surf_descriptors` at them, in one pass per keypoint.

    Returns
    -------
    angle : (N,) float32
    descriptors : (N, 64) float32
    """
    return _run(pyr, xy, scale, None, layout)


def binary_descriptors(
    image_u8: np.ndarray, xy: np.ndarray, scale: np.ndarray, angle: np.ndarray, bits: int = 256
) -> tuple[np.ndarray, np.ndarray]:
    """TEBLID binary descriptors on given keypoints (Suarez et al. 2021).

    Parameters
    ----------
    image_u8 : (H, W) uint8
    xy : (N, 2) float32
    scale, angle : (N,) float32
        SURF scale s (the keypoint's size is 7.5 s) and orientation in degrees.
    bits : {256, 512}

    Returns
    -------
    kept : (K,) int64
        Indices of the keypoints TEBLID described (OpenCV 5.1 keeps all, but the
        Feature2D contract allows dropping some, so the caller is told which).
    descriptors : (K, bits // 8) uint8
    """
    n = xy.shape[0]
    if n == 0:
        return np.zeros(0, np.int64), np.zeros((0, bits // 8), np.uint8)
    size = cv2.xfeatures2d.TEBLID_SIZE_256_BITS if bits == 256 else cv2.xfeatures2d.TEBLID_SIZE_512_BITS
    # class_id carries each keypoint's index through OpenCV.
    tagged = list(
        map(
            cv2.KeyPoint,
            xy[:, 0].tolist(),
            xy[:, 1].tolist(),
            (scale * SIZE_PER_SCALE).tolist(),
            angle.tolist(),
            [0.0] * n,
            [0] * n,
            range(n),
        )
    )
    # 6.25 is the authors' setting for SURF-size keypoints.
    out_kp, desc = cv2.xfeatures2d.TEBLID.create(6.25, size).compute(image_u8, tagged)
    if desc is None or not out_kp:
        return np.zeros(0, np.int64), np.zeros((0, bits // 8), np.uint8)
    return np.fromiter((k.class_id for k in out_kp), np.int64, len(out_kp)), desc
