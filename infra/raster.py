"""Images with their metadata, in and out: the front of the I/O layer.

:func:`read_raster` reads pixels as :func:`infra.io.read_image` does and the metadata beside them
(physical pixel size, georeference, pyramid level); :func:`write_raster` writes both by the
output's suffix, atomically; :func:`lost_metadata` says beforehand what a suffix would drop, so
the caller can warn or refuse. Formats and conventions: ``docs/formats.md``.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np

from ahfd.errors import InvalidImageError

from .io import check_file, decode_opencv, is_tiff, read_head
from .meta import Georef, ImageMeta, Raster, length_unit
from .orientation import ORIENTATIONS, orientation_matrix
from .output import write_atomic, write_image

__all__ = [
    "GEO_SUFFIXES",
    "OME_SUFFIXES",
    "Georef",
    "ImageMeta",
    "Raster",
    "lost_metadata",
    "read_raster",
    "with_georef",
    "write_raster",
]

OME_SUFFIXES = (".ome.tif", ".ome.tiff")
#: Suffixes that keep a georeference (as a GeoTIFF, with rasterio) and a pixel size.
GEO_SUFFIXES = (".tif", ".tiff")
#: What a file's first bytes say it is, for :attr:`ImageMeta.format` of the formats OpenCV reads.
_MAGIC = {
    b"\x89PNG": "png",
    b"\xff\xd8": "jpeg",
    b"BM": "bmp",
    b"\x00\x00\x00\x0cjP": "jpeg2000",
    b"\xffO\xffQ": "jpeg2000",
    b"GIF8": "gif",
    b"v/1\x01": "exr",
    b"#?RA": "hdr",
}
_GEO_UNREAD = "the GeoTIFF georeference (pip install 'ahfd[geo]' to keep it)"


def read_raster(path: str | Path, *, level: int = 0, series: int = 0) -> Raster:
    """Read an image file and the metadata beside its pixels.

    Parameters
    ----------
    path : str or Path
    level : int
        Pyramid level of a TIFF (0 = full resolution); the metadata follow the level.
    series : int
        Image of a multi-image TIFF (OME-TIFF images, pages of different shapes).

    Returns
    -------
    Raster
        ``pixels`` exactly as :func:`infra.io.read_image` gives them (BGR(A), upright) and ``meta``:
        TIFF: pixel size from OME-XML, ImageJ or the resolution tags; GeoTIFF: the georeference
        through rasterio (without it, ``meta.unread`` says so); other formats: ``format`` only.

    Raises
    ------
    InvalidImageError
        Naming the file: missing, empty, undecodable, or a level or series it has not (listed).
    MissingExtraError
        A TIFF compression that needs ``pip install 'ahfd[tiff]'``.
    """
    path = Path(path)
    check_file(path)
    head = read_head(path)
    if not is_tiff(head):
        if level or series:
            raise InvalidImageError(
                f"{path}: level {level}, series {series} asked for; the file has one image (0, 0)"
            )
        return Raster(decode_opencv(path), ImageMeta(format=_format(head, path)))
    from .tiff import read_tiff  # tifffile only for TIFFs

    image = read_tiff(path, level=level, series=series)
    meta = image.meta
    if image.geokeys:
        meta = with_georef(path, meta, image.to_level0)
    if image.orientation != 1:
        h, w = image.pixels.shape[:2]
        meta = meta.resampled(orientation_matrix(image.orientation, h, w))
    return Raster(np.ascontiguousarray(ORIENTATIONS[image.orientation](image.pixels)), meta)


def _format(head: bytes, path: Path) -> str:
    for magic, name in _MAGIC.items():
        if head.startswith(magic):
            return name
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "webp"
    if head[:1] == b"P" and head[1:2] in b"1234567":
        return "pnm"
    return path.suffix.lower().lstrip(".")


def with_georef(path: Path, meta: ImageMeta, to_level0: np.ndarray) -> ImageMeta:
    """``meta`` with the GeoTIFF's georeference (at the level read), or a phrase in ``unread``.

    Its pixel size and unit become the georeference's when the CRS's unit is known.
    """
    if importlib.util.find_spec("rasterio") is None:
        return dataclasses.replace(meta, unread=(*meta.unread, _GEO_UNREAD))
    from .geotiff import read_georef

    georef, unread = read_georef(path)
    notes = (*meta.unread, unread) if unread else meta.unread
    if georef is None:
        return dataclasses.replace(meta, unread=notes)
    georef = georef.resampled(to_level0)
    meta = dataclasses.replace(meta, georef=georef, unread=notes)
    units = georef.units  # the pixel size the georeference implies, in its CRS's unit ("m")
    if units is None:
        return meta
    return dataclasses.replace(meta, pixel_size=georef.pixel_size, unit=length_unit(units) or units)


def write_raster(path: str | Path, pixels: np.ndarray, meta: ImageMeta, *, tiled: bool | None = None) -> None:
    """Write an image and what of its metadata the suffix can hold, atomically.

    By suffix: ``.ome.tif``/``.ome.tiff``: OME-TIFF with ``PhysicalSizeX/Y`` and their unit;
    ``.tif``/``.tiff`` with a georeference (and rasterio): a GeoTIFF, a COG (512 px tiles, overviews,
    deflate) unless ``tiled`` is False; other ``.tif``/``.tiff``: a TIFF with the resolution tags
    (pixels per cm) when the pixel size is a length; other suffixes: OpenCV, pixels only. Call
    :func:`lost_metadata` first to warn about (or refuse) what a suffix drops.

    Parameters
    ----------
    path : str or Path
    pixels : ndarray
        ``(H, W)`` or ``(H, W, C)``, dtype and channels kept; 3/4 channels BGR(A) (stored RGB(A)).
    meta : ImageMeta
    tiled : bool or None
        TIFF tiles of 512 px; None: a COG for GeoTIFFs, tiled above 4096 px a side otherwise.

    Raises
    ------
    OutputError
        The file cannot be written or the format cannot hold the dtype.
    """
    path = Path(path)
    name = path.name.lower()
    if name.endswith(OME_SUFFIXES):
        from .tiff import encode_tiff

        write_atomic(path, encode_tiff(pixels, meta, ome=True, tiled=tiled))
    elif name.endswith(GEO_SUFFIXES):
        from .tiff import encode_tiff

        if meta.georef is not None and importlib.util.find_spec("rasterio") is not None:
            from .geotiff import encode_geotiff

            write_atomic(path, encode_geotiff(pixels, meta, tiled=tiled))
        else:
            write_atomic(path, encode_tiff(pixels, meta, ome=False, tiled=tiled))
    else:
        write_image(path, pixels)


def lost_metadata(path: str | Path, meta: ImageMeta) -> list[str]:
    """What writing ``meta`` to ``path`` with :func:`write_raster` would lose.

    Returns
    -------
    list of str
        Each a phrase naming what is lost and the fix, e.g. ``"the georeference (EPSG:32633, 10 m
        pixels): write .tif to keep it"``; ``[]`` when nothing is lost.
    """
    name = Path(path).name.lower()
    lost: list[str] = []
    ome, tif = name.endswith(OME_SUFFIXES), name.endswith(GEO_SUFFIXES)
    if meta.georef is not None:
        what = f"the georeference ({meta.georef.describe()})"
        if not tif or ome:
            lost.append(f"{what}: write .tif to keep it")
        elif importlib.util.find_spec("rasterio") is None:
            lost.append(f"{what}: pip install 'ahfd[geo]' to keep it")
        else:
            return lost  # a GeoTIFF: the pixel size is the georeference's
    if meta.pixel_size is not None and not (meta.georef is not None and not tif):
        lost.extend(_lost_pixel_size(meta, tif))
    return lost


def _lost_pixel_size(meta: ImageMeta, tif: bool) -> list[str]:
    what = f"the pixel size ({meta.describe_pixel_size()})"
    if not tif:
        return [f"{what}: write .tif or .ome.tif to keep it"]
    if meta.unit is None:
        return [f"{what}: give its unit (µm, mm, m, in) to keep it"]
    if length_unit(meta.unit) is None:
        return [f"{what}: {meta.unit} is not a length a TIFF holds; convert it to µm, mm, m or in"]
    return []
