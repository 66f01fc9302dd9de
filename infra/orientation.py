"""The orientation tag (0x0112) of EXIF and TIFF: the eight flips and turns, as OpenCV applies them."""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np

__all__ = ["ORIENTATIONS", "exif_orientation", "orientation_matrix"]

#: Orientation (1..8) -> the transform OpenCV applies in ``cv::ApplyExifOrientation``.
ORIENTATIONS: dict[int, Callable[[np.ndarray], np.ndarray]] = {
    1: lambda a: a,
    2: lambda a: a[:, ::-1],
    3: lambda a: a[::-1, ::-1],
    4: lambda a: a[::-1],
    5: lambda a: a.swapaxes(0, 1),
    6: lambda a: a.swapaxes(0, 1)[:, ::-1],
    7: lambda a: a.swapaxes(0, 1)[::-1, ::-1],
    8: lambda a: a.swapaxes(0, 1)[::-1],
}


def orientation_matrix(orientation: int, height: int, width: int) -> np.ndarray:
    """Where a pixel of the upright image lies in the stored one.

    Parameters
    ----------
    orientation : int
        1..8.
    height, width : int
        Of the stored (not yet turned) image.

    Returns
    -------
    ndarray
        ``(3, 3)`` float64 ``out_to_this``: upright pixel ``(x, y, 1)`` -> stored pixel, the
        argument :meth:`infra.meta.ImageMeta.resampled` takes.
    """
    w, h = width - 1, height - 1
    rows = {
        1: ((1, 0, 0), (0, 1, 0)),
        2: ((-1, 0, w), (0, 1, 0)),
        3: ((-1, 0, w), (0, -1, h)),
        4: ((1, 0, 0), (0, -1, h)),
        5: ((0, 1, 0), (1, 0, 0)),
        6: ((0, 1, 0), (-1, 0, h)),
        7: ((0, -1, w), (-1, 0, h)),
        8: ((0, -1, w), (1, 0, 0)),
    }[orientation]
    return np.array([*rows, (0, 0, 1)], np.float64)


def exif_orientation(exif: bytes) -> int:
    """The orientation tag (0x0112) of a TIFF-structured EXIF block, 1 when absent or invalid.

    Parameters
    ----------
    exif : bytes
        EXIF as ``cv2.imdecodeWithMetadata`` returns it (starting ``II*`` or ``MM*``).

    Returns
    -------
    int
        1..8.
    """
    order = {b"II": "<", b"MM": ">"}.get(exif[:2])
    if order is None or len(exif) < 8:
        return 1
    (ifd,) = struct.unpack_from(order + "I", exif, 4)
    if ifd + 2 > len(exif):
        return 1
    (entries,) = struct.unpack_from(order + "H", exif, ifd)
    for k in range(entries):
        at = ifd + 2 + 12 * k
        if at + 12 > len(exif):
            break
        tag, kind = struct.unpack_from(order + "HH", exif, at)
        if tag == 0x0112 and kind == 3:  # SHORT
            (value,) = struct.unpack_from(order + "H", exif, at + 8)
            return value if value in ORIENTATIONS else 1
    return 1
