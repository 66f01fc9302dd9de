"""GeoTIFF and COG levels read window by window through rasterio: level 0 and the overviews
(``overview_level=``), with ``rasterio.windows.Window``; levels below the coarsest overview are
built by streaming (:class:`infra.levels.FilePyramid`).
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np

from ahfd.errors import InvalidImageError

from .geotiff import _quiet
from .levels import FilePyramid
from .meta import ImageMeta

__all__ = ["GeoTiffPyramid"]

#: GDAL's block cache while reading (its default is 5 % of the RAM).
GDAL_CACHE_MB = 256


class GeoTiffPyramid(FilePyramid):
    """A GeoTIFF's level 0 and overviews through rasterio (thread-safe: one lock per file).

    Pickles as its path and metadata (opened again where it is unpickled, e.g. on a Dask worker).

    Parameters
    ----------
    path : Path
    meta : ImageMeta
        Level 0's, with the georeference.
    """

    def __init__(self, path: Path, meta: ImageMeta) -> None:
        self.path, self.meta = path, meta
        self._lock = threading.Lock()
        self._datasets: list[Any] = []
        with _quiet() as rasterio:
            self._env = rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB)
            try:
                first = rasterio.open(path)
                self._datasets.append(first)
                for k in range(len(first.overviews(1))):
                    self._datasets.append(rasterio.open(path, overview_level=k))
            except rasterio.errors.RasterioIOError as exc:
                self.close()
                raise InvalidImageError(f"{path}: GDAL cannot read it ({exc}); re-export it") from None
        self.dtype = np.dtype(first.dtypes[0])
        self.channels = first.count
        interp = [c.name for c in first.colorinterp]
        self._bgr = self.channels in (3, 4) and interp[:3] == ["red", "green", "blue"]
        block = first.block_shapes[0][0] if first.block_shapes else 256
        self._extend([(ds.height, ds.width) for ds in self._datasets], int(block))

    def _read_file(self, level: int, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        from rasterio.windows import Window

        with self._lock, _quiet():
            bands = self._datasets[level].read(window=Window(x0, y0, x1 - x0, y1 - y0))
        if self.channels == 1:
            return np.ascontiguousarray(bands[0])
        data = np.moveaxis(bands, 0, 2)
        if self._bgr:
            data = np.concatenate([data[..., 2::-1], data[..., 3:]], axis=2)
        return np.ascontiguousarray(data)

    def __reduce__(self) -> tuple[Any, tuple[Path | None, ImageMeta]]:
        return GeoTiffPyramid, (self.path, self.meta)

    def close(self) -> None:
        super().close()
        for ds in self._datasets:
            ds.close()
        self._datasets = []
