"""Input validation and conversion at the API boundary.

Everything downstream works on a C-contiguous float32 grey image in [0, 1];
this module is the only place that knows about dtypes, channel layouts and
masks as the user hands them in.
"""

from __future__ import annotations

import cv2
import numpy as np

from .errors import InvalidImageError, InvalidMaskError
from .parallel import scratch

__all__ = [
    "BIT_DEPTHS",
    "FLOAT_QUANTILES",
    "MIN_IMAGE_SIDE",
    "bit_depth",
    "check_image",
    "to_gray_float",
    "unit_float",
    "validate_mask",
]

#: Smallest accepted image side in pixels: the smallest Hessian filter (9 px)
#: plus the border it needs, and room for one descriptor window.
MIN_IMAGE_SIDE = 16

_SCALES = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}
#: Bit depths the values of a 16-bit image may have (8 saved as 16, 10- and 12-bit cameras,
#: 14-bit sensors): the range of an integer image is that of the smallest depth holding its values.
BIT_DEPTHS = (8, 10, 12, 14, 16)
#: A float image outside [0, 1] is stretched between these quantiles of its values (robust: one
#: wild pixel does not darken the rest) and clipped.
FLOAT_QUANTILES = (0.001, 0.999)


def bit_depth(image: np.ndarray) -> int:
    """The bit depth of an integer image's values: 8 for uint8; for uint16 the smallest of
    :data:`BIT_DEPTHS` that holds its largest value (a 16-bit file holding 0..255 is 8-bit)."""
    if image.dtype == np.uint8:
        return 8
    top = int(image.max()) if image.size else 0
    return next(d for d in BIT_DEPTHS if top < 1 << d)


def _float_range(image: np.ndarray) -> tuple[float, float]:
    """The range a float image outside [0, 1] is stretched from: robust quantiles, else its extremes."""
    lo, hi = (float(v) for v in np.quantile(image, FLOAT_QUANTILES))
    if hi > lo:
        return lo, hi
    return float(image.min()), float(image.max())


def check_image(image: object, name: str = "image") -> np.ndarray:
    """The image as every entry point takes it, or one error saying what is wrong and what to do.

    Parameters
    ----------
    image : object
        Should be an ``(H, W)``, ``(H, W, 1)``, ``(H, W, 3)`` (BGR) or ``(H, W, 4)`` (BGRA) array of
        uint8, uint16, float32 or float64, finite, at least :data:`MIN_IMAGE_SIDE` px a side.
    name : str
        How the image is called in the message (a file name, ``"image1"``).

    Returns
    -------
    ndarray
        ``image``, with a single channel axis dropped.

    Raises
    ------
    InvalidImageError
    """
    if not isinstance(image, np.ndarray):
        raise InvalidImageError(
            f"{name}: expected a numpy array, got {type(image).__name__}; "
            "load files with cv2.imread or infra.io.read_image first"
        )
    if image.size == 0:
        raise InvalidImageError(f"{name}: the image is empty (shape {image.shape})")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
        raise InvalidImageError(
            f"{name}: shape {image.shape} is not an image; expected (H, W) grey, "
            "(H, W, 3) BGR or (H, W, 4) BGRA"
        )
    h, w = image.shape[:2]
    if min(h, w) < MIN_IMAGE_SIDE:
        raise InvalidImageError(
            f"{name}: {w}x{h} px is smaller than the smallest filter; "
            f"images need at least {MIN_IMAGE_SIDE} px per side (upsample it first)"
        )
    if image.dtype not in _SCALES and image.dtype not in (np.float32, np.float64):
        raise InvalidImageError(
            f"{name}: dtype {image.dtype} is not supported; use uint8, uint16, float32 or float64 "
            "(e.g. image.astype(np.float32))"
        )
    if image.dtype.kind == "f":
        finite = np.isfinite(image)
        if not finite.all():
            bad = int(np.count_nonzero(~finite))
            raise InvalidImageError(
                f"{name}: {bad} NaN or infinite values; replace them (e.g. np.nan_to_num) "
                "or mask them out before detection"
            )
    return image


def unit_float(image: np.ndarray) -> np.ndarray:
    """A finite float image as float32 in [0, 1]: as it is when it lies in [0, 1], else stretched
    between robust quantiles of its values (:data:`FLOAT_QUANTILES`) and clipped; any layout."""
    if float(image.min()) >= 0.0 and float(image.max()) <= 1.0:
        return image.astype(np.float32)
    lo, hi = _float_range(image)
    # Stretch in the input's precision: float64 values may exceed float32's range.
    wide = image.astype(np.float64)  # float32 ranges near its maximum overflow in float32
    stretched = (wide - lo) / (hi - lo) if hi > lo else np.zeros_like(wide)
    return np.clip(stretched, 0.0, 1.0).astype(np.float32)


def to_gray_float(image: object, name: str = "image") -> np.ndarray:
    """Convert any supported image to float32 grey in [0, 1].

    Parameters
    ----------
    image : ndarray
        ``(H, W)``, ``(H, W, 1)``, ``(H, W, 3)`` (BGR) or ``(H, W, 4)`` (BGRA);
        dtype uint8, uint16, float32 or float64. Integer images are scaled by their bit
        depth (:func:`bit_depth`: a 16-bit image holding 12-bit values by 4095); float images
        in [0, 1] are taken as they are, others stretched to [0, 1] between robust quantiles
        of their values (:data:`FLOAT_QUANTILES`) and clipped.
    name : str
        How the image is called in error messages (a file name, ``"image1"``).

    Returns
    -------
    gray : (H, W) float32
        C-contiguous grey image in [0, 1].

    Raises
    ------
    InvalidImageError
        For non-arrays, wrong dimensionality or channel count, unsupported
        dtypes, non-finite values and images smaller than ``MIN_IMAGE_SIDE``.
    """
    image = check_image(image, name)
    dtype = image.dtype
    if dtype in _SCALES:
        # One pass (cast and scale) into a reused buffer when a colour conversion follows.
        out = scratch("image.float", image.shape) if image.ndim == 3 else None
        scale = _SCALES[dtype] if dtype == np.uint8 else float((1 << bit_depth(image)) - 1)
        gray = np.multiply(image, np.float32(1.0 / scale), out=out, dtype=np.float32)
    else:  # float32 or float64, finite (check_image)
        gray = unit_float(image)
    if gray.ndim == 3:
        code = cv2.COLOR_BGR2GRAY if gray.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        gray = cv2.cvtColor(gray, code)
    return np.ascontiguousarray(gray, dtype=np.float32)


def validate_mask(mask: object, shape: tuple[int, int], name: str = "mask") -> np.ndarray | None:
    """Return ``mask`` as a (H, W) bool array (True = detect here), or None.

    Raises
    ------
    InvalidMaskError
        When the mask is not a 2-D array of the image's size.
    """
    if mask is None:
        return None
    if not isinstance(mask, np.ndarray):
        raise InvalidMaskError(f"{name}: expected a numpy array, got {type(mask).__name__}")
    if mask.ndim == 3 and mask.shape[2] == 1:
        mask = mask[:, :, 0]
    if mask.shape != tuple(shape):
        raise InvalidMaskError(
            f"{name}: shape {mask.shape} does not match the image ({shape[0]}, {shape[1]}); "
            "a mask must have the image's height and width"
        )
    if mask.dtype.kind not in "biuf":
        raise InvalidMaskError(f"{name}: dtype {mask.dtype} is not a mask; use uint8 or bool")
    if mask.dtype.kind == "f" and not np.isfinite(mask).all():  # NaN != 0 would count as "use"
        raise InvalidMaskError(f"{name}: NaN or infinite values; use 0 (ignore) and non-zero (use)")
    return np.asarray(mask != 0)
