"""TIFF, BigTIFF and OME-TIFF through tifffile: series, pyramid levels, pixel size, in and out.

Reading gives the pixels in OpenCV's conventions (what ``cv2.imread(..., IMREAD_UNCHANGED)``
gives for the TIFFs it reads: BGR(A) for RGB, palettes applied, min-is-white inverted) with
the file's physical pixel size, without a word on stderr (libtiff's warnings about GeoTIFF tags
are what OpenCV prints). The georeference is left to :mod:`infra.geotiff`; :mod:`infra.raster`
puts the two together.
"""

from __future__ import annotations

import io
import logging
import math
import struct
import xml.etree.ElementTree as ET
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import tifffile

from ahfd.errors import AHFDError, InvalidImageError

from .errors import MissingExtraError, OutputError
from .meta import LENGTH_UNITS, ImageMeta, length_unit, scale_matrix

__all__ = [
    "BIGTIFF_ABOVE",
    "DEFLATE_LEVEL",
    "GEO_TAGS",
    "TILE",
    "TILE_ABOVE",
    "TiffImage",
    "encode_tiff",
    "read_tiff",
    "tiff_level0_meta",
    "to_opencv",
]

#: GeoTIFF tags: ModelPixelScale, ModelTiepoint, ModelTransformation, GeoKeyDirectory.
GEO_TAGS = (33550, 33922, 34264, 34735)
# imagecodecs raises RuntimeError subclasses (DeflateError, ...) on corrupt data.
_ERRORS = (
    tifffile.TiffFileError,
    ValueError,
    RuntimeError,
    OSError,
    KeyError,
    IndexError,
    struct.error,
    zlib.error,
)
_RGB = (tifffile.PHOTOMETRIC.RGB, tifffile.PHOTOMETRIC.YCBCR)
#: TIFF ResolutionUnit -> unit; 1 (none) gives no physical size.
_RESOLUTION_UNITS = {2: "in", 3: "cm"}
#: Sides and sizes above which a TIFF is written tiled, and as BigTIFF.
TILE_ABOVE = 4096
BIGTIFF_ABOVE = 2**31
TILE = (512, 512)
#: Deflate level 1 with the horizontal predictor: on a 12 Mpx photograph 0.25 s and 8.3 MB,
#: against 0.82 s and 7.6 MB at level 6 (OpenCV's LZW: 0.34 s, 8.7 MB).
DEFLATE_LEVEL = 1

# tifffile logs what it cannot parse; without a handler Python's last resort prints it to stderr.
logging.getLogger("tifffile").addHandler(logging.NullHandler())


@dataclass(frozen=True, eq=False)
class TiffImage:
    """One image of a TIFF as stored, before its orientation tag is applied.

    Attributes
    ----------
    pixels : ndarray
        ``(H, W)`` or ``(H, W, C)`` in OpenCV's conventions, as stored (not turned upright).
    meta : ImageMeta
        Pixel size at the level read, format, level, levels, series, unread.
    orientation : int
        The Orientation tag (1..8), which the caller applies (:mod:`infra.orientation`).
    geokeys : bool
        The page has GeoTIFF tags, which only rasterio interprets.
    to_level0 : ndarray
        ``(3, 3)``: a pixel of this level -> level 0 (to carry level 0's georeference).
    """

    pixels: np.ndarray
    meta: ImageMeta
    orientation: int = 1
    geokeys: bool = False
    to_level0: np.ndarray = field(default_factory=lambda: np.eye(3))


def read_tiff(path: Path, *, level: int = 0, series: int = 0) -> TiffImage:
    """Read one series and pyramid level of a TIFF, BigTIFF or OME-TIFF.

    Parameters
    ----------
    path : Path
    level : int
        Pyramid level, 0 = full resolution.
    series : int
        Image of a multi-image file (OME images, or pages of different shapes).

    Raises
    ------
    InvalidImageError
        Naming the file: corrupt, or ``level``/``series`` outside what it has (which are listed).
    MissingExtraError
        The compression needs imagecodecs (``pip install 'ahfd[tiff]'``) and OpenCV cannot stand in.
    """
    try:
        with tifffile.TiffFile(path) as tf:
            return _read(tf, path, level, series)
    except AHFDError:
        raise
    except _ERRORS as exc:
        raise InvalidImageError(f"{path}: not a TIFF that can be read ({exc}); re-export it") from None


def _read(tf: tifffile.TiffFile, path: Path, level: int, series: int) -> TiffImage:
    chosen = _choose(tf, path, level, series)
    page = chosen.keyframe
    notes: list[str] = []
    try:
        raw = chosen.asarray()
    except ValueError as exc:
        if "imagecodecs" not in str(exc):
            raise
        pixels = _opencv_instead(path, tf, level, series, chosen.shape, exc)
    else:
        pixels = _opencv_layout(raw, chosen.axes, page, notes)
    base = tf.series[series]
    to_level0 = scale_matrix(
        chosen.shape[_axis(chosen, "X")] / base.shape[_axis(base, "X")],
        chosen.shape[_axis(chosen, "Y")] / base.shape[_axis(base, "Y")],
    )
    size, unit = _pixel_size(tf, base.keyframe, series)
    geokeys = _geokeys(base.keyframe)  # level 0's page holds them, not the overviews
    meta = ImageMeta(
        pixel_size=size,
        unit=unit,
        format="ome-tiff" if tf.is_ome else "geotiff" if geokeys else "tiff",
        level=level,
        levels=len(base.levels),
        series=series,
        unread=tuple(notes),
    ).resampled(to_level0)
    orientation = int(page.tags.valueof(274, 1) or 1)
    return TiffImage(pixels, meta, orientation if 1 <= orientation <= 8 else 1, geokeys, to_level0)


def tiff_level0_meta(tf: tifffile.TiffFile, path: Path, series: int = 0) -> tuple[ImageMeta, bool, int]:
    """Level 0's metadata of a series without decoding pixels: ``(meta, geokeys, orientation)``.

    ``meta`` is what :func:`read_tiff` gives at level 0 (no ``unread`` planes note); ``geokeys``
    whether the GeoTIFF tags are there (for :mod:`infra.geotiff`); ``orientation`` the tag (1..8).

    Raises
    ------
    InvalidImageError
        Naming the file: no image, or a series it has not.
    """
    _choose(tf, path, 0, series)
    base = tf.series[series]
    size, unit = _pixel_size(tf, base.keyframe, series)
    geokeys = _geokeys(base.keyframe)
    meta = ImageMeta(
        pixel_size=size,
        unit=unit,
        format="ome-tiff" if tf.is_ome else "geotiff" if geokeys else "tiff",
        levels=len(base.levels),
        series=series,
    )
    orientation = int(base.keyframe.tags.valueof(274, 1) or 1)
    return meta, geokeys, orientation if 1 <= orientation <= 8 else 1


def _axis(series: Any, name: str) -> int:
    return str(series.axes).index(name)


def _geokeys(page: Any) -> bool:
    return any(tag in page.tags for tag in GEO_TAGS)


def _choose(tf: tifffile.TiffFile, path: Path, level: int, series: int) -> Any:
    """The series and level asked for, or an error listing those the file has."""
    count = len(tf.series)
    if count == 0:
        raise InvalidImageError(
            f"{path}: not a TIFF that can be read (no image in it; truncated?); re-export it"
        )
    if not 0 <= series < count:
        raise InvalidImageError(
            f"{path}: series {series} asked for, the file has {count} "
            f"({_listing(count)}); choose one of those"
        )
    levels = tf.series[series].levels
    if not 0 <= level < len(levels):
        sizes = ", ".join(f"{k}: {_size(s)}" for k, s in enumerate(levels))
        raise InvalidImageError(
            f"{path}: level {level} asked for, series {series} has {len(levels)} ({sizes}); choose one"
        )
    return levels[level]


def _listing(count: int) -> str:
    return "0" if count == 1 else f"0..{count - 1}"


def _size(series: Any) -> str:
    return f"{series.shape[_axis(series, 'X')]}x{series.shape[_axis(series, 'Y')]}"


def _opencv_layout(raw: np.ndarray, axes: str, page: Any, notes: list[str]) -> np.ndarray:
    """``raw`` with axes ``axes`` -> ``(H, W[, C])`` as OpenCV would give it."""
    data, axes = _squeeze(raw, axes, notes)
    photometric = page.photometric
    if data.dtype == np.bool_:
        data = data.astype(np.uint8) * np.uint8(255)
    if photometric == tifffile.PHOTOMETRIC.PALETTE and page.colormap is not None and data.ndim == 2:
        cmap = np.asarray(page.colormap)
        lut = (cmap >> 8).astype(np.uint8) if data.dtype == np.uint8 else cmap
        data = lut[::-1].T[data]  # colormap rows are R, G, B -> BGR pixels
    elif photometric == tifffile.PHOTOMETRIC.MINISWHITE and data.dtype.kind == "u":
        data = np.iinfo(data.dtype).max - data
    elif photometric in _RGB and data.ndim == 3 and data.shape[2] in (3, 4):
        data = np.concatenate([data[..., 2::-1], data[..., 3:]], axis=2)
    return np.ascontiguousarray(data)


def to_opencv(raw: np.ndarray, axes: str, page: Any) -> np.ndarray:
    """Decoded samples of ``page`` with axes ``axes`` (Y, X and S) in OpenCV's layout: BGR(A),
    palette applied, min-is-white inverted, 1-bit as 0/255 (as :func:`read_tiff` gives them)."""
    return _opencv_layout(raw, axes, page, [])


def _squeeze(raw: np.ndarray, axes: str, notes: list[str]) -> tuple[np.ndarray, str]:
    """Keep Y, X and one channel axis (S, else C), channels last; the first plane of any other axis."""
    channel = "S" if "S" in axes and raw.shape[axes.index("S")] > 1 else "C"
    keep = {"Y", "X", channel}
    index: list[Any] = []
    for name, size in zip(axes, raw.shape, strict=True):
        if name in keep:
            index.append(slice(None))
            continue
        index.append(0)
        if size > 1:
            notes.append(f"{size - 1} more planes along axis {name} (only the first is read; split the file)")
    data = raw[tuple(index)]
    rest = "".join(a for a in axes if a in keep)
    if channel in rest:
        data = np.moveaxis(data, rest.index(channel), -1)
        if data.shape[-1] == 1:
            data = data[..., 0]
    return data, rest


def _opencv_instead(
    path: Path, tf: tifffile.TiffFile, level: int, series: int, shape: tuple[int, ...], exc: Exception
) -> np.ndarray:
    """Decode with OpenCV when tifffile needs imagecodecs: what ``cv2.imread`` gave before.

    OpenCV reads page 0 only, so only for series 0, level 0 and when its result has the shape
    tifffile expects; otherwise the missing extra is named.
    """
    codec = str(exc).split(" requires", 1)[0].strip("<>").split(":")[0]
    missing = MissingExtraError(
        f"{path}: reading its {codec} compression needs imagecodecs, which is not installed: "
        "pip install 'ahfd[tiff]'"
    )
    if level or series or tf.pages.first.tags.valueof(274, 1) not in (None, 1):
        raise missing from None
    previous = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # libtiff's tag warnings
    try:
        image = cv2.imdecode(np.fromfile(path, np.uint8), cv2.IMREAD_UNCHANGED)
    finally:
        cv2.utils.logging.setLogLevel(previous)
    if image is None or math.prod(image.shape) != math.prod(shape):
        raise missing from None
    return np.ascontiguousarray(image)


def _pixel_size(
    tf: tifffile.TiffFile, page: Any, series: int
) -> tuple[tuple[float, float] | None, str | None]:
    """Physical size of a level-0 pixel: OME-XML, else Aperio's ``MPP`` (SVS), else ImageJ's unit,
    else the resolution tags (NDPI, Leica SCN and the other whole-slide TIFFs carry them)."""
    if tf.is_ome:
        return _ome_pixel_size(tf.ome_metadata or "", series)
    if tf.is_svs:
        return _svs_pixel_size(page.description)
    x, y = page.tags.valueof("XResolution"), page.tags.valueof("YResolution")
    if not x or not y or not x[0] or not y[0]:
        return None, None
    size = (x[1] / x[0], y[1] / y[0])
    if tf.is_imagej:
        unit = length_unit(str((tf.imagej_metadata or {}).get("unit", "")).replace("\\u00B5", "µ"))
        return (size, unit) if unit else (None, None)
    unit = _RESOLUTION_UNITS.get(int(page.tags.valueof("ResolutionUnit", 2)))
    return (size, unit) if unit else (None, None)


def _svs_pixel_size(description: str) -> tuple[tuple[float, float] | None, str | None]:
    """An Aperio SVS's pixel size: its description's ``MPP`` (µm per pixel, square pixels)."""
    from tifffile.tifffile import svs_description_metadata

    try:
        mpp = float(svs_description_metadata(description).get("MPP", 0.0))
    except (ValueError, TypeError):
        return None, None
    return ((mpp, mpp), "µm") if mpp > 0 and math.isfinite(mpp) else (None, None)


def _ome_pixel_size(xml: str, series: int) -> tuple[tuple[float, float] | None, str | None]:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError:
        return None, None
    images = [el for el in root if el.tag.rsplit("}", 1)[-1] == "Image"]
    if series >= len(images):
        return None, None
    pixels = next((el for el in images[series] if el.tag.rsplit("}", 1)[-1] == "Pixels"), None)
    if pixels is None or "PhysicalSizeX" not in pixels.attrib:
        return None, None
    px = float(pixels.attrib["PhysicalSizeX"])
    py = float(pixels.attrib.get("PhysicalSizeY", px))
    unit = pixels.attrib.get("PhysicalSizeXUnit", "µm")  # OME's default
    if px <= 0 or py <= 0:
        return None, None
    if pixels.attrib.get("PhysicalSizeYUnit", unit) != unit:
        have, other = length_unit(unit), length_unit(pixels.attrib["PhysicalSizeYUnit"])
        if have is None or other is None:
            return None, None
        py *= LENGTH_UNITS[other] / LENGTH_UNITS[have]
    return (px, py), length_unit(unit) or unit


def encode_tiff(pixels: np.ndarray, meta: ImageMeta, *, ome: bool, tiled: bool | None = None) -> bytes:
    """Encode a TIFF (or OME-TIFF) in memory, deflate-compressed.

    Parameters
    ----------
    pixels : ndarray
        ``(H, W)`` or ``(H, W, C)``; 3/4 channels are BGR(A) and stored as RGB(A), other channel
        counts as they are (OME: as ``CYX`` planes).
    meta : ImageMeta
        Its pixel size is written when its unit is a length: OME ``PhysicalSizeX/Y`` (+ unit),
        otherwise the resolution tags in pixels per centimetre (per inch for ``"in"``).
    ome : bool
    tiled : bool or None
        Tiles of 512 px; None: tiled when a side exceeds 4096 px. BigTIFF above 2 GiB.
    """
    data = np.ascontiguousarray(pixels)
    if data.dtype == np.bool_ or data.dtype.kind not in "uif":
        raise OutputError(f"a TIFF holds integer or float pixels, not {data.dtype}; convert the image first")
    h, w = data.shape[:2]
    channels = data.shape[2] if data.ndim == 3 else 1
    kwargs: dict[str, Any] = {"photometric": "minisblack", "metadata": None}
    if channels in (3, 4):
        data = np.ascontiguousarray(np.concatenate([data[..., 2::-1], data[..., 3:]], axis=2))
        kwargs["photometric"] = "rgb"
        kwargs["extrasamples"] = ("unassalpha",) if channels == 4 else None
    elif channels > 1:
        kwargs["planarconfig"] = "contig"
    if ome:
        kwargs["metadata"] = _ome_metadata(meta, channels)
        if channels not in (1, 3, 4):  # OME's channels are planes, one page each
            data = np.ascontiguousarray(np.moveaxis(data, 2, 0))
            kwargs.pop("planarconfig")
    else:
        kwargs.update(_resolution(meta))
    if tiled if tiled is not None else max(h, w) > TILE_ABOVE:
        kwargs["tile"] = TILE
    if data.dtype.kind in "ui":
        kwargs["predictor"] = True
    buf = io.BytesIO()
    tifffile.imwrite(
        buf,
        data,
        bigtiff=data.nbytes > BIGTIFF_ABOVE,
        ome=ome,
        compression="zlib",
        compressionargs={"level": DEFLATE_LEVEL},
        **kwargs,
    )
    return buf.getvalue()


def _ome_metadata(meta: ImageMeta, channels: int) -> dict[str, Any]:
    out: dict[str, Any] = {"axes": "YXS" if channels in (3, 4) else "CYX" if channels > 1 else "YX"}
    unit = length_unit(meta.unit)
    if meta.pixel_size is not None and unit is not None:
        out.update(
            PhysicalSizeX=meta.pixel_size[0],
            PhysicalSizeY=meta.pixel_size[1],
            PhysicalSizeXUnit=unit if unit != "ft (US)" else "ft",
            PhysicalSizeYUnit=unit if unit != "ft (US)" else "ft",
        )
        if unit == "ft (US)":
            k = LENGTH_UNITS["ft (US)"] / LENGTH_UNITS["ft"]
            out.update(PhysicalSizeX=meta.pixel_size[0] * k, PhysicalSizeY=meta.pixel_size[1] * k)
    return out


def _resolution(meta: ImageMeta) -> dict[str, Any]:
    if meta.unit == "in" and meta.pixel_size is not None:
        return {"resolution": (1 / meta.pixel_size[0], 1 / meta.pixel_size[1]), "resolutionunit": "INCH"}
    size = meta.pixel_size_in("cm")
    if size is None:
        return {"resolutionunit": "NONE"}
    return {"resolution": (1 / size[0], 1 / size[1]), "resolutionunit": "CENTIMETER"}
