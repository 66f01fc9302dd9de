"""Reading image files as OpenCV shows them, with clear errors naming the file."""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from ahfd.errors import InvalidImageError

__all__ = ["exif_orientation", "read_image"]


#: EXIF orientation (1..8) -> the transform OpenCV applies in ``cv::ApplyExifOrientation``.
_ORIENT: dict[int, Callable[[np.ndarray], np.ndarray]] = {
    1: lambda a: a,
    2: lambda a: a[:, ::-1],
    3: lambda a: a[::-1, ::-1],
    4: lambda a: a[::-1],
    5: lambda a: a.swapaxes(0, 1),
    6: lambda a: a.swapaxes(0, 1)[:, ::-1],
    7: lambda a: a.swapaxes(0, 1)[::-1, ::-1],
    8: lambda a: a.swapaxes(0, 1)[::-1],
}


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
            return value if value in _ORIENT else 1
    return 1


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file with all its channels and depth, upright as OpenCV shows it.

    Decodes with ``cv2.IMREAD_UNCHANGED`` (8/16-bit or float, grey/BGR/BGRA kept) and
    then applies the EXIF orientation exactly as ``cv2.imread`` does for its other modes.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ndarray
        ``(H, W)``, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA, C-contiguous.

    Raises
    ------
    InvalidImageError
        Naming the file, for a missing, empty, unreadable or undecodable file.
    """
    path = Path(path)
    if not path.exists():
        raise InvalidImageError(f"{path}: no such file; check the path")
    if path.is_dir():
        raise InvalidImageError(f"{path}: is a folder; give an image file")
    try:
        buf = np.fromfile(path, np.uint8)
    except OSError as exc:
        raise InvalidImageError(f"{path}: cannot be read ({exc.strerror}); check its permissions") from None
    if buf.size == 0:
        raise InvalidImageError(f"{path}: the file is empty (0 bytes); re-export or re-download it")
    image, kinds, blobs = cv2.imdecodeWithMetadata(buf, cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise InvalidImageError(
            f"{path}: not an image OpenCV can decode (corrupt or unsupported); convert it to PNG or JPEG"
        )
    exif = [
        bytes(b) for k, b in zip(np.ravel(kinds).tolist(), blobs, strict=True) if k == cv2.IMAGE_METADATA_EXIF
    ]
    orientation = exif_orientation(exif[0]) if exif else 1
    return np.ascontiguousarray(_ORIENT[orientation](image))
