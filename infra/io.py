"""Reading image files as OpenCV shows them, with clear errors naming the file.

TIFFs go through tifffile (:mod:`infra.tiff`), so that libtiff's warnings about tags it does not
know (GeoTIFF's) never reach the terminal, with what OpenCV gives for them otherwise; the other
formats through OpenCV. :func:`infra.raster.read_raster` adds the metadata.
"""

from __future__ import annotations

import contextlib
import stat
import threading
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from ahfd.errors import InvalidImageError

from .orientation import ORIENTATIONS, exif_orientation

__all__ = [
    "check_file",
    "decode_opencv",
    "exif_orientation",
    "is_tiff",
    "opencv_quiet",
    "read_head",
    "read_image",
]

_TIFF_MAGIC = (b"II*\0", b"MM\0*", b"II+\0", b"MM\0+")


def is_tiff(head: bytes) -> bool:
    """Whether the first bytes of a file are a TIFF or BigTIFF header."""
    return head[:4] in _TIFF_MAGIC


_QUIET = threading.Lock()
_quiet_depth = 0
_quiet_before = 0


@contextlib.contextmanager
def opencv_quiet() -> Iterator[None]:
    """OpenCV's own log (its ``[ WARN:...]`` lines on stderr) silenced, then restored.

    The level is the process's: images decoded on several threads at once share one silence,
    and the level of before the first is restored when the last ends.
    """
    global _quiet_depth, _quiet_before
    with _QUIET:
        if _quiet_depth == 0:
            _quiet_before = cv2.utils.logging.getLogLevel()
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        _quiet_depth += 1
    try:
        yield
    finally:
        with _QUIET:
            _quiet_depth -= 1
            if _quiet_depth == 0:
                cv2.utils.logging.setLogLevel(_quiet_before)


def check_file(path: Path) -> None:
    """Raise :class:`InvalidImageError` naming ``path`` unless it is an existing, non-empty file."""
    try:
        found = path.stat()  # not Path.exists(): it raises on a name too long for the file system
    except FileNotFoundError:
        raise InvalidImageError(f"{path}: no such file; check the path") from None
    except OSError as exc:
        raise InvalidImageError(f"{path}: cannot be read ({exc.strerror}); check the path") from None
    if stat.S_ISDIR(found.st_mode):
        raise InvalidImageError(f"{path}: is a folder; give an image file")
    size = found.st_size
    if size == 0:
        raise InvalidImageError(f"{path}: the file is empty (0 bytes); re-export or re-download it")


def read_head(path: Path, size: int = 16) -> bytes:
    """The first ``size`` bytes of an existing file (its magic number), naming it on failure."""
    try:
        with open(path, "rb") as f:
            return f.read(size)
    except OSError as exc:
        raise InvalidImageError(f"{path}: cannot be read ({exc.strerror}); check its permissions") from None


def decode_opencv(path: Path) -> np.ndarray:
    """Decode a (non-TIFF) image file with OpenCV, unchanged, EXIF orientation applied."""
    try:
        buf = np.fromfile(path, np.uint8)
    except OSError as exc:
        raise InvalidImageError(f"{path}: cannot be read ({exc.strerror}); check its permissions") from None
    with opencv_quiet():  # a truncated file is said once, by the error below, not by OpenCV's log too
        image, kinds, blobs = cv2.imdecodeWithMetadata(buf, cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise InvalidImageError(
            f"{path}: not an image OpenCV can decode (corrupt or unsupported); convert it to PNG or JPEG"
        )
    exif = [
        bytes(b) for k, b in zip(np.ravel(kinds).tolist(), blobs, strict=True) if k == cv2.IMAGE_METADATA_EXIF
    ]
    orientation = exif_orientation(exif[0]) if exif else 1
    return np.ascontiguousarray(ORIENTATIONS[orientation](image))


def read_image(path: str | Path, *, level: int = 0) -> np.ndarray:
    """Read an image file with all its channels and depth, upright as OpenCV shows it.

    Decodes like ``cv2.IMREAD_UNCHANGED`` (8/16-bit or float, grey/BGR/BGRA kept) and then
    applies the EXIF (or TIFF) orientation exactly as ``cv2.imread`` does for its other modes.
    TIFFs are read by tifffile with OpenCV's conventions (BGR order, palettes applied, 1-bit as
    0/255); a TIFF with other channel counts than 1, 3 or 4 gives them all, in file order.

    Parameters
    ----------
    path : str or Path
    level : int
        Pyramid level of a tiled TIFF (0 = full resolution); other files have only level 0.

    Returns
    -------
    ndarray
        ``(H, W)``, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA, C-contiguous.

    Raises
    ------
    InvalidImageError
        Naming the file, for a missing, empty, unreadable or undecodable file, or a level it has not.
    MissingExtraError
        A TIFF compression that needs ``pip install 'ahfd[tiff]'``.
    """
    path = Path(path)
    check_file(path)
    if is_tiff(read_head(path)):
        from .tiff import read_tiff  # tifffile is loaded only for TIFFs

        image = read_tiff(path, level=level)
        return np.ascontiguousarray(ORIENTATIONS[image.orientation](image.pixels))
    if level:
        raise InvalidImageError(
            f"{path}: level {level} asked for, the file has one (0); only TIFFs have pyramids"
        )
    return decode_opencv(path)
