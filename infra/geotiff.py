"""GeoTIFF and Cloud-Optimised GeoTIFF through rasterio (extra ``[geo]``): the georeference in and out.

rasterio (GDAL) is imported only here and only when a georeference is read or written. GDAL's
messages go to Python's logging (rasterio routes them there), never to the terminal on their own.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ahfd.errors import InvalidImageError

from .errors import MetadataError, OutputError
from .extras import require
from .meta import Georef, ImageMeta

__all__ = ["COG_BLOCK", "DEFLATE_LEVEL", "encode_geotiff", "read_georef"]

#: Block side of the COGs written (GDAL's default), and the dtypes GDAL stores.
COG_BLOCK = 512
#: GDAL's deflate level: a 12 Mpx COG in 0.8 s (12.3 MB) against 2.7 s (11.0 MB) at its default 6.
DEFLATE_LEVEL = 1
_DTYPES = ("uint8", "int8", "uint16", "int16", "uint32", "int32", "int64", "uint64", "float32", "float64")

# GDAL's warnings arrive as log records of "rasterio"; without a handler Python would print them.
logging.getLogger("rasterio").addHandler(logging.NullHandler())


@contextlib.contextmanager
def _quiet() -> Iterator[Any]:
    """rasterio with GDAL's messages kept off stderr and its not-georeferenced warning muted."""
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning

    with warnings.catch_warnings(), rasterio.Env(CPL_DEBUG=False, GTIFF_REPORT_COMPD_CS=False):
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        yield rasterio


def read_georef(path: Path, feature: str = "reading a GeoTIFF's georeference") -> tuple[Georef | None, str]:
    """The georeference of a GeoTIFF, as rasterio reads it.

    Parameters
    ----------
    path : Path
    feature : str
        Named in the error when rasterio is missing.

    Returns
    -------
    georef : Georef or None
        None when the file has no geotransform (only ground control points, say).
    unread : str
        A phrase for :attr:`ImageMeta.unread` when something was there but not used, else ``""``.

    Raises
    ------
    MissingExtraError
        Without rasterio (``pip install 'ahfd[geo]'``).
    """
    require("geo", feature)
    with _quiet() as rasterio:
        try:
            with rasterio.open(path) as ds:
                crs, transform, gcps = ds.crs, ds.transform, ds.gcps[0]
        except rasterio.errors.RasterioIOError as exc:
            raise InvalidImageError(
                f"{path}: GDAL cannot read its georeference ({exc}); re-export it"
            ) from None
    if transform.is_identity:
        unread = (
            "the GeoTIFF's ground control points (warp it onto a grid with gdalwarp first)" if gcps else ""
        )
        return None, unread
    return Georef(crs.to_wkt() if crs is not None else "", tuple(transform)[:6]), ""


def encode_geotiff(pixels: np.ndarray, meta: ImageMeta, *, tiled: bool | None = None) -> bytes:
    """Encode a GeoTIFF in memory: a COG (512 px tiles, overviews, deflate) unless ``tiled`` is False.

    Parameters
    ----------
    pixels : ndarray
        ``(H, W)`` or ``(H, W, C)``, one band per channel; 3/4 channels are BGR(A), stored as
        RGB(A) bands with those colour interpretations.
    meta : ImageMeta
        Must have a :attr:`~ImageMeta.georef`.
    tiled : bool or None
        None or True: a Cloud-Optimised GeoTIFF; False: a striped GeoTIFF, no overviews.

    Raises
    ------
    MissingExtraError
        Without rasterio.
    OutputError
        A dtype GDAL does not store (bool, float16, complex) or a CRS it does not know.
    """
    require("geo", "writing a GeoTIFF with its georeference")
    if meta.georef is None:
        raise MetadataError("encode_geotiff needs meta.georef")
    data = pixels if pixels.ndim == 3 else pixels[..., None]
    if data.dtype.name not in _DTYPES:
        raise OutputError(
            f"a GeoTIFF holds {', '.join(_DTYPES)} pixels, not {data.dtype}; convert the image first"
        )
    bands = data.shape[2]
    if bands in (3, 4):
        data = np.concatenate([data[..., 2::-1], data[..., 3:]], axis=2)
    with _quiet() as rasterio:
        from rasterio.enums import ColorInterp
        from rasterio.io import MemoryFile

        profile = _profile(rasterio, meta.georef, data, tiled)
        with MemoryFile() as memory:
            with memory.open(**profile) as ds:
                ds.write(np.moveaxis(data, 2, 0))
                if bands in (3, 4):
                    colours = [ColorInterp.red, ColorInterp.green, ColorInterp.blue, ColorInterp.alpha]
                    ds.colorinterp = colours[:bands]
            return bytes(memory.read())


def _profile(rasterio: Any, georef: Georef, data: np.ndarray, tiled: bool | None) -> dict[str, Any]:
    try:
        crs = rasterio.crs.CRS.from_user_input(georef.crs) if georef.crs else None
    except rasterio.errors.CRSError as exc:
        raise OutputError(f"GDAL does not know the CRS {georef.name!r} ({exc})") from None
    h, w, bands = data.shape
    profile: dict[str, Any] = {
        "driver": "GTiff" if tiled is False else "COG",
        "width": w,
        "height": h,
        "count": bands,
        "dtype": data.dtype.name,
        "crs": crs,
        "transform": rasterio.Affine(*georef.transform),
        "compress": "deflate",
        "level" if tiled is not False else "zlevel": DEFLATE_LEVEL,  # COG's name, GTiff's
        "predictor": 2 if data.dtype.kind in "ui" else 1,
        "bigtiff": "IF_SAFER",
    }
    if tiled is not False:
        profile["blocksize"] = COG_BLOCK
    if bands in (3, 4) and tiled is False:
        profile["photometric"] = "RGB"
        if bands == 4:
            profile["alpha"] = "YES"
    return profile
