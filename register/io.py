"""Files of the registration: point lists, and the outputs written atomically."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np

from ahfd.observe import gray_u8
from ahfd.output import write_image, write_json

from .errors import RegisterError
from .types import Registration

__all__ = ["checkerboard", "overlay", "read_points", "warp_moving", "write_registration"]


def read_points(path: str | Path) -> np.ndarray:
    """Points from a CSV file with an ``x,y`` header (more columns are ignored).

    Returns
    -------
    (N, 2) float64

    Raises
    ------
    RegisterError
        When the file is missing, has no ``x`` and ``y`` columns, or holds values that are not finite numbers.
    """
    path = Path(path)
    if not path.is_file():
        raise RegisterError(f"{path}: points file not found; give a CSV file with an x,y header")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        cols = [c.strip().lower() for c in (reader.fieldnames or [])]
        if "x" not in cols or "y" not in cols:
            raise RegisterError(
                f"{path}: columns {cols or 'none'}; the first line must name the columns x and y"
            )
        xk, yk = (reader.fieldnames[cols.index(c)] for c in ("x", "y"))
        rows = []
        for i, row in enumerate(reader, start=2):
            try:
                x, y = float(row[xk]), float(row[yk])
            except (TypeError, ValueError):
                raise RegisterError(
                    f"{path}, line {i}: x={row[xk]!r}, y={row[yk]!r} are not numbers"
                ) from None
            if not (np.isfinite(x) and np.isfinite(y)):
                raise RegisterError(f"{path}, line {i}: non-finite value; remove or fix that row")
            rows.append((x, y))
    return np.asarray(rows, np.float64).reshape(-1, 2)


def warp_moving(moving: np.ndarray, registration: Registration) -> np.ndarray:
    """The moving image in the fixed frame, with its own dtype and channels.

    Parameters
    ----------
    moving : (H, W) or (H, W, C) ndarray
        uint8, uint16, float32 or float64, C = 1-4 (OpenCV's limit).
    registration : Registration

    Returns
    -------
    ndarray
        ``registration.fixed_size`` by the moving image's channels, same dtype; zero where
        the moving image does not reach.
    """
    h, w = registration.fixed_size
    dtype = moving.dtype
    src = moving.astype(np.float32) if dtype == np.float64 else moving
    out = cv2.warpPerspective(src, registration.matrix, (w, h), flags=cv2.INTER_LINEAR, borderValue=0)
    if moving.ndim == 3 and out.ndim == 2:
        out = out[:, :, None]
    return out.astype(dtype, copy=False)


def checkerboard(fixed: np.ndarray, warped: np.ndarray, tiles: int = 8) -> np.ndarray:
    """Alternating tiles of the fixed and the warped moving image (grey, uint8), for looking.

    Misalignment shows as broken edges at the tile borders.
    """
    a, b = gray_u8(fixed), gray_u8(warped)
    h, w = a.shape
    side = max(8, max(h, w) // tiles)
    yy, xx = np.mgrid[0:h, 0:w]
    board = ((yy // side + xx // side) % 2).astype(bool)
    return np.where(board, b, a)


def overlay(fixed: np.ndarray, warped: np.ndarray) -> np.ndarray:
    """Fixed in magenta, warped moving in green (BGR uint8): aligned structure turns grey-white."""
    a, b = gray_u8(fixed), gray_u8(warped)
    return np.dstack([a, b, a])


def write_registration(
    registration: Registration,
    moving: np.ndarray,
    fixed: np.ndarray,
    *,
    warped: Path | None = None,
    transform: Path | None = None,
    report: Path | None = None,
    preview: Path | None = None,
    extra: dict | None = None,
) -> None:
    """Write the requested outputs atomically; a ``failed`` registration writes no warped image or preview.

    The warped image keeps the moving image's dtype and channels (PNG/TIFF hold 16 bits;
    float images need ``.tif`` or ``.exr``).
    """
    if transform is not None:
        write_json(transform, registration.transform_dict())
    if report is not None:
        write_json(report, {**registration.report_dict(), **(extra or {})})
    if registration.status == "failed":
        return
    image = warp_moving(moving, registration) if (warped is not None or preview is not None) else None
    if warped is not None:
        write_image(warped, image)
    if preview is not None:
        write_image(preview, checkerboard(fixed, image))
