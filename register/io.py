"""Files of the registration: point lists, and the outputs written atomically."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import cv2
import numpy as np

from ahfd.observe import gray_u8
from infra.output import FLOAT_SUFFIXES, SIXTEEN_BIT_SUFFIXES, stamp, write_image, write_json

from .errors import RegisterError
from .types import Registration
from .warp import LocalWarp, grid_step, remap_maps

#: Side of the tiles of the warped image remapped at once through a local model.
REMAP_TILE = 2048

__all__ = ["check_suffix", "checkerboard", "overlay", "read_points", "warp_moving", "write_registration"]


def checkerboard(fixed: np.ndarray, warped: np.ndarray, tiles: int = 8) -> np.ndarray:
    """Grey tiles of ``fixed`` and ``warped`` alternating, ``tiles`` along the longer side.

    Parameters
    ----------
    fixed, warped : ndarray
        Same height and width, any supported dtype and layout.
    tiles : int

    Returns
    -------
    (H, W) uint8
    """
    a, b = gray_u8(fixed), gray_u8(warped)
    if a.shape != b.shape:
        raise ValueError(f"checkerboard: fixed is {a.shape}, warped {b.shape}; give images of one size")
    side = max(1, math.ceil(max(a.shape) / max(1, tiles)))
    rows = (np.arange(a.shape[0]) // side)[:, None]
    cols = (np.arange(a.shape[1]) // side)[None, :]
    return np.where((rows + cols) % 2 == 0, a, b)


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
        fields = list(reader.fieldnames or [])
        cols = [c.strip().lower() for c in fields]
        if "x" not in cols or "y" not in cols:
            raise RegisterError(
                f"{path}: columns {cols or 'none'}; the first line must name the columns x and y"
            )
        xk, yk = (fields[cols.index(c)] for c in ("x", "y"))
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
    if not rows:
        raise RegisterError(f"{path}: no points; give at least one x,y row (or leave the points out)")
    return np.asarray(rows, np.float64).reshape(-1, 2)


def warp_moving(moving: np.ndarray, registration: Registration) -> np.ndarray:
    """The moving image in the fixed frame, with its own dtype and channels.

    Parameters
    ----------
    moving : (H, W) or (H, W, C) ndarray
        uint8, uint16, float32 or float64; C = 1-4 through a 3x3 model (OpenCV's limit),
        any through the local model.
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
    warp = registration.local_warp
    if warp is None:
        out = cv2.warpPerspective(src, registration.matrix, (w, h), flags=cv2.INTER_LINEAR, borderValue=0)
    else:
        out = _remap_local(src, warp, (h, w))
    if moving.ndim == 3 and out.ndim == 2:
        out = out[:, :, None]
    return out.astype(dtype, copy=False)


def _remap_local(src: np.ndarray, warp: LocalWarp, size: tuple[int, int]) -> np.ndarray:
    """``src`` warped through the spline's inverse: a grid of it, remapped tile by tile.

    Tiles bound the maps' memory, and each tile reads only the part of ``src`` its maps reach
    (``cv2.remap`` takes images under 32767 px a side).
    """
    h, w = size
    step = grid_step((h, w))
    grid = warp.inverse_grid((h, w), step)
    out = np.zeros((h, w, *src.shape[2:]), src.dtype)
    for y0 in range(0, h, REMAP_TILE):
        for x0 in range(0, w, REMAP_TILE):
            rows, cols = (y0, min(h, y0 + REMAP_TILE)), (x0, min(w, x0 + REMAP_TILE))
            map_x, map_y = remap_maps(grid, step, rows, cols)
            inside = (map_x > -1) & (map_x < src.shape[1]) & (map_y > -1) & (map_y < src.shape[0])
            if not inside.any():
                continue
            left = max(0, int(np.floor(map_x[inside].min())) - 1)
            top = max(0, int(np.floor(map_y[inside].min())) - 1)
            right = min(src.shape[1], int(np.ceil(map_x[inside].max())) + 2)
            bottom = min(src.shape[0], int(np.ceil(map_y[inside].max())) + 2)
            part = np.ascontiguousarray(src[top:bottom, left:right])
            tile = cv2.remap(
                part,
                map_x - left,
                map_y - top,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
            out[rows[0] : rows[1], cols[0] : cols[1]] = tile.reshape(
                out[rows[0] : rows[1], cols[0] : cols[1]].shape
            )
    return out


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
    """Write the requested outputs atomically, the report last.

    The report is what marks a batch pair as finished, so it is written only once the
    images are in place. A ``failed`` registration writes no warped image or preview and
    removes any left from an earlier run at those paths (the caller has checked that they
    may be replaced), so that no image stands beside a failed report.

    The warped image keeps the moving image's dtype and channels: use
    :func:`check_suffix` first (PNG/TIFF hold 16 bits; float images need TIFF).
    """
    if registration.status == "failed":
        for path in (warped, preview):
            if path is not None and path.is_file():
                path.unlink()
    elif warped is not None or preview is not None:
        image = warp_moving(moving, registration)
        if warped is not None:
            write_image(warped, image)
        if preview is not None:
            write_image(preview, checkerboard(fixed, image))
    if transform is not None:
        write_json(transform, stamp(registration.transform_dict()))
    if report is not None:
        write_json(report, stamp({**registration.report_dict(), **(extra or {})}))


def check_suffix(path: Path, image: np.ndarray, what: str = "the warped image") -> None:
    """Refuse an output suffix that cannot hold ``image`` without loss (no silent 16-to-8-bit).

    Raises
    ------
    RegisterError
        Naming the path, the image's dtype and channels, and suffixes that work.
    """
    suffix = path.suffix.lower()
    channels = 1 if image.ndim == 2 else image.shape[2]
    if image.dtype.kind == "f" and suffix not in FLOAT_SUFFIXES:
        raise RegisterError(
            f"{path}: {what} is {image.dtype} and {suffix or 'this suffix'} cannot hold it; use .tif"
        )
    if image.dtype == np.uint16 and suffix not in SIXTEEN_BIT_SUFFIXES:
        raise RegisterError(
            f"{path}: {what} is 16-bit and {suffix or 'this suffix'} holds 8 bits; use .png or .tif"
        )
    if channels == 4 and suffix in (".jpg", ".jpeg", ".jp2", ".pgm", ".ppm", ".pnm"):
        raise RegisterError(f"{path}: {what} has an alpha channel that {suffix} drops; use .png or .tif")
