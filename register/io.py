"""Files of the registration: the outputs written atomically (point lists: :mod:`register.points`)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from ahfd.observe import gray_u8
from infra.meta import ImageMeta
from infra.output import FLOAT_SUFFIXES, SIXTEEN_BIT_SUFFIXES, stamp, write_image, write_json
from infra.raster import write_raster

from .errors import RegisterError
from .points import read_points
from .shift import centre_shift
from .transform import Transform
from .types import Registration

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


def warp_moving(moving: np.ndarray, registration: Registration) -> np.ndarray:
    """The moving image in the fixed frame, with its own dtype and channels.

    Parameters
    ----------
    moving : (H, W) or (H, W, C) ndarray
        uint8, uint16, int16, float32 or float64, any number of channels
        (:meth:`register.transform.Transform.warp`).
    registration : Registration

    Returns
    -------
    ndarray
        ``registration.fixed_size`` by the moving image's channels, same dtype; zero where
        the moving image does not reach.
    """
    return registration.transform.warp(moving)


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
    metas: tuple[ImageMeta, ImageMeta] | None = None,
) -> None:
    """Write the requested outputs atomically, the report last.

    The report is what marks a batch pair as finished, so it is written only once the
    images are in place. A ``failed`` registration writes no warped image or preview and
    removes any left from an earlier run at those paths (the caller has checked that they
    may be replaced), so that no image stands beside a failed report.

    The warped image keeps the moving image's dtype and channels: use
    :func:`check_suffix` first (PNG/TIFF hold 16 bits; float images need TIFF). It lies on
    the fixed image's grid, so it takes the fixed image's metadata (``metas``: the fixed and
    the moving image's), as far as its format holds them (:func:`infra.raster.lost_metadata`).
    """
    fixed_meta = metas[0] if metas is not None else ImageMeta()
    if registration.status == "failed":
        for path in (warped, preview):
            if path is not None and path.is_file():
                path.unlink()
    elif warped is not None or preview is not None:
        image = warp_moving(moving, registration)
        if warped is not None:
            write_raster(warped, image, fixed_meta)
        if preview is not None:
            write_image(preview, checkerboard(fixed, image))
    if transform is not None:
        transform_of(registration, metas).save(transform)
    if report is not None:
        write_json(report, report_payload(registration, metas, extra))


def transform_of(registration: Registration, metas: tuple[ImageMeta, ImageMeta] | None) -> Transform:
    """The registration's transform with the grids of the images it was found on (``metas``:
    the fixed and the moving image's metadata)."""
    t = registration.transform
    return t if metas is None else dataclasses.replace(t, fixed_meta=metas[0], moving_meta=metas[1])


def report_payload(
    registration: Registration, metas: tuple[ImageMeta, ImageMeta] | None, extra: dict | None = None
) -> dict[str, Any]:
    """The ``report.json`` document: the registration's report, the shift it finds (in the images'
    units when they have them; None when it failed), and ``extra``; stamped."""
    metas = metas or (ImageMeta(), ImageMeta())
    shift = None
    if registration.status != "failed":
        shift = centre_shift(registration.transform, *metas).to_dict()
    return stamp({**registration.report_dict(), "shift": shift, **(extra or {})})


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
