"""What the matcher sees: grey levels, their inverse, a ridge map, and where the content is.

Multi-modal pairs (colour fundus against fluorescein angiography, two stains, two
sensors) do not share grey levels: vessels are dark in one image and bright in the
other. Three representations cover the cases measured in ``docs/register.md``:

- ``gray``: the image as it is (same modality);
- ``inverted``: the moving image's grey levels inverted (contrast inversion);
- ``ridge``: the largest absolute Hessian eigenvalue over two scales, which marks
  vessels, ducts and edges whatever their polarity.
"""

from __future__ import annotations

import cv2
import numpy as np

from ahfd.image import to_gray_float

__all__ = ["BY_MODALITY", "REPRESENTATIONS", "SHARP", "content_mask", "luminance", "ridge_map"]

#: Ridge-map scales (Gaussian sigma, px at matching resolution): thin and wide vessels.
RIDGE_SIGMAS = (1.5, 3.0)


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
    return ridge_map(fixed, fm), ridge_map(moving, mm)


#: Representations by name: (fixed grey, moving grey, fixed mask, moving mask) -> (fixed, moving).
REPRESENTATIONS = {"gray": _gray, "inverted": _inverted, "ridge": _ridge}
#: Which representations each modality tries (``auto``: the first, then the others when its
#: evidence is weak); the keys are the choices of ``RegisterConfig.modality``.
BY_MODALITY = {
    "auto": ("gray", "ridge", "inverted"),
    "same": ("gray",),
    "multi": ("ridge", "inverted", "gray"),
}
#: Representations that keep the image's sharpness (the ridge map is smoothed).
SHARP = ("gray", "inverted")
