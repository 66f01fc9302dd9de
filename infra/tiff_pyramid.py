"""TIFF, BigTIFF and OME-TIFF levels read window by window through tifffile: only the tiles (or
strips) a window touches are read and decoded, no ``zarr`` needed.

A series' pyramid levels are its sub-IFDs (OME) or reduced pages (``tifffile``'s
``series[s].levels``); levels below the file's coarsest are built by streaming
(:class:`infra.levels.FilePyramid`). GeoTIFFs go to :mod:`infra.geotiff_pyramid` when rasterio is
installed.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from pathlib import Path
from typing import Any

import numpy as np
import tifffile

from ahfd.errors import AHFDError, InvalidImageError

from .levels import FilePyramid, Pyramid, ceil_div, codec_error, whole_or_refuse
from .meta import ImageMeta
from .tiff import _ERRORS, tiff_level0_meta, to_opencv

__all__ = ["open_tiff_pyramid"]


def open_tiff_pyramid(path: Path, series: int = 0) -> Pyramid:
    """A TIFF's pyramid (see the module); the caller checked that ``path`` is a TIFF."""
    try:
        tf = tifffile.TiffFile(path)
    except _ERRORS as exc:
        raise InvalidImageError(f"{path}: not a TIFF that can be read ({exc}); re-export it") from None
    try:
        meta, geokeys, orientation = tiff_level0_meta(tf, path, series)
        base = tf.series[series]
        pixels = math.prod(base.shape[_axis(base, a)] for a in "YX")
        why = _unsupported(base, orientation)
        if why:
            tf.close()
            return whole_or_refuse(path, series, pixels, why)
        if geokeys:
            from .raster import with_georef

            meta = with_georef(path, meta, np.eye(3))
            if (
                importlib.util.find_spec("rasterio") is not None
                and base.keyframe.photometric in _GDAL_PHOTOMETRIC
            ):
                tf.close()
                from .geotiff_pyramid import GeoTiffPyramid

                return GeoTiffPyramid(path, meta)
        return TiffPyramid(tf, path, series, meta)
    except BaseException:
        tf.close()
        raise


#: Photometric interpretations rasterio's reader gives as the pixels tifffile would.
_GDAL_PHOTOMETRIC = (tifffile.PHOTOMETRIC.MINISBLACK, tifffile.PHOTOMETRIC.RGB)


def _axis(series: Any, name: str) -> int:
    return str(series.axes).index(name)


def _unsupported(base: Any, orientation: int) -> str:
    """Why the windowed reader cannot read the series (``""``: it can)."""
    kf = base.keyframe
    if orientation != 1:
        return f"its Orientation tag ({orientation}) turns the image"
    if kf.shaped[1] > 1:
        return "it is a volume (SGI ImageDepth)"
    if kf.photometric == tifffile.PHOTOMETRIC.YCBCR and kf.compression != tifffile.COMPRESSION.JPEG:
        return "it is subsampled YCbCr"
    if "Y" not in base.axes or "X" not in base.axes:
        return f"its axes are {base.axes}"
    return ""


class _Level:
    """One level: the pages that hold its channels (one, or one per OME ``C`` plane)."""

    def __init__(self, level: Any) -> None:
        axes, shape = str(level.axes), tuple(level.shape)
        self.height, self.width = shape[axes.index("Y")], shape[axes.index("X")]
        pages = list(level.pages)
        self.keyframe = level.keyframe
        lead = [(a, n) for a, n in zip(axes, shape, strict=True) if a not in "YXS"]
        channel = next((k for k, (a, n) in enumerate(lead) if a == "C" and n > 1), None)
        self.notes = [
            f"{n - 1} more planes along axis {a} (only the first is read; split the file)"
            for k, (a, n) in enumerate(lead)
            if n > 1 and k != channel
        ]
        if channel is None or math.prod(n for _, n in lead) != len(pages):
            self.pages = [pages[0]]
        else:
            dims = [n for _, n in lead]
            self.pages = [
                pages[
                    int(np.ravel_multi_index(tuple(c if k == channel else 0 for k in range(len(dims))), dims))
                ]
                for c in range(dims[channel])
            ]


class TiffPyramid(FilePyramid):
    """The levels of one series of a TIFF, read window by window through tifffile.

    Pickles as its path and series (opened again where it is unpickled, e.g. on a Dask worker
    that sees the same file system).

    Parameters
    ----------
    tf : tifffile.TiffFile
        Open; owned (closed by :meth:`close`).
    path : Path
    series : int
    meta : ImageMeta
        Level 0's.
    """

    def __init__(self, tf: tifffile.TiffFile, path: Path, series: int, meta: ImageMeta) -> None:
        self._tf, self.path, self._series = tf, path, series
        # tifffile's file lock is a no-op until asked for: without it, two threads reading windows
        # interleave seek and read on the one file handle (LIBDEFLATE_BAD_DATA on the gigapixel set)
        tf.filehandle.set_lock(True)
        self._levels = [_Level(level) for level in tf.series[series].levels]
        first = self._levels[0]
        self.meta = dataclasses.replace(meta, unread=(*meta.unread, *first.notes))
        probe = first.keyframe
        self.dtype = np.dtype(probe.dtype if probe.dtype != np.bool_ else np.uint8)
        sep, _, _, _, contig = probe.shaped
        self.channels = len(first.pages) * sep * contig
        if (
            probe.photometric == tifffile.PHOTOMETRIC.PALETTE
            and self.channels == 1
            and probe.colormap is not None
        ):
            self.channels = 3
            self.dtype = np.dtype(np.uint8) if probe.dtype == np.uint8 else np.dtype(probe.colormap.dtype)
        block = probe.tilelength if probe.is_tiled else min(probe.rowsperstrip or first.height, first.height)
        self._extend([(lv.height, lv.width) for lv in self._levels], int(block))

    def _read_file(self, level: int, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        lv = self._levels[level]
        try:
            planes = [self._page_window(page, y0, y1, x0, x1) for page in lv.pages]
            raw = planes[0] if len(planes) == 1 else np.concatenate(planes, axis=2)
            out = to_opencv(
                raw if raw.shape[2] > 1 else raw[..., 0], "YXS" if raw.shape[2] > 1 else "YX", lv.keyframe
            )
        except AHFDError:
            raise
        except _ERRORS as exc:
            raise codec_error(self.path or Path(), exc) from None
        return np.ascontiguousarray(out)

    def _page_window(self, page: Any, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        """``(y1 - y0, x1 - x0, S)`` samples of one page, decoding only the segments touched."""
        kf = page.keyframe
        sep, _, length, width, contig = kf.shaped
        if kf.is_tiled:
            th, tw = int(kf.tilelength), int(kf.tilewidth)
        else:
            th, tw = int(min(kf.rowsperstrip or length, length)), int(width)
        ny, nx = ceil_div(length, th), ceil_div(width, tw)
        index = [
            s * ny * nx + ty * nx + tx
            for s in range(sep)
            for ty in range(y0 // th, (y1 - 1) // th + 1)
            for tx in range(x0 // tw, (x1 - 1) // tw + 1)
        ]
        out = np.zeros((y1 - y0, x1 - x0, sep * contig), kf.dtype)
        decode = kf.decode
        offsets, counts = page.dataoffsets, page.databytecounts
        fh = self._tf.filehandle
        for data, i in fh.read_segments(
            [offsets[i] for i in index], [counts[i] for i in index], index, sort=True, lock=fh.lock
        ):
            segment, (s, _, sy, sx, _), _ = decode(data, i, jpegtables=kf.jpegtables)
            if segment is None:
                continue  # an empty tile: zeros
            seg = segment[0]
            ya, yb = max(y0, sy), min(y1, sy + seg.shape[0])
            xa, xb = max(x0, sx), min(x1, sx + seg.shape[1])
            out[ya - y0 : yb - y0, xa - x0 : xb - x0, s * contig : (s + 1) * contig] = seg[
                ya - sy : yb - sy, xa - sx : xb - sx
            ]
        return out

    def __reduce__(self) -> tuple[Any, tuple[Path | None, int]]:
        # pickled (to a Dask worker) as the file to open again: a file handle does not travel
        return open_tiff_pyramid, (self.path, self._series)

    def close(self) -> None:
        super().close()
        self._tf.close()
