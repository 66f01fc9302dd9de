"""Stage 5, exposure: gains fitted on the low-resolution warps, applied at compositing.

:data:`COMPENSATORS` is the table of ``cv2.detail.ExposureCompensator`` choices. The
compensator is fitted at the seam scale; its gains (one per image, per channel, or per
32 px block) are then applied by hand to the full-resolution warps (:func:`apply_gains`),
which is ``BlocksCompensator.apply``'s result at any depth without a full-size float map.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from .warp import Warped

__all__ = ["COMPENSATORS", "GAIN_STRIP", "Compensator", "apply_gains", "fit_gains", "gain_maps"]


def _no_compensator() -> cv2.detail.ExposureCompensator:
    # cv2.detail.NoExposureCompensator() crashes in feed() (its Python binding, OpenCV 5.1): the
    # factory's object does not.
    return cv2.detail.ExposureCompensator.createDefault(cv2.detail.ExposureCompensator_NO)


@dataclass(frozen=True)
class Compensator:
    """An exposure compensator.

    Attributes
    ----------
    make : callable
        ``make() -> cv2.detail.ExposureCompensator``, ready to be fed.
    per_channel : bool
        Whether its gains are per colour channel (B, G, R).
    description : str
        What it does, for the docs.
    """

    make: Callable[[], cv2.detail.ExposureCompensator]
    per_channel: bool
    description: str


#: Exposure compensators by the name ``--exposure`` takes.
COMPENSATORS: dict[str, Compensator] = {
    "gain_blocks": Compensator(
        cv2.detail.BlocksGainCompensator, False, "one gain per 32 px block, smoothed (the default)"
    ),
    "gain": Compensator(cv2.detail.GainCompensator, False, "one gain per image"),
    "channel_blocks": Compensator(
        cv2.detail.BlocksChannelsCompensator, True, "one gain per colour channel and 32 px block"
    ),
    "channels": Compensator(cv2.detail.ChannelsCompensator, True, "one gain per colour channel and image"),
    "none": Compensator(_no_compensator, False, "no compensation"),
}
#: Rows of an image whose gains are stretched and applied at once (bounded temporaries).
GAIN_STRIP = 256


def gain_maps(compensator: cv2.detail.ExposureCompensator, per_channel: bool = False) -> list[np.ndarray]:
    """The gains of each image: a (by, bx) float32 map of block gains, or (1, 1); with
    ``per_channel``, (by, bx, 3) or (1, 1, 3). Empty for a compensator without gains."""
    maps = []
    for g in compensator.getMatGains():
        gain = np.asarray(g, np.float32)
        if per_channel:  # per image: a (4, 1) Scalar; per block: a 3-channel map
            maps.append(gain if gain.ndim == 3 else gain.ravel()[:3].reshape(1, 1, 3))
        else:
            maps.append(gain.reshape(np.shape(g)[:2]))
    return maps


def fit_gains(low: Warped, kind: str) -> list[np.ndarray]:
    """Exposure gains of each image (see :func:`gain_maps`) fitted on the low-resolution
    warps with the compensator ``COMPENSATORS[kind]``; gains of 1 when it has none."""
    entry = COMPENSATORS[kind]
    compensator = entry.make()
    # The binding takes arrays as images too (the stubs list UMat only).
    compensator.feed(low.corners, low.images, [cv2.UMat(m) for m in low.masks])  # type: ignore[arg-type]
    return gain_maps(compensator, entry.per_channel) or [np.ones((1, 1), np.float32)] * len(low.images)


def _stretch(
    gains: np.ndarray, width: int, top: int, rows: int, height: int, left: int = 0, cols: int | None = None
) -> np.ndarray:
    """Rows ``top:top + rows`` (and columns ``left:left + cols``, all by default) of ``gains``
    stretched bilinearly over an image of ``width`` by ``height`` px, with the geometry of
    ``cv2.resize``."""
    sy, sx = gains.shape[0] / height, gains.shape[1] / width
    stretch = np.array([[sx, 0, (left + 0.5) * sx - 0.5], [0, sy, (top + 0.5) * sy - 0.5]], np.float64)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    size = (width if cols is None else cols, rows)
    gain = cv2.warpAffine(gains, stretch, size, flags=flags, borderMode=cv2.BORDER_REPLICATE)
    return gain if gain.ndim == 3 else cv2.merge([gain, gain, gain])


def apply_gains(
    image: np.ndarray,
    gains: np.ndarray,
    offset: tuple[int, int] = (0, 0),
    size: tuple[int, int] | None = None,
) -> np.ndarray:
    """``image`` (warped, BGR) times its gain map, ready for the blender.

    ``image`` may be a window of the warped image: its top-left ``offset`` (x, y) in a warped
    image of ``size`` (width, height), over which the gains are stretched (default: all of it).

    The gain map, (by, bx) or (by, bx, 3) float32, is stretched bilinearly over the image
    with the geometry of ``cv2.resize`` (as ``cv2.detail.BlocksCompensator.apply`` does; the
    same 8-bit result but for one level on about 1e-7 of the pixels, as fast), in strips of
    :data:`GAIN_STRIP` rows so that no full-size float map is made, and at any depth.

    Returns
    -------
    ndarray
        uint8 for 8-bit images; for 16-bit images int16 holding half the value (0..32767,
        the blender's 16-bit signed range, so 15 of the 16 bits are kept).
    """
    h, w = image.shape[:2]
    full_w, full_h = (w, h) if size is None else size
    left, first = offset
    cols = None if (full_w, full_h) == (w, h) else w
    eight = image.dtype == np.uint8
    out = np.empty(image.shape, np.uint8 if eight else np.int16)
    for top in range(0, h, GAIN_STRIP):
        rows = min(GAIN_STRIP, h - top)
        cv2.multiply(
            image[top : top + rows],
            _stretch(gains, full_w, first + top, rows, full_h, left, cols),
            dst=out[top : top + rows],
            scale=1.0 if eight else 0.5,
            dtype=cv2.CV_8U if eight else cv2.CV_16S,
        )
    return out
