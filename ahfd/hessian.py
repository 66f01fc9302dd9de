"""SURF's Fast-Hessian blob detector (Bay et al. 2008), as array operations.

The box-filter approximations of the second derivatives are box sums on an
integral image, as in the paper, computed by a compiled kernel per layer.
Extrema are found by 3x3x3 non-maximum suppression and refined to sub-pixel
and sub-scale accuracy by a quadratic fit, in one compiled pass per layer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ._kernels.compiled import kernel
from .parallel import pmap, scratch

__all__ = [
    "AHFD_LAYER_SIZES",
    "Blobs",
    "fast_hessian",
    "find_extrema",
    "hessian_response",
    "integral_image",
    "pyramid_hessian",
    "surf_layer_sizes",
]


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


def integral_image(image: np.ndarray, reuse: str | None = None) -> np.ndarray:
    """The integral image the Hessian kernel reads: ``(H + 1, W + 1)``.

    uint32 sums modulo 2**32 for uint8/uint16 images (exact box sums), float64
    sums for float images. ``reuse`` names a per-thread scratch buffer for the
    uint32 sums (overwritten by the next call with that name).
    """
    if image.dtype in (np.uint8, np.uint16):
        integral_u32 = kernel("integral_u32")  # loaded on first use

        shape = (image.shape[0] + 1, image.shape[1] + 1)
        out = scratch(reuse, shape, np.uint32) if reuse else np.empty(shape, np.uint32)
        return integral_u32(image, out)
    return cv2.integral(image, sdepth=cv2.CV_64F)


def hessian_response(
    image: np.ndarray,
    size: int,
    out: np.ndarray | None = None,
    unit: float = 1.0,
    integral: np.ndarray | None = None,
) -> np.ndarray:
    """Determinant of the box-filter Hessian at every pixel.

    Parameters
    ----------
    image : (H, W) float32, uint8 or uint16
        Intensities times ``unit``.
    size : int
        Filter side L (a multiple of 3 whose third is odd: 9, 15, 21, ...).
    out : (H, W) float32, optional
        Where to write the result.
    unit : float
        Image value of intensity 1 (255 for an 8-bit image of [0, 1]).
    integral : ndarray, optional
        ``integral_image(image)``, when several sizes share it.

    Returns
    -------
    (H, W) float32
        ``(Dxx Dyy - (0.9 Dxy)^2) / (L^4 unit^2)``; zero where the filter leaves the image.

    Notes
    -----
    Every box sum is four reads of the integral image (Bay et al.), in a
    compiled kernel (:func:`ahfd._kernels.hessian.hessian_layer`) whose inner loop
    vectorises: 4.3x faster than one ``cv2.sepFilter2D`` per derivative for
    AHFD's four filters. On integer images the box sums are exact integers.
    """
    hessian_layer = kernel("hessian_layer")  # loaded on first use

    h, w = image.shape
    if out is None:
        out = np.empty((h, w), np.float32)
    if integral is None:
        integral = integral_image(image)
    hessian_layer(integral, size, 1.0 / (float(size) ** 2 * unit), integral.dtype == np.uint32, out)
    return out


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
    stack = np.ascontiguousarray(stack, np.float32)
    n, h, w = stack.shape
    if n < 3 or h < 3 or w < 3:
        return Blobs.empty()
    return Blobs.concat([_layer_extrema(stack, m, sizes, threshold, step, factor) for m in range(1, n - 1)])


def _float32_above(threshold: float) -> float:
    """The smallest float32 t with ``x >= t`` exactly when ``x > threshold`` (x float32)."""
    t = np.float32(threshold)
    return float(np.nextafter(t, np.float32(np.inf)) if float(t) <= threshold else t)


def _layer_extrema(
    stack: np.ndarray,
    m: int,
    sizes: Sequence[int],
    threshold: float,
    step: int,
    factor: float,
) -> Blobs:
    """Extrema of layer ``m`` against its 3x3x3 neighbourhood, interpolated.

    One pass of a compiled kernel (:func:`ahfd._kernels.hessian.layer_extrema`): each
    pixel is tested against its own layer first, and the few that pass against
    the layers below and above.
    """
    layer_extrema = kernel("layer_extrema")  # loaded on first use

    # The layer above has the widest filter: stay where it is valid (and >= 1 px from the edge).
    border = max(1, -(-((sizes[m + 1] - 1) // 2 + 1) // step))
    x, y, scale, response = layer_extrema(
        stack[m - 1],
        stack[m],
        stack[m + 1],
        np.float32(_float32_above(threshold)),
        border,
        step,
        float(factor),
        float(sizes[m]),
        float(sizes[m + 1]),
    )
    return Blobs(np.stack([x, y], -1), scale, response)


def pyramid_hessian(image: np.ndarray, octaves: int, threshold: float) -> Blobs:
    """AHFD's Fast-Hessian: the same four filters on each level of a 2x pyramid.

    Octave o filters the image box-downsampled by 2**o with sides 9, 15, 21,
    27, which approximates sides 9 * 2**o ... at full resolution at a quarter
    of the cost per octave. Detection scales 2.0, 2.8, 4.0, 5.6, ... are evenly
    spaced by sqrt(2).

    Parameters
    ----------
    image : (H, W) float32 or uint8
        Intensities in [0, 1], or 8-bit ones (intensity ``value / 255``), on
        which the box sums run exactly in integers (faster, same responses up
        to float rounding).
    octaves : int
    threshold : float
        Minimum determinant (intensities in [0, 1]).

    Returns
    -------
    Blobs
    """
    sizes = AHFD_LAYER_SIZES
    levels = _octave_images(image, octaves, sizes[-1] + 2)
    # Buffers shared by the tasks, owned by this thread.
    stacks = [scratch(f"hessian.stack{o}", (len(sizes), *lv.shape)) for o, (lv, _) in enumerate(levels)]
    integrals = [integral_image(lv, f"hessian.integral{o}") for o, (lv, _) in enumerate(levels)]

    def respond(task: tuple[int, int]) -> None:
        o, i = task
        hessian_response(levels[o][0], sizes[i], stacks[o][i], levels[o][1], integrals[o])

    def extrema(task: tuple[int, int]) -> Blobs:
        o, m = task
        return _layer_extrema(stacks[o], m, sizes, threshold, 1, 2.0**o)

    # Every layer of every octave, then every detection layer, as one flat list of tasks
    # each: the threads stay busy to the end (octave by octave they would wait on each other).
    pmap(respond, [(o, i) for o in range(len(levels)) for i in range(len(sizes))])
    return Blobs.concat(pmap(extrema, [(o, m) for o in range(len(levels)) for m in range(1, len(sizes) - 1)]))


# Largest unit of an integer octave image whose derivatives float32 still holds exactly:
# Dxx of the largest filter reaches 2 x 153 x unit (lobes of 9 x 17 pixels), and 2**23 / 306
# keeps units up to 255 * 4**3.
_MAX_EXACT_UNIT = 2**23 // (9 * 17 * 2)


def _octave_images(image: np.ndarray, octaves: int, min_side: int) -> list[tuple[np.ndarray, float]]:
    """The octave images of :func:`pyramid_hessian` and their units (value of intensity 1).

    Octave o + 1 is octave o box-downsampled by 2 after cropping to even sides.
    A uint8 image (intensity ``value / 255``) gives integer octave images: octave o
    holds the sums of its 4**o full-resolution pixels (uint16, unit ``255 * 4**o``),
    the same image as the float pyramid without its rounding, whose box sums
    are exact integers.
    """
    if image.dtype == np.uint8:
        base, unit = scratch("octave.base", image.shape), 255.0
        base[...] = image  # 2x2 means of integers stay exact in float32
    else:
        base, unit = image, 1.0
    means = [base]
    while len(means) < octaves:
        h, w = means[-1].shape
        if min(h, w) < 2 * min_side:
            break
        # Crop to even sides so that pixel j covers full-resolution 2j, 2j + 1 exactly.
        half = scratch(f"octave.mean{len(means)}", (h // 2, w // 2))
        means.append(
            cv2.resize(
                means[-1][: h // 2 * 2, : w // 2 * 2],
                (w // 2, h // 2),
                dst=half,
                interpolation=cv2.INTER_AREA,
            )
        )
    levels: list[tuple[np.ndarray, float]] = []
    for o, mean in enumerate(means):
        if min(mean.shape) < min_side:
            continue
        if o == 0 or unit == 1.0:
            levels.append((image if o == 0 else mean, unit))
        elif unit * 4**o <= _MAX_EXACT_UNIT:
            sums = scratch(f"octave.sums{o}", mean.shape, np.uint16)
            np.multiply(mean, np.float32(4**o), out=sums, casting="unsafe")  # exact integers
            levels.append((sums, unit * 4**o))
        else:
            levels.append((mean, unit))
    return levels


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
    integral = integral_image(image)
    parts = []
    for octave in range(octaves):
        sizes = surf_layer_sizes(octave, layers)
        step = 2**octave
        if min(image.shape) < sizes[-1] + 2:
            break
        for size in sizes:
            if size not in cache:
                cache[size] = hessian_response(image, size, integral=integral)
        stack = np.stack([cache[size][::step, ::step] for size in sizes])
        parts.append(find_extrema(stack, sizes, threshold, step=step, factor=1.0))
    return Blobs.concat(parts)
