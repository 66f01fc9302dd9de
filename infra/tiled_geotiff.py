"""The GeoTIFF side of :func:`infra.tiled_writer.write_tiled`: a Cloud Optimized GeoTIFF written in
bounded memory.

GDAL's COG driver takes no windowed writes, so level 0 goes by rasterio's windowed writes into a
tiled BigTIFF GeoTIFF beside the output, GDAL builds its internal overviews (average), and GDAL's
COG driver then copies it, keeping those overviews, into the COG layout (the header and overview
IFDs first, tiles in order), streaming; the intermediate file is removed in every case.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .geotiff import DEFLATE_LEVEL, _quiet
from .meta import ImageMeta

__all__ = ["write_geotiff_tiled"]

#: GDAL's block cache while writing (its default is 5 % of the RAM).
GDAL_CACHE_MB = 128


class _Counter(Protocol):
    def add(self, count: int) -> None: ...


def write_geotiff_tiled(
    tmp: Path,
    sizes: list[tuple[int, int]],
    dtype: np.dtype,
    channels: int,
    rows: Iterator[tuple[int, list[np.ndarray]]],
    meta: ImageMeta,
    tile: int,
    counter: _Counter,
) -> None:
    """Write level 0 row band by row band, overviews for ``sizes[1:]`` (factors 2, 4, ...), as a COG.

    ``rows`` yields ``(y0, tiles)`` of level 0, BGR(A) for 3/4 channels (stored as RGB(A) bands).
    """
    fd, name = tempfile.mkstemp(prefix=f".{tmp.name}.", suffix=".gtiff", dir=tmp.parent)
    os.close(fd)
    plain = Path(name)
    try:
        _write_gtiff(plain, sizes, dtype, channels, rows, meta, tile, counter)
        _to_cog(plain, tmp, dtype, tile)
    finally:
        with contextlib.suppress(FileNotFoundError):
            plain.unlink()


def _to_cog(plain: Path, out: Path, dtype: np.dtype, tile: int) -> None:
    """GDAL's COG driver copying ``plain`` (with its overviews) to ``out``."""
    with _quiet() as rasterio:
        from rasterio.shutil import copy

        with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB):
            copy(
                plain,
                out,
                driver="COG",
                COMPRESS="DEFLATE",
                LEVEL=DEFLATE_LEVEL,
                PREDICTOR="YES" if dtype.kind in "ui" else "NO",
                BLOCKSIZE=tile,
                BIGTIFF="YES",
                OVERVIEWS="FORCE_USE_EXISTING",
            )


def _write_gtiff(
    tmp: Path,
    sizes: list[tuple[int, int]],
    dtype: np.dtype,
    channels: int,
    rows: Iterator[tuple[int, list[np.ndarray]]],
    meta: ImageMeta,
    tile: int,
    counter: _Counter,
) -> None:
    """The tiled GeoTIFF with its internal overviews, windowed writes."""
    from .errors import OutputError

    assert meta.georef is not None
    with _quiet() as rasterio:
        from rasterio.enums import ColorInterp, Resampling
        from rasterio.windows import Window

        try:
            crs = rasterio.crs.CRS.from_user_input(meta.georef.crs) if meta.georef.crs else None
        except rasterio.errors.CRSError as exc:
            raise OutputError(f"GDAL does not know the CRS {meta.georef.name!r} ({exc})") from None
        h, w = sizes[0]
        profile: dict[str, Any] = {
            "driver": "GTiff",
            "width": w,
            "height": h,
            "count": channels,
            "dtype": dtype.name,
            "crs": crs,
            "transform": rasterio.Affine(*meta.georef.transform),
            "tiled": True,
            "blockxsize": tile,
            "blockysize": tile,
            "compress": "deflate",
            "zlevel": DEFLATE_LEVEL,
            "predictor": 2 if dtype.kind in "ui" else 1,
            "bigtiff": "YES",
        }
        if channels in (3, 4):
            profile["photometric"] = "RGB"
        with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB), rasterio.open(tmp, "w", **profile) as ds:
            if channels in (3, 4):
                ds.colorinterp = [ColorInterp.red, ColorInterp.green, ColorInterp.blue, ColorInterp.alpha][
                    :channels
                ]
            for y0, tiles in rows:
                band = np.concatenate(tiles, axis=1)
                data = band[..., None] if band.ndim == 2 else band
                if channels in (3, 4):
                    data = np.concatenate([data[..., 2::-1], data[..., 3:]], axis=2)
                ds.write(np.moveaxis(data, 2, 0), window=Window(0, y0, w, band.shape[0]))
                counter.add(len(tiles))
            if len(sizes) > 1:
                ds.build_overviews([2**k for k in range(1, len(sizes))], Resampling.average)
                ds.update_tags(ns="rio_overview", resampling="average")
