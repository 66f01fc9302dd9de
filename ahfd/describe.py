"""Paper 3.5: orientation and the (modified) SURF descriptor, batched over keypoints.

Intensities are read from a half-octave pyramid: a keypoint of scale s
samples the level whose pixel is about s wide, on a grid of spacing s that is
rotated by the keypoint's angle. Central differences on that patch are the
Haar responses of SURF (span 2 s) already expressed in the keypoint's frame,
so no per-sample rotation is needed. All patches of a level come from one
``cv2.remap`` call and the subregion sums are two small matrix products: no
Python loop runs over keypoints.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import cv2
import numpy as np

from ._parallel import scratch
from .types import SIZE_PER_SCALE

__all__ = [
    "MSURF",
    "SURF64",
    "DescriptorLayout",
    "IntensityPyramid",
    "binary_descriptors",
    "orientations",
    "surf_descriptors",
]

# remap's maps are kept below SHRT_MAX rows; runs of 8192 samples keep both maps in a
# core's cache (measured 1-1.3 % faster extraction than 16384, one thread, same process).
_CHUNK = 8192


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

    def build(self, levels: np.ndarray) -> None:
        """Build the given levels now (so that threads only read)."""
        for k in sorted(int(k) for k in levels):
            self.level(k)

    def level(self, k: int) -> np.ndarray:
        """Level k, (round(H / 2**(k/2)), round(W / 2**(k/2))) float32."""
        if k not in self._levels:
            h, w = self.shape
            f = 2.0 ** (k / 2.0)
            size = (max(2, round(w / f)), max(2, round(h / f)))
            # Build from the nearest finer octave: cheaper and as smooth.
            src = self.level(k - 2) if k >= 2 else self.image
            self._levels[k] = self.image if k == 0 else cv2.resize(src, size, interpolation=cv2.INTER_AREA)
        return self._levels[k]


def level_of(scale: np.ndarray) -> np.ndarray:
    """Pyramid level whose pixel is closest to s wide (k = round(2 log2 s))."""
    return np.clip(np.rint(2.0 * np.log2(np.maximum(scale, 1e-3))), 0, 16).astype(np.int64)


def sample_patches(
    pyr: IntensityPyramid, xy: np.ndarray, scale: np.ndarray, angle: np.ndarray, grid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Intensity patches on a rotated square grid around each keypoint.

    Parameters
    ----------
    pyr : IntensityPyramid
    xy : (N, 2) float32
    scale : (N,) float32
    angle : (N,) float32
        Degrees; the grid's u axis points along the angle.
    grid : (m,) float32
        Sample positions along each axis in units of s.

    Returns
    -------
    patches : (m, N * m) float32
        The patches side by side, in the order ``order``: ``patches[i, p * m + j]``
        is the intensity at ``xy[n] + s R(angle) (grid[j], grid[i])`` for
        ``n = order[p]``, zero outside the image. One wide image, so that
        OpenCV filters and matrix products run on all patches at once.
    order : (N,) int64
        Keypoints sorted by pyramid level (each level is one contiguous run).
    """
    n, m = xy.shape[0], grid.size
    out = scratch(f"patches{m}", (m, n * m))
    levels = level_of(scale)
    order = np.argsort(levels, kind="stable")
    if n == 0:
        return out, order
    theta = np.radians(angle[order].astype(np.float32))
    x, y, s = xy[order, 0], xy[order, 1], scale[order].astype(np.float32)
    c, si = np.cos(theta) * s, np.sin(theta) * s
    g = grid.astype(np.float32)
    h, w = pyr.shape
    bounds = np.concatenate([[0], np.flatnonzero(np.diff(levels[order])) + 1, [n]])
    per_call = max(1, (_CHUNK - 1) // m)  # remap's output stays below SHRT_MAX columns
    for lo, hi in itertools.pairwise(bounds):
        img = pyr.level(int(levels[order[lo]]))
        rx, ry = np.float32(img.shape[1] / w), np.float32(img.shape[0] / h)
        for a in range(lo, hi, per_call):
            b = min(a + per_call, hi)
            # Level coordinates at (i, p, j) are affine in v = grid[i] and u = grid[j]:
            # x = x0 + c u - si v, y = y0 + si u + c v (scaled to the level).
            x0, y0 = (x[a:b] + 0.5) * rx - 0.5, (y[a:b] + 0.5) * ry - 0.5
            px = np.add(
                (x0 - g[:, None] * (si[a:b] * rx))[:, :, None],
                (c[a:b] * rx)[None, :, None] * g,
                out=scratch("patches.px", (m, b - a, m)),
            )
            py = np.add(
                (y0 + g[:, None] * (c[a:b] * ry))[:, :, None],
                (si[a:b] * ry)[None, :, None] * g,
                out=scratch("patches.py", (m, b - a, m)),
            )
            cv2.remap(  # straight into this run's columns of the wide image
                img,
                px.reshape(m, -1),
                py.reshape(m, -1),
                cv2.INTER_LINEAR,
                dst=out[:, a * m : b * m],
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
    return out, order


def _haar(patches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sobel responses of side-by-side patches ((m, N m) -> two (m, N m) arrays).

    The difference spans 2 samples (2 s, SURF's Haar side) and the [1, 2, 1]
    weights across it stand in for the Haar box's extent. The first and last
    row and column of each patch are not valid responses: callers give them
    zero weight.
    """
    dx = cv2.Sobel(patches, cv2.CV_32F, 1, 0, dst=scratch("haar.dx", patches.shape), ksize=3)
    dy = cv2.Sobel(patches, cv2.CV_32F, 0, 1, dst=scratch("haar.dy", patches.shape), ksize=3)
    return dx, dy


# Orientation (Bay et al.): responses in a disc of radius 6 s at step s, Gaussian 2.5 s,
# the longest vector sum in a sliding window of pi / 3.
_ORI_GRID = np.arange(-7, 8, dtype=np.float32)  # 15 samples: 13 x 13 interior responses
_ORI_R2 = (_ORI_GRID[:, None] ** 2 + _ORI_GRID[None, :] ** 2).ravel()
_ORI_SEL = np.nonzero(_ORI_R2 < 36)[0]  # inside the disc, so never a patch border
_ORI_WEIGHT = np.exp(-_ORI_R2[_ORI_SEL] / (2 * 2.5**2)).astype(np.float32)
# The disc row by row: (row, first column, end column), in the order of _ORI_SEL.
_ORI_ROWS = tuple(
    (int(i), int(cols.min()), int(cols.max()) + 1)
    for i in np.unique(_ORI_SEL // _ORI_GRID.size)
    for cols in [_ORI_SEL[_ORI_SEL // _ORI_GRID.size == i] % _ORI_GRID.size]
)
_ORI_BINS = 36
_ORI_WINDOW = 6  # pi / 3 of 36 bins


def orientations(pyr: IntensityPyramid, xy: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """SURF dominant orientation: the longest sum of Haar responses in a pi/3 window.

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
    n = xy.shape[0]
    if n == 0:
        return np.zeros(0, np.float32)
    m = _ORI_GRID.size
    patches, order = sample_patches(pyr, xy, scale, np.zeros(n, np.float32), _ORI_GRID)
    dx, dy = _haar(patches)
    # Disc samples of every keypoint straight from the side-by-side layout: (n, 109),
    # one slice per disc row (sample (i, j) of keypoint p is [i, p, j] of (m, n, m)).
    k = _ORI_SEL.size
    dx3, dy3 = dx.reshape(m, n, m), dy.reshape(m, n, m)
    gx = np.concatenate([dx3[i, :, a:b] for i, a, b in _ORI_ROWS], 1, out=scratch("ori.gx", (n, k)))
    gy = np.concatenate([dy3[i, :, a:b] for i, a, b in _ORI_ROWS], 1, out=scratch("ori.gy", (n, k)))
    gx *= _ORI_WEIGHT
    gy *= _ORI_WEIGHT
    phase = cv2.phase(gx, gy, scratch("ori.phase", (n, k)), angleInDegrees=True)  # [0, 360)
    # Nearest bin centre (bin k covers k * 10 deg +- 5 deg); 36 wraps to 0.
    b = cv2.convertScaleAbs(phase, scratch("ori.bin", (n, k), np.uint8), alpha=_ORI_BINS / 360.0)
    b[b == _ORI_BINS] = 0
    flat_pos = scratch("ori.pos", (n, k), np.int64)
    flat = np.add((np.arange(n, dtype=np.int64) * _ORI_BINS)[:, None], b, out=flat_pos).ravel()
    wx, wy = (_window_sums(flat, g, n, name) for g, name in ((gx, "ori.x"), (gy, "ori.y")))
    strength = np.multiply(wx, wx, out=scratch("ori.strength", wx.shape, np.float64))
    strength += np.multiply(wy, wy, out=scratch("ori.strength.y", wy.shape, np.float64))
    best = np.argmax(strength, axis=1)
    rows = np.arange(n)
    angle = np.empty(n, np.float32)
    angle[order] = np.mod(np.degrees(np.arctan2(wy[rows, best], wx[rows, best])), 360.0)
    angle[angle >= 360.0] = 0.0  # float32 rounding of 359.99999...
    return angle


def _window_sums(flat: np.ndarray, weights: np.ndarray, n: int, name: str) -> np.ndarray:
    """Sums of ``weights`` in every pi/3 window of each keypoint's 36-bin histogram.

    Parameters
    ----------
    flat : (n * k,) int64
        Histogram bin of each weight, offset by 36 per keypoint.
    weights : (n, k) float32
    n : int
    name : str
        Prefix of the scratch buffers.

    Returns
    -------
    (n, 36) float64
        Window w covers bins w .. w + 5 (cyclically): differences of the
        cumulative histogram extended by one window. Reused buffer.
    """
    wide = scratch(f"{name}.weights", weights.shape, np.float64)
    np.copyto(wide, weights)  # bincount sums in float64: hand it float64 (no hidden copy)
    hist = np.bincount(flat, wide.reshape(-1), n * _ORI_BINS).reshape(n, _ORI_BINS)
    extended = scratch(f"{name}.extended", (n, 1 + _ORI_BINS + _ORI_WINDOW), np.float64)
    extended[:, 0] = 0.0
    extended[:, 1 : 1 + _ORI_BINS] = hist
    extended[:, 1 + _ORI_BINS :] = hist[:, :_ORI_WINDOW]
    cum = np.cumsum(extended, 1, out=scratch(f"{name}.cum", extended.shape, np.float64))
    out = scratch(f"{name}.window", (n, _ORI_BINS), np.float64)
    return np.subtract(cum[:, _ORI_WINDOW : _ORI_WINDOW + _ORI_BINS], cum[:, :_ORI_BINS], out=out)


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
    n = xy.shape[0]
    if n == 0:
        return np.zeros((0, 64), np.float32)
    g = layout.grid
    m = g.size + 2
    grid = np.concatenate([[g[0] - 1], g, [g[-1] + 1]]).astype(np.float32)  # one sample of border
    patches, order = sample_patches(pyr, xy, scale, angle, grid)
    dx, dy = _haar(patches)
    wt = np.zeros((4, m), np.float32)
    wt[:, 1:-1] = layout.weights  # border samples get no weight
    # desc[n, a, b] = sum_ij W[a, i] W[b, j] f[i, n, j] for f in dx, dy, |dx|, |dy|:
    # two plain matrix products on the side-by-side layout.
    # desc[n, a, b, f] of the four sums, in keypoint order of the patches.
    sums = scratch("desc.sums", (n, 4, 4, 4))
    cols = scratch("desc.cols", (m * n, 4))
    # |dx| goes into the patch buffer (no longer needed) and |dy| over dy, after dy was used.
    for c, f in enumerate((dx, dy, lambda: np.abs(dx, out=patches), lambda: np.abs(dy, out=dy))):
        f = f() if callable(f) else f
        np.matmul(f.reshape(m * n, m), wt.T, out=cols)  # (m n, 4) = [i, n, b]: sum over j
        part = (wt @ cols.reshape(m, n * 4)).reshape(4, n, 4)  # [a, n, b]: sum over i
        np.multiply(part.transpose(1, 0, 2), layout.region_weight, out=sums[..., c])
    desc = np.take(sums.reshape(n, 64), np.argsort(order), axis=0)
    norm = np.linalg.norm(desc, axis=1, keepdims=True)
    return np.divide(desc, norm, out=np.zeros_like(desc), where=norm > 0)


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
    out_kp, desc = cv2.xfeatures2d.TEBLID_create(6.25, size).compute(image_u8, tagged)
    if desc is None or not out_kp:
        return np.zeros(0, np.int64), np.zeros((0, bits // 8), np.uint8)
    return np.fromiter((k.class_id for k in out_kp), np.int64, len(out_kp)), desc
