"""Tiled, pyramidal images written from a tile function, never holding the image.

:func:`write_tiled` asks ``tile_fn`` for level 0 one row of tiles at a time (in parallel on an
executor when given one), writes the tiles as they come and streams each row band through
:class:`infra.halve.Halver` into the coarser levels, which wait in anonymous temporary files
(uncompressed, beside the output) until their turn. Peak memory is a few rows of tiles.

By suffix, as :func:`infra.raster.write_raster`: ``.ome.tif``/``.ome.tiff``: OME-TIFF with the
levels as sub-IFDs and ``PhysicalSizeX/Y``; ``.tif``/``.tiff`` with a georeference (and rasterio):
a Cloud Optimized GeoTIFF (:mod:`infra.tiled_geotiff`; overviews by GDAL's average); other
``.tif``/``.tiff``: a tiled BigTIFF with sub-IFD levels and the resolution tags. Deflate (level 1,
horizontal predictor for integers) throughout; 3/4 channels are BGR(A) in and stored as RGB(A).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor
from pathlib import Path
from typing import IO, Any

import numpy as np

from .errors import OutputError
from .halve import Halver, level_sizes
from .meta import ImageMeta
from .raster import GEO_SUFFIXES, OME_SUFFIXES

__all__ = ["MAX_TOP_SIDE", "TileFn", "Window", "check_space", "write_tiled"]

Window = tuple[int, int, int, int]
#: ``tile_fn((y0, y1, x0, x1)) -> (y1 - y0, x1 - x0[, C])`` pixels of level 0.
TileFn = Callable[[Window], np.ndarray]
Progress = Callable[[int, int], None]
#: ``levels=None`` halves until the coarsest level's larger side is at most this.
MAX_TOP_SIDE = 1024
#: GDAL's block cache while writing a GeoTIFF.
GDAL_CACHE_MB = 128


def write_tiled(
    path: str | Path,
    shape: tuple[int, int],
    dtype: Any,
    channels: int,
    tile_fn: TileFn,
    meta: ImageMeta,
    *,
    tile: int = 512,
    levels: int | None = None,
    progress: Progress | None = None,
    executor: Executor | None = None,
) -> None:
    """Write a tiled, pyramidal image whose level 0 ``tile_fn`` gives tile by tile, atomically.

    Parameters
    ----------
    path : str or Path
        ``.ome.tif``, ``.tif`` (GeoTIFF when ``meta.georef``), ``.tiff``.
    shape : (int, int)
        ``(height, width)`` of level 0.
    dtype : numpy dtype
    channels : int
        1 (tiles ``(h, w)``), 3 or 4 (BGR(A)), or any other count (stored as samples).
    tile_fn : callable
        ``tile_fn((y0, y1, x0, x1))`` -> the ``(y1 - y0, x1 - x0[, channels])`` pixels of that window
        of level 0 (windows end-exclusive, clipped at the right and bottom edges). Called once per
        tile, row by row; thread-safe when ``executor`` is a thread pool, picklable for Dask.
    meta : ImageMeta
        Level 0's pixel size (OME, TIFF resolution) or georeference (GeoTIFF).
    tile : int
        Tile side, a multiple of 16.
    levels : int, optional
        Levels to write (1 = level 0 only); None: halve until the larger side is at most 1024.
    progress : callable, optional
        ``progress(tiles_done, tiles_total)`` after each row of tiles, all levels counted.
    executor : concurrent.futures.Executor, optional
        Runs ``tile_fn`` over each row of tiles (``executor.map``): a ``ThreadPoolExecutor`` (OpenCV
        and NumPy release the GIL) or a Dask client's ``get_executor()``. None: in this thread.

    Raises
    ------
    OutputError
        Up front when the disk cannot hold the (uncompressed) output; a bad argument, a tile of the
        wrong shape, or a failed write. Nothing is left at ``path`` (nor beside it) on any failure,
        ``KeyboardInterrupt`` included; an exception of ``tile_fn`` propagates as it is.
    """
    path = Path(path)
    dtype = np.dtype(dtype)
    h, w = _check_args(path, shape, dtype, channels, tile, levels)
    sizes, geo = _layout(path, (h, w), meta, levels)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: its folder cannot be created ({exc.strerror or exc})") from None
    _check_space(path, sizes, channels, dtype, copy=geo)
    counter = _Progress(progress, sum(_tiles(s, tile) for s in sizes) if not geo else _tiles(sizes[0], tile))
    rows = _level0_rows((h, w), dtype, channels, tile, tile_fn, executor)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        if geo:
            from .tiled_geotiff import write_geotiff_tiled

            write_geotiff_tiled(Path(tmp), sizes, dtype, channels, rows, meta, tile, counter)
        else:
            _write_tifffile(
                Path(tmp), sizes, dtype, channels, rows, meta, tile, counter, path.name.lower(), executor
            )
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def check_space(path: str | Path, shape: tuple[int, int], dtype: Any, channels: int, meta: ImageMeta) -> None:
    """Refuse, before any work, an output of :func:`write_tiled` that the disk cannot hold.

    Raises
    ------
    OutputError
        When the (uncompressed) levels, and the scratch copies of a TIFF's coarser levels, need
        more than the free space of the output's folder (the nearest that exists).
    """
    path = Path(path)
    sizes, geo = _layout(path, (int(shape[0]), int(shape[1])), meta, None)
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    _check_space(path, sizes, channels, np.dtype(dtype), copy=geo, folder=folder)


def _layout(
    path: Path, shape: tuple[int, int], meta: ImageMeta, levels: int | None
) -> tuple[list[tuple[int, int]], bool]:
    """The levels' sizes, and whether the file is written as a GeoTIFF (by rasterio)."""
    h, w = shape
    sizes = level_sizes(h, w, max_side=MAX_TOP_SIDE) if levels is None else level_sizes(h, w)[:levels]
    if levels is not None and len(sizes) < levels:
        raise OutputError(
            f"{path}: levels={levels} asked for, a {w}x{h} image halves into {len(sizes)}; ask for fewer"
        )
    name = path.name.lower()
    geo = meta.georef is not None and name.endswith(GEO_SUFFIXES) and not name.endswith(OME_SUFFIXES)
    if geo:
        import importlib.util

        geo = importlib.util.find_spec("rasterio") is not None
    return sizes, geo


def _check_args(
    path: Path, shape: tuple[int, int], dtype: np.dtype, channels: int, tile: int, levels: int | None
) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in shape)
    except (TypeError, ValueError):
        raise OutputError(f"{path}: shape is (height, width), got {shape!r}") from None
    if h <= 0 or w <= 0:
        raise OutputError(f"{path}: shape must be positive, got {shape!r}")
    if dtype == np.bool_ or dtype.kind not in "uif":
        raise OutputError(
            f"{path}: a TIFF holds integer or float pixels, not {dtype}; convert the image first"
        )
    if channels < 1:
        raise OutputError(f"{path}: channels must be at least 1, got {channels}")
    if tile < 16 or tile % 16:
        raise OutputError(f"{path}: tile must be a multiple of 16 (TIFF's rule), got {tile}")
    if levels is not None and levels < 1:
        raise OutputError(f"{path}: levels must be at least 1 (or None for automatic), got {levels}")
    if not path.name.lower().endswith(GEO_SUFFIXES):
        raise OutputError(f"{path}: a tiled pyramid is written as .ome.tif, .tif or .tiff; change the suffix")
    return h, w


def _tiles(size: tuple[int, int], tile: int) -> int:
    return -(-size[0] // tile) * -(-size[1] // tile)


def estimate_bytes(sizes: list[tuple[int, int]], channels: int, dtype: np.dtype, *, copy: bool) -> int:
    """Uncompressed bytes of all levels, plus what is written beside them meanwhile: the temporary
    copies of levels 1.. (a TIFF), or a whole intermediate file (``copy``: a COG)."""
    per_level = [h * w * channels * dtype.itemsize for h, w in sizes]
    return sum(per_level) + (sum(per_level) if copy else sum(per_level[1:]))


def _check_space(
    path: Path,
    sizes: list[tuple[int, int]],
    channels: int,
    dtype: np.dtype,
    *,
    copy: bool,
    folder: Path | None = None,
) -> None:
    folder = folder or path.parent
    need = estimate_bytes(sizes, channels, dtype, copy=copy)
    free = shutil.disk_usage(folder).free
    if need > free:
        h, w = sizes[0]
        raise OutputError(
            f"{path}: a {w}x{h} image of {channels} x {dtype} needs up to {need / 1e9:.1f} GB "
            f"(uncompressed, with its levels), and {folder} has {free / 1e9:.1f} GB free; "
            "free some space or write it elsewhere"
        )


class _Progress:
    def __init__(self, callback: Progress | None, total: int) -> None:
        self.callback, self.total, self.done = callback, total, 0

    def add(self, count: int) -> None:
        self.done += count
        if self.callback is not None:
            self.callback(self.done, self.total)


def _level0_rows(
    shape: tuple[int, int],
    dtype: np.dtype,
    channels: int,
    tile: int,
    tile_fn: TileFn,
    executor: Executor | None,
) -> Iterator[tuple[int, list[np.ndarray]]]:
    """``(y0, tiles)`` per row of tiles of level 0, each tile checked."""
    h, w = shape
    mapper: Callable[[TileFn, Iterable[Window]], Iterable[np.ndarray]] = (
        map if executor is None else executor.map
    )
    for y0 in range(0, h, tile):
        y1 = min(y0 + tile, h)
        windows = [(y0, y1, x0, min(x0 + tile, w)) for x0 in range(0, w, tile)]
        tiles = list(mapper(tile_fn, windows))
        yield y0, [_checked(t, win, dtype, channels) for t, win in zip(tiles, windows, strict=True)]


def _checked(pixels: Any, window: Window, dtype: np.dtype, channels: int) -> np.ndarray:
    y0, y1, x0, x1 = window
    data = np.asarray(pixels)
    if channels == 1 and data.ndim == 3 and data.shape[2] == 1:
        data = data[..., 0]
    want = (y1 - y0, x1 - x0) if channels == 1 else (y1 - y0, x1 - x0, channels)
    if data.shape != want:
        raise OutputError(f"tile_fn gave shape {data.shape} for the window {window}; expected {want}")
    if data.dtype != dtype:
        if not np.can_cast(data.dtype, dtype, casting="same_kind"):
            raise OutputError(f"tile_fn gave {data.dtype} pixels for the window {window}; expected {dtype}")
        data = data.astype(dtype)
    return data


def _stored(tile: np.ndarray, channels: int) -> np.ndarray:
    """BGR(A) -> RGB(A), as the TIFF stores it."""
    if channels in (3, 4):
        return np.concatenate([tile[..., 2::-1], tile[..., 3:]], axis=2)
    return tile


class _Scratch:
    """Levels 1.. in anonymous temporary files beside the output, filled by one pass over level 0."""

    def __init__(self, folder: Path, sizes: list[tuple[int, int]], dtype: np.dtype, channels: int) -> None:
        self.sizes, self.dtype, self.channels = sizes, dtype, channels
        self.files: list[IO[bytes]] = []
        self._halvers: list[Halver] = []
        for k in range(1, len(sizes)):
            self.files.append(tempfile.TemporaryFile(prefix=".ahfd-level-", dir=folder))  # noqa: SIM115
            self._halvers.append(Halver(*sizes[k - 1]))

    def push(self, band: np.ndarray) -> None:
        """Rows of level 0, in order: cascaded into every coarser level."""
        rows = band
        for halver, f in zip(self._halvers, self.files, strict=True):
            rows = halver.push(rows)
            if len(rows) == 0:
                return
            f.write(np.ascontiguousarray(rows).tobytes())

    def bands(self, level: int, rows: int) -> Iterator[tuple[int, np.ndarray]]:
        """``(y0, band)`` of ``rows`` rows of ``level`` (>= 1), top to bottom."""
        f = self.files[level - 1]
        f.flush()
        h, w = self.sizes[level]
        row_bytes = w * self.channels * self.dtype.itemsize
        for y0 in range(0, h, rows):
            n = min(rows, h - y0)
            data = os.pread(f.fileno(), n * row_bytes, y0 * row_bytes)
            band = np.frombuffer(data, self.dtype).reshape(
                n, w, *([self.channels] if self.channels > 1 else [])
            )
            yield y0, band

    def close(self) -> None:
        for f in self.files:
            f.close()


def _split(band: np.ndarray, tile: int) -> list[np.ndarray]:
    return [band[:, x0 : x0 + tile] for x0 in range(0, band.shape[1], tile)]


def _tifffile_options(
    width: int, dtype: np.dtype, channels: int, tile: int, executor: Executor | None
) -> dict[str, Any]:
    """tifffile's ``write`` options of every level: tiles, deflate, photometric, threads, buffer."""
    from .tiff import DEFLATE_LEVEL

    workers = getattr(executor, "_max_workers", 1) if executor is not None else 1
    options: dict[str, Any] = {
        "tile": (tile, tile),
        "compression": "zlib",
        "compressionargs": {"level": DEFLATE_LEVEL},
        "predictor": dtype.kind in "ui",
        "photometric": "rgb" if channels in (3, 4) else "minisblack",
        "extrasamples": ("unassalpha",) if channels == 4 else None,
        "maxworkers": max(1, int(workers)),
        # tifffile gathers this many bytes of tiles before compressing them: one row of tiles
        "buffersize": max(tile * width * channels * dtype.itemsize, 2**20),
    }
    if channels not in (1, 3, 4):
        options["planarconfig"] = "contig"
    return options


def _first_page(meta: ImageMeta, channels: int, ome: bool) -> dict[str, Any]:
    """Level 0's own options: OME-XML (pixel size) or the resolution tags."""
    from .tiff import _ome_metadata, _resolution

    if not ome:
        return {"metadata": None, **_resolution(meta)}
    metadata = _ome_metadata(meta, channels)
    if channels not in (1, 3, 4):
        metadata["axes"] = "YXS"
    return {"metadata": metadata}


def _write_tifffile(
    tmp: Path,
    sizes: list[tuple[int, int]],
    dtype: np.dtype,
    channels: int,
    rows: Iterator[tuple[int, list[np.ndarray]]],
    meta: ImageMeta,
    tile: int,
    counter: _Progress,
    name: str,
    executor: Executor | None,
) -> None:
    import tifffile

    ome = name.endswith(OME_SUFFIXES)
    options = _tifffile_options(sizes[0][1], dtype, channels, tile, executor)
    scratch = _Scratch(tmp.parent, sizes, dtype, channels)

    def shape_of(k: int) -> tuple[int, ...]:
        return (*sizes[k], channels) if channels > 1 else sizes[k]

    # tifffile stops pulling after the level's last tile: all work of a row comes before its tiles.
    def level0() -> Iterator[np.ndarray]:
        for _, tiles in rows:
            if len(sizes) > 1:
                scratch.push(np.concatenate(tiles, axis=1))
            counter.add(len(tiles))
            for t in tiles:
                yield _stored(t, channels)

    def coarser(k: int) -> Iterator[np.ndarray]:
        for _, band in scratch.bands(k, tile):
            tiles = _split(band, tile)
            counter.add(len(tiles))
            for t in tiles:
                yield _stored(t, channels)

    try:
        with tifffile.TiffWriter(tmp, bigtiff=True, ome=ome) as tw:
            first = _first_page(meta, channels, ome)
            tw.write(level0(), shape=shape_of(0), dtype=dtype, subifds=len(sizes) - 1, **first, **options)
            for k in range(1, len(sizes)):
                tw.write(coarser(k), shape=shape_of(k), dtype=dtype, subfiletype=1, metadata=None, **options)
    finally:
        scratch.close()
