"""SURF's Fast-Hessian blob detector (Bay et al. 2008), as array operations.

The box-filter approximations of the second derivatives are built from one
``cv2.boxFilter`` per derivative and shifted views of it: a lobe of Dxx is the
same box moved by one lobe width, so Dxx = B(x - l) + B(x + l) - 2 B(x).
Extrema are found by 3x3x3 non-maximum suppression with ``cv2.dilate`` and
refined to sub-pixel and sub-scale accuracy by a batched quadratic fit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ._parallel import pmap, scratch

__all__ = [
    "AHFD_LAYER_SIZES",
    "Blobs",
    "fast_hessian",
    "find_extrema",
    "hessian_response",
    "pyramid_hessian",
    "surf_layer_sizes",
]

_KERNEL3 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True, eq=False)
class Blobs:
    """Fast-Hessian extrema in full-resolution coordinates.

    Attributes
    ----------
    xy : (N, 2) float32
        Centres, (x, y) pixels.
    scale : (N,) float32
        SURF scale s = 1.2 L / 9 in pixels (L: interpolated filter side).
    response : (N,) float32
        Determinant of the approximated Hessian at the extremum.
    """

    xy: np.ndarray
    scale: np.ndarray
    response: np.ndarray

    @staticmethod
    def empty() -> Blobs:
        return Blobs(np.zeros((0, 2), np.float32), np.zeros(0, np.float32), np.zeros(0, np.float32))

    @staticmethod
    def concat(parts: Sequence[Blobs]) -> Blobs:
        if not parts:
            return Blobs.empty()
        return Blobs(
            np.concatenate([p.xy for p in parts]),
            np.concatenate([p.scale for p in parts]),
            np.concatenate([p.response for p in parts]),
        )


#: Filter sides of every octave in AHFD's pyramid layout (octave o runs them on
#: the image downsampled by 2**o, so detection scales are spaced by sqrt(2)).
AHFD_LAYER_SIZES = (9, 15, 21, 27)


def surf_layer_sizes(octave: int, layers: int = 4) -> list[int]:
    """Filter sides of one octave in Bay et al.'s layout: 9, 15, 21, 27; 15, 27, 39, 51; ..."""
    return [3 * ((2 ** (octave + 1)) * (i + 1) + 1) for i in range(layers)]


def hessian_response(image: np.ndarray, size: int, out: np.ndarray | None = None) -> np.ndarray:
    """Determinant of the box-filter Hessian at every pixel.

    Parameters
    ----------
    image : (H, W) float32
    size : int
        Filter side L (a multiple of 3 whose third is odd: 9, 15, 21, ...).
    out : (H, W) float32, optional
        Where to write the result.

    Returns
    -------
    (H, W) float32
        ``(Dxx Dyy - (0.9 Dxy)^2) / L^4``; zero where the filter leaves the image.

    Notes
    -----
    ``cv2.boxFilter`` (running sums, O(1) per pixel) gives the same box sums
    as lookups in an integral image, and measured faster here than four
    float64 lookups per box. Temporaries live in per-thread scratch buffers.
    """
    lobe = size // 3
    half = (lobe + 1) // 2
    pad = lobe + half
    h, w = image.shape
    hp, wp = h + 2 * pad, w + 2 * pad
    padded = cv2.copyMakeBorder(
        image, pad, pad, pad, pad, cv2.BORDER_REPLICATE, dst=scratch("hessian.padded", (hp, wp))
    )
    box = scratch("hessian.box", (hp, wp))
    dxx, dyy, dxy, tmp = (scratch(f"hessian.{k}", (h, w)) for k in ("dxx", "dyy", "dxy", "tmp"))
    if out is None:
        out = np.empty((h, w), np.float32)

    def view(b: np.ndarray, dy: int, dx: int) -> np.ndarray:
        return b[pad + dy : pad + dy + h, pad + dx : pad + dx + w]

    # A lobe is the same box moved by one lobe width: Dxx = B(x - l) + B(x + l) - 2 B(x).
    cv2.boxFilter(padded, -1, (lobe, 2 * lobe - 1), dst=box, normalize=False)
    cv2.add(view(box, 0, -lobe), view(box, 0, lobe), dst=dxx)
    cv2.scaleAdd(view(box, 0, 0), -2.0, dxx, dst=dxx)
    cv2.boxFilter(padded, -1, (2 * lobe - 1, lobe), dst=box, normalize=False)
    cv2.add(view(box, -lobe, 0), view(box, lobe, 0), dst=dyy)
    cv2.scaleAdd(view(box, 0, 0), -2.0, dyy, dst=dyy)
    cv2.boxFilter(padded, -1, (lobe, lobe), dst=box, normalize=False)
    cv2.add(view(box, -half, -half), view(box, half, half), dst=dxy)
    cv2.add(view(box, -half, half), view(box, half, -half), dst=tmp)
    cv2.subtract(dxy, tmp, dst=dxy)
    inv_area2 = 1.0 / float(size) ** 4
    cv2.multiply(dxx, dyy, dst=out, scale=inv_area2)
    cv2.multiply(dxy, dxy, dst=tmp, scale=0.81 * inv_area2)
    cv2.subtract(out, tmp, dst=out)
    det = out
    border = min((size - 1) // 2 + 1, h, w)
    det[:border] = 0
    det[-border:] = 0
    det[:, :border] = 0
    det[:, -border:] = 0
    return det


def find_extrema(
    stack: np.ndarray,
    sizes: Sequence[int],
    threshold: float,
    step: int = 1,
    factor: float = 1.0,
) -> Blobs:
    """3x3x3 maxima of a determinant stack, interpolated in position and scale.

    Parameters
    ----------
    stack : (S, h, w) float32
        Responses of S >= 3 layers sampled every ``step`` pixels of an image
        that is itself ``factor`` times smaller than full resolution.
    sizes : sequence of int
        Filter side of each layer (equally spaced).
    threshold : float
        Minimum determinant.
    step, factor : int, float
        Sampling step on the octave image and the octave image's downsampling
        factor; grid (i, j) maps to full-resolution x = (j * step + 0.5) * factor - 0.5.

    Returns
    -------
    Blobs
    """
    n, h, w = stack.shape
    if n < 3 or h < 3 or w < 3:
        return Blobs.empty()
    dilated = scratch("extrema.dilated", stack.shape)
    for i, layer in enumerate(stack):
        cv2.dilate(layer, _KERNEL3, dst=dilated[i])
    return Blobs.concat(
        [_layer_extrema(stack, dilated, m, sizes, threshold, step, factor) for m in range(1, n - 1)]
    )


def _layer_extrema(
    stack: np.ndarray,
    dilated: np.ndarray,
    m: int,
    sizes: Sequence[int],
    threshold: float,
    step: int,
    factor: float,
) -> Blobs:
    """Extrema of layer ``m`` against its 3x3x3 neighbourhood (``dilated``: 3x3 maxima per layer)."""
    h, w = stack.shape[1:]
    neighbourhood = scratch("extrema.neighbourhood", (h, w))
    candidate = scratch("extrema.candidate", (h, w), np.uint8)
    above = scratch("extrema.above", (h, w), np.uint8)
    cv2.max(dilated[m - 1], dilated[m], dst=neighbourhood)
    cv2.max(neighbourhood, dilated[m + 1], dst=neighbourhood)
    cv2.compare(stack[m], neighbourhood, cv2.CMP_GE, dst=candidate)
    cv2.compare(stack[m], threshold, cv2.CMP_GT, dst=above)
    cv2.bitwise_and(candidate, above, dst=candidate)
    # The layer above has the widest filter: stay where it is valid.
    border = max(1, -(-((sizes[m + 1] - 1) // 2 + 1) // step))
    candidate[:border] = 0
    candidate[-border:] = 0
    candidate[:, :border] = 0
    candidate[:, -border:] = 0
    points = cv2.findNonZero(candidate)
    if points is None:
        return Blobs.empty()
    points = points.reshape(-1, 2)
    return _interpolate(stack, m, points[:, 1], points[:, 0], sizes, step, factor)


def _interpolate(
    stack: np.ndarray, m: int, ys: np.ndarray, xs: np.ndarray, sizes: Sequence[int], step: int, factor: float
) -> Blobs:
    """Fit a 3-D quadratic around each candidate and move to its vertex."""
    c, lo, hi = stack[m], stack[m - 1], stack[m + 1]
    v = c[ys, xs]
    gx = (c[ys, xs + 1] - c[ys, xs - 1]) * 0.5
    gy = (c[ys + 1, xs] - c[ys - 1, xs]) * 0.5
    gs = (hi[ys, xs] - lo[ys, xs]) * 0.5
    hxx = c[ys, xs + 1] + c[ys, xs - 1] - 2 * v
    hyy = c[ys + 1, xs] + c[ys - 1, xs] - 2 * v
    hss = hi[ys, xs] + lo[ys, xs] - 2 * v
    hxy = (c[ys + 1, xs + 1] - c[ys + 1, xs - 1] - c[ys - 1, xs + 1] + c[ys - 1, xs - 1]) * 0.25
    hxs = (hi[ys, xs + 1] - hi[ys, xs - 1] - lo[ys, xs + 1] + lo[ys, xs - 1]) * 0.25
    hys = (hi[ys + 1, xs] - hi[ys - 1, xs] - lo[ys + 1, xs] + lo[ys - 1, xs]) * 0.25
    # Solve hess @ offset = -grad for every candidate at once (Cramer's rule on
    # the symmetric 3x3 system; np.linalg.solve on stacks is several times slower).
    hxx, hyy, hss, hxy, hxs, hys = (a.astype(np.float64) for a in (hxx, hyy, hss, hxy, hxs, hys))
    c00 = hyy * hss - hys * hys
    c01 = hxs * hys - hxy * hss
    c02 = hxy * hys - hxs * hyy
    det = hxx * c00 + hxy * c01 + hxs * c02
    ok = np.abs(det) > 1e-30
    inv = np.divide(-1.0, det, out=np.zeros_like(det), where=ok)
    c11 = hxx * hss - hxs * hxs
    c12 = hxy * hxs - hxx * hys
    c22 = hxx * hyy - hxy * hxy
    grad = np.stack([gx, gy, gs], -1).astype(np.float64)
    offset = np.stack(
        [
            (c00 * gx + c01 * gy + c02 * gs) * inv,
            (c01 * gx + c11 * gy + c12 * gs) * inv,
            (c02 * gx + c12 * gy + c22 * gs) * inv,
        ],
        -1,
    )
    # Bay et al. keep an extremum when the vertex stays within one sample.
    ok &= np.all(np.abs(offset) <= 1.0, axis=1)
    offset, ys, xs, v, grad = offset[ok], ys[ok], xs[ok], v[ok], grad[ok]
    x = ((xs + offset[:, 0]) * step + 0.5) * factor - 0.5
    y = ((ys + offset[:, 1]) * step + 0.5) * factor - 0.5
    size = sizes[m] + offset[:, 2] * (sizes[m + 1] - sizes[m])
    response = v + 0.5 * np.einsum("ij,ij->i", grad, offset)
    return Blobs(
        np.stack([x, y], -1).astype(np.float32),
        (1.2 / 9.0 * size * factor).astype(np.float32),
        response.astype(np.float32),
    )


def pyramid_hessian(image: np.ndarray, octaves: int, threshold: float) -> Blobs:
    """AHFD's Fast-Hessian: the same four filters on each level of a 2x pyramid.

    Octave o filters the image box-downsampled by 2**o with sides 9, 15, 21,
    27, which approximates sides 9 * 2**o ... at full resolution at a quarter
    of the cost per octave. Detection scales 2.0, 2.8, 4.0, 5.6, ... are evenly
    spaced by sqrt(2).

    Parameters
    ----------
    image : (H, W) float32
    octaves : int
    threshold : float
        Minimum determinant (image in [0, 1]).

    Returns
    -------
    Blobs
    """
    sizes = AHFD_LAYER_SIZES
    levels = [image]
    while len(levels) < octaves:
        h, w = levels[-1].shape
        if min(h, w) < 2 * (sizes[-1] + 2):
            break
        # Crop to even sides so that pixel j covers full-resolution 2j, 2j + 1 exactly.
        levels.append(
            cv2.resize(levels[-1][: h // 2 * 2, : w // 2 * 2], (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        )
    levels = [lv for lv in levels if min(lv.shape) >= sizes[-1] + 2]
    # Buffers shared by the tasks, owned by this thread.
    stacks = [scratch(f"hessian.stack{o}", (len(sizes), *lv.shape)) for o, lv in enumerate(levels)]
    dilated = [scratch(f"hessian.dilated{o}", (len(sizes), *lv.shape)) for o, lv in enumerate(levels)]

    def respond(task: tuple[int, int]) -> None:
        o, i = task
        hessian_response(levels[o], sizes[i], stacks[o][i])
        cv2.dilate(stacks[o][i], _KERNEL3, dst=dilated[o][i])

    def extrema(task: tuple[int, int]) -> Blobs:
        o, m = task
        return _layer_extrema(stacks[o], dilated[o], m, sizes, threshold, 1, 2.0**o)

    # Every layer of every octave, then every detection layer, as one flat list of tasks
    # each: the threads stay busy to the end (octave by octave they would wait on each other).
    pmap(respond, [(o, i) for o in range(len(levels)) for i in range(len(sizes))])
    return Blobs.concat(pmap(extrema, [(o, m) for o in range(len(levels)) for m in range(1, len(sizes) - 1)]))


def fast_hessian(
    image: np.ndarray, octaves: int = 4, layers: int = 4, threshold: float = 100 / 255**2
) -> Blobs:
    """Bay et al.'s Fast-Hessian on the full-resolution image.

    Octave o uses sides :func:`surf_layer_sizes` sampled every 2**o pixels,
    as in the paper and OpenCV's implementation (``hessianThreshold=100`` on
    8-bit intensities is ``100 / 255**2`` here).

    Returns
    -------
    Blobs
    """
    cache: dict[int, np.ndarray] = {}
    parts = []
    for octave in range(octaves):
        sizes = surf_layer_sizes(octave, layers)
        step = 2**octave
        if min(image.shape) < sizes[-1] + 2:
            break
        for size in sizes:
            if size not in cache:
                cache[size] = hessian_response(image, size)  # faithful baseline: not tuned for speed
        stack = np.stack([cache[size][::step, ::step] for size in sizes])
        parts.append(find_extrema(stack, sizes, threshold, step=step, factor=1.0))
    return Blobs.concat(parts)
