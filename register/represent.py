"""What the matcher sees: grey levels, their inverse, a ridge map, a stain density, and where the
content is.

Multi-modal pairs (colour fundus against fluorescein angiography, two stains, two
sensors) do not share grey levels: vessels are dark in one image and bright in the
other. Three representations cover the cases measured in ``docs/register.md``:

- ``gray``: the image as it is (same modality);
- ``inverted``: the moving image's grey levels inverted (contrast inversion);
- ``ridge``: the largest absolute Hessian eigenvalue over two scales, which marks
  vessels, ducts and edges whatever their polarity;
- ``stain``: the hematoxylin density of colour deconvolution (Ruifrok & Johnston 2001,
  :func:`skimage.color.rgb2hed`). Consecutive sections in two stains (H&E against an
  immunostain with a hematoxylin counterstain) share the nuclei's hematoxylin, not their colour
  or grey levels. It needs colour in both images (:data:`FROM_COLOUR`); on grey levels it is
  their optical density.
"""

from __future__ import annotations

import cv2
import numpy as np
from skimage.color import rgb2hed

from ahfd.image import bit_depth, to_gray_float, unit_float
from ahfd.parallel import pmap

__all__ = [
    "BY_MODALITY",
    "FROM_COLOUR",
    "REPRESENTATIONS",
    "SHARP",
    "colour",
    "content_mask",
    "flat_field",
    "grey_density",
    "luminance",
    "ridge_map",
    "stain_density",
]

#: Ridge-map scales (Gaussian sigma, px at matching resolution): thin and wide vessels.
RIDGE_SIGMAS = (1.5, 3.0)
#: Percentiles of the content's values that a density image is stretched between (0 and 255):
#: a few saturated pixels (dust, pigment) do not set the range.
STRETCH_PERCENTILES = (0.5, 99.5)
#: Least transmitted light of the optical density (1/255: the darkest non-black uint8 level).
_LEAST_LIGHT = 1.0 / 255.0


def luminance(image: np.ndarray, channel: int | None = None, name: str = "image") -> np.ndarray:
    """Grey levels used for matching.

    Parameters
    ----------
    image : ndarray
        Grey, BGR or BGRA; uint8, uint16, float32 or float64.
    channel : int, optional
        Take this channel instead of the luminance.

    Returns
    -------
    (H, W) uint8
    """
    if channel is not None and image.ndim == 3:
        image = image[:, :, channel]
    gray = to_gray_float(image, name)
    return np.round(gray * 255.0).astype(np.uint8)


def colour(image: np.ndarray) -> np.ndarray | None:
    """The image's colour as BGR float32 in [0, 1] (alpha dropped), None for a grey image.

    Integers are scaled by their bit depth, floats as :func:`ahfd.image.to_gray_float` takes them.

    Returns
    -------
    (H, W, 3) float32 or None
    """
    if image.ndim != 3 or image.shape[2] < 3:
        return None
    bgr = image[:, :, :3]
    if bgr.dtype.kind in "ui":
        return np.multiply(bgr, np.float32(1.0 / ((1 << bit_depth(bgr)) - 1)), dtype=np.float32)
    return np.asarray(unit_float(bgr), np.float32)


def _stretch(values: np.ndarray, mask: np.ndarray | None, least: float = 1e-6) -> np.ndarray:
    """``values`` stretched to 0-255 between :data:`STRETCH_PERCENTILES` of the content (a range
    below ``least`` is stretched as ``least``: it is not amplified into noise)."""
    inside = values[mask > 0] if mask is not None and np.any(mask) else values.ravel()
    lo, hi = np.percentile(inside, STRETCH_PERCENTILES)
    out = (values - lo) * np.float32(255.0 / max(float(hi - lo), least))
    return np.clip(out, 0, 255).astype(np.uint8)


def stain_density(bgr: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Hematoxylin density by colour deconvolution (:func:`skimage.color.rgb2hed`), stretched.

    Parameters
    ----------
    bgr : (H, W, 3) float32
        Colour in [0, 1] (:func:`colour`).
    mask : (H, W) uint8, optional
        The content, whose values set the stretch.

    Returns
    -------
    (H, W) uint8
        Bright where there is much hematoxylin (nuclei), whatever the other stain.
    """
    hed = rgb2hed(np.ascontiguousarray(bgr[:, :, ::-1]))
    return _stretch(hed[:, :, 0].astype(np.float32), mask)


def grey_density(gray: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Optical density of grey levels, stretched: :func:`stain_density` of a neutral image.

    Parameters
    ----------
    gray : (H, W) uint8
    mask : (H, W) uint8, optional

    Returns
    -------
    (H, W) uint8
    """
    light = np.maximum(gray.astype(np.float32) * np.float32(1 / 255), np.float32(_LEAST_LIGHT))
    return _stretch(-np.log(light), mask)


def flat_field(gray: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """The grey levels less their local mean inside ``mask``, stretched: the shading removed.

    A fundus camera darkens its field towards the edge and may flare at one side, the same
    way in every image it takes; at the identity this shading is aligned in any two of
    them. The local mean is a Gaussian one by normalised convolution (Knutsson & Westin
    1993), so the background outside ``mask`` does not darken the content's border.

    Parameters
    ----------
    gray : (H, W) uint8
    mask : (H, W) uint8
        Where the image has content (its values set the stretch).
    sigma : float
        Gaussian sigma of the local mean, px: larger than the structures to keep.

    Returns
    -------
    (H, W) uint8
        The difference, stretched between percentiles of the content (:data:`STRETCH_PERCENTILES`).
    """
    inside = (mask > 0).astype(np.float32)
    values = gray.astype(np.float32) * inside
    weight = cv2.GaussianBlur(inside, (0, 0), sigma)
    mean = cv2.GaussianBlur(values, (0, 0), sigma) / np.maximum(weight, np.float32(1e-3))
    # A range under one grey level is the rounding of uniform content, not structure.
    return _stretch(values - mean, mask, least=1.0)


def content_mask(gray: np.ndarray, margin: float = 0.02) -> np.ndarray:
    """Where the image has content, when it sits on a uniform background.

    A fundus photograph is a disc on black, a histology section tissue on white.
    The background is the median of the image's outer frame when that frame is
    uniform; content is what differs from it, holes filled, eroded by ``margin``
    of the longer side so that the background's border is not taken for structure.

    Parameters
    ----------
    gray : (H, W) uint8
    margin : float
        Erosion as a fraction of the longer side.

    Returns
    -------
    (H, W) uint8
        255 where there is content; everywhere when no uniform background is found.
    """
    h, w = gray.shape
    frame = np.concatenate([gray[:2].ravel(), gray[-2:].ravel(), gray[:, :2].ravel(), gray[:, -2:].ravel()])
    full = np.full((h, w), 255, np.uint8)
    background = float(np.median(frame))
    # A uniform frame: most of it within a few grey levels of its median.
    if np.mean(np.abs(frame.astype(np.float32) - background) < 12) < 0.8:
        return full
    smooth = cv2.GaussianBlur(gray, (0, 0), 2.0)
    content: np.ndarray = (np.abs(smooth.astype(np.int16) - int(background)) > 12).astype(np.uint8)
    k = max(3, int(0.01 * max(h, w)) | 1)
    content = cv2.morphologyEx(content, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    # Fill holes: background is what the frame reaches.
    flood = np.pad(1 - content, 1, constant_values=1)
    cv2.floodFill(flood, None, (0, 0), 2)
    content = (flood[1:-1, 1:-1] != 2).astype(np.uint8)
    if content.mean() > 0.97 or content.mean() < 0.05:
        return full
    r = max(1, int(margin * max(h, w)))
    content = cv2.erode(content, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return content * np.uint8(255)


def ridge_map(gray: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Polarity-free ridge strength: max over scales of s^2 max(|l1|, |l2|) of the Hessian.

    Parameters
    ----------
    gray : (H, W) uint8
    mask : (H, W) uint8, optional
        Response is zeroed outside it (the background's border is not a ridge).

    Returns
    -------
    (H, W) uint8
        Square root of the strength, stretched to 0-255.
    """
    g = gray.astype(np.float32) / 255.0
    out = np.zeros_like(g)
    for s in RIDGE_SIGMAS:
        b = cv2.GaussianBlur(g, (0, 0), s)
        xx = cv2.Sobel(b, cv2.CV_32F, 2, 0)
        yy = cv2.Sobel(b, cv2.CV_32F, 0, 2)
        xy = cv2.Sobel(b, cv2.CV_32F, 1, 1)
        half_trace = 0.5 * (xx + yy)
        root = np.sqrt(0.25 * (xx - yy) ** 2 + xy**2)
        np.maximum(out, (s * s) * np.maximum(np.abs(half_trace + root), np.abs(half_trace - root)), out=out)
    out = np.sqrt(out)
    if mask is not None:
        out[mask == 0] = 0
    return cv2.normalize(out, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _gray(
    fixed: np.ndarray, moving: np.ndarray, fm: np.ndarray, mm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    return fixed, moving


def _inverted(
    fixed: np.ndarray, moving: np.ndarray, fm: np.ndarray, mm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    return fixed, 255 - moving


def _ridge(
    fixed: np.ndarray, moving: np.ndarray, fm: np.ndarray, mm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    a, b = pmap(lambda image_mask: ridge_map(*image_mask), [(fixed, fm), (moving, mm)])
    return a, b


def _stain(
    fixed: np.ndarray, moving: np.ndarray, fm: np.ndarray, mm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    return grey_density(fixed, fm), grey_density(moving, mm)


#: Representations by name: (fixed grey, moving grey, fixed mask, moving mask) -> (fixed, moving).
REPRESENTATIONS = {"gray": _gray, "inverted": _inverted, "ridge": _ridge, "stain": _stain}
#: Representations made from colour: (BGR float32 in [0, 1], mask) -> (H, W) uint8, each image on
#: its own. They are tried only when both images have colour (their ``REPRESENTATIONS`` entry is
#: what they become on grey levels, for a caller that has those only).
FROM_COLOUR = {"stain": stain_density}
#: Which representations each modality tries, in stages: ``auto`` tries the first, then the
#: others when its evidence is weak, the colour ones (:data:`FROM_COLOUR`) last, when the others'
#: is weak too; the keys are the choices of ``RegisterConfig.modality``.
BY_MODALITY = {
    "auto": ("gray", "ridge", "inverted", "stain"),
    "same": ("gray",),
    "multi": ("ridge", "inverted", "gray", "stain"),
}
#: Representations that keep the image's sharpness (the ridge map is smoothed).
SHARP = ("gray", "inverted")
