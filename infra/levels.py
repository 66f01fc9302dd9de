"""The :class:`Pyramid` protocol and what its backends share: checks, level geometry, built levels.

Each backend (:mod:`infra.tiff_pyramid`, :mod:`infra.geotiff_pyramid`, the in-memory
:func:`infra.pyramid.array_pyramid`) reads the levels its file has; what they share is here: the
window and level checks with one error family, ``level_to_full`` and ``level_for`` from the
levels' sizes (``cv2.resize``'s convention, :func:`infra.meta.scale_matrix`), and the coarser
levels a file lacks, built on first use by streaming row bands through :class:`infra.halve.Halver`.
"""

from __future__ import annotations

import os
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import IO, Protocol, runtime_checkable

import numpy as np

from ahfd.errors import AHFDError, InvalidImageError

from .errors import MissingExtraError
from .halve import Halver, halve, level_sizes
from .meta import ImageMeta, scale_matrix

__all__ = [
    "MIN_SIDE",
    "FilePyramid",
    "Pyramid",
    "array_pyramid",
    "ceil_div",
    "codec_error",
    "whole_or_refuse",
]

#: Coarser levels are added (built or in memory) while their smaller side stays at least this.
MIN_SIDE = 256
#: Built levels up to this size stay in memory; larger ones go to a temporary file.
IN_MEMORY_BYTES = 64 * 2**20
#: Row bands of about this size stream through the level builder.
BAND_BYTES = 32 * 2**20
#: Files whose layout the windowed reader does not handle (an orientation tag, volumes) are
#: decoded whole up to this many pixels, refused above.
WHOLE_READ_PIXELS = 2**27

Window = tuple[int, int, int, int]


@runtime_checkable
class Pyramid(Protocol):
    """An image's resolution levels, read window by window.

    Attributes
    ----------
    path : Path or None
        The file (None: in memory).
    meta : ImageMeta
        Level 0's pixel size and georeference (:meth:`ImageMeta.scaled` gives a level's).
    levels : tuple of (int, int)
        ``(height, width)`` per level, 0 = full resolution, each about half the one before.
    dtype : numpy.dtype
    channels : int
        1: reads give ``(h, w)``; else ``(h, w, C)``, 3/4 channels BGR(A).
    """

    path: Path | None
    meta: ImageMeta
    levels: tuple[tuple[int, int], ...]
    dtype: np.dtype
    channels: int

    def read(self, level: int = 0, window: Window | None = None) -> np.ndarray:
        """Pixels of ``window = (y0, y1, x0, x1)`` of ``level`` (clipped to it; None: all of it)."""
        ...

    def level_to_full(self, level: int) -> np.ndarray:
        """``(3, 3)`` float64: a pixel centre of ``level`` -> level 0's (OpenCV's convention)."""
        ...

    def level_for(self, max_pixels: float) -> int:
        """The finest level with at most ``max_pixels`` pixels (the coarsest when none has)."""
        ...

    def close(self) -> None:
        """Release the file and any temporary storage."""
        ...

    def __enter__(self) -> Pyramid: ...

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None: ...


class _Levels:
    """What every pyramid shares: checks, the level geometry, the context manager.

    Subclasses set the attributes and implement ``_read(level, y0, y1, x0, x1)``.
    """

    path: Path | None
    meta: ImageMeta
    levels: tuple[tuple[int, int], ...]
    dtype: np.dtype
    channels: int

    @property
    def _name(self) -> str:
        return str(self.path) if self.path is not None else "the in-memory image"

    def _sizes(self) -> str:
        return ", ".join(f"{k}: {w}x{h}" for k, (h, w) in enumerate(self.levels))

    def _check_level(self, level: int) -> None:
        if not isinstance(level, (int, np.integer)) or not 0 <= level < len(self.levels):
            raise InvalidImageError(
                f"{self._name}: level {level} asked for, it has {len(self.levels)} "
                f"({self._sizes()}); choose one"
            )

    def read(self, level: int = 0, window: Window | None = None) -> np.ndarray:
        """Pixels of ``window`` of ``level``, decoding only the tiles or strips it touches.

        Parameters
        ----------
        level : int
            0 = full resolution.
        window : (y0, y1, x0, x1) or None
            In that level's pixels, end-exclusive, clipped to the level; None: the whole level.

        Returns
        -------
        ndarray
            ``(y1 - y0, x1 - x0)`` or ``(y1 - y0, x1 - x0, C)``, :attr:`dtype`, C-contiguous.

        Raises
        ------
        InvalidImageError
            Naming the file: a level it has not (listed), a window empty or outside the level.
        """
        self._check_level(level)
        h, w = self.levels[level]
        if window is None:
            return self._read(level, 0, h, 0, w)
        try:
            y0, y1, x0, x1 = (int(v) for v in window)
        except (TypeError, ValueError):
            raise InvalidImageError(
                f"{self._name}: a window is four integers (y0, y1, x0, x1), got {window!r}"
            ) from None
        cy0, cy1, cx0, cx1 = max(y0, 0), min(y1, h), max(x0, 0), min(x1, w)
        if cy1 <= cy0 or cx1 <= cx0:
            raise InvalidImageError(
                f"{self._name}: window (y0, y1, x0, x1) = {(y0, y1, x0, x1)} is empty or outside "
                f"level {level} ({w}x{h}); give rows within 0..{h} and columns within 0..{w}"
            )
        return self._read(level, cy0, cy1, cx0, cx1)

    def _read(self, level: int, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        raise NotImplementedError

    def level_to_full(self, level: int) -> np.ndarray:
        """``(3, 3)`` float64 from ``level``'s pixel centres to level 0's: :func:`scale_matrix` of the
        sizes' ratio (``cv2.resize``'s convention, exact for the levels' own sizes)."""
        self._check_level(level)
        (h0, w0), (h, w) = self.levels[0], self.levels[level]
        return scale_matrix(w / w0, h / h0)

    def level_for(self, max_pixels: float) -> int:
        """The finest level with at most ``max_pixels`` pixels; the coarsest when none fits."""
        for k, (h, w) in enumerate(self.levels):
            if h * w <= max_pixels:
                return k
        return len(self.levels) - 1

    def close(self) -> None:
        """Release the file and temporary storage (reads fail afterwards)."""

    def __enter__(self) -> _Levels:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"<{type(self).__name__} {self._name}: {self._sizes()}, {self.dtype}, {self.channels} channel(s)>"
        )


def _channels(shape: tuple[int, ...]) -> int:
    return 1 if len(shape) == 2 else int(shape[2])


class _ArrayPyramid(_Levels):
    """Levels held as arrays: level 0 given, the others by :func:`infra.halve.halve`."""

    def __init__(self, arrays: list[np.ndarray], meta: ImageMeta, path: Path | None) -> None:
        self._arrays = arrays
        self.path, self.meta = path, meta
        self.levels = tuple((int(a.shape[0]), int(a.shape[1])) for a in arrays)
        self.dtype, self.channels = arrays[0].dtype, _channels(arrays[0].shape)

    def _read(self, level: int, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        return np.ascontiguousarray(self._arrays[level][y0:y1, x0:x1])


def array_pyramid(
    image: np.ndarray, meta: ImageMeta | None = None, min_side: int = MIN_SIDE, *, path: Path | None = None
) -> Pyramid:
    """An in-memory pyramid of ``image``, for small images and tests.

    Parameters
    ----------
    image : ndarray
        ``(H, W)`` or ``(H, W, C)``, level 0 (held, not copied).
    meta : ImageMeta, optional
        Level 0's metadata.
    min_side : int
        Coarser levels (``cv2.resize`` ``INTER_AREA`` to ``((w + 1) // 2, (h + 1) // 2)``) are added
        while their smaller side stays at least ``min_side``.
    path : Path, optional
        The file it was decoded from, for messages.
    """
    if image.ndim not in (2, 3) or 0 in image.shape:
        raise InvalidImageError(
            f"a pyramid's image is (H, W) or (H, W, C), not empty; got shape {image.shape}"
        )
    arrays = [image]
    for _ in level_sizes(image.shape[0], image.shape[1], min_side=min_side)[1:]:
        arrays.append(halve(arrays[-1]))
    return _ArrayPyramid(arrays, meta or ImageMeta(), path)


class _Built:
    """Coarser levels than a file has, built in one streaming pass on first use (thread-safe).

    Each level is in memory when at most :data:`IN_MEMORY_BYTES`, else in an anonymous temporary
    file (row-major, read back by rows), removed on :meth:`close`.
    """

    def __init__(
        self,
        source: Callable[[int, int], np.ndarray],
        base: tuple[int, int],
        sizes: list[tuple[int, int]],
        dtype: np.dtype,
        channels: int,
        band_rows: int,
    ) -> None:
        self._source, self._base, self.sizes = source, base, sizes
        self._dtype, self._channels, self._band = dtype, channels, band_rows
        self._lock = threading.Lock()
        self._stores: list[np.ndarray | IO[bytes]] | None = None

    def _row_bytes(self, w: int) -> int:
        return w * self._channels * self._dtype.itemsize

    def _build(self) -> list[np.ndarray | IO[bytes]]:
        stores: list[np.ndarray | IO[bytes]] = []
        for h, w in self.sizes:
            if h * self._row_bytes(w) <= IN_MEMORY_BYTES:
                stores.append(np.empty((h, w, self._channels), self._dtype))
            else:
                stores.append(tempfile.TemporaryFile(prefix="ahfd-level-"))  # noqa: SIM115 (closed by close())
        halvers, filled = [], [0] * len(self.sizes)
        size = self._base
        for h, w in self.sizes:
            halvers.append(Halver(*size))
            size = (h, w)
        try:
            for y in range(0, self._base[0], self._band):
                rows = self._source(y, min(y + self._band, self._base[0]))
                for k, halver in enumerate(halvers):
                    rows = halver.push(rows)
                    if len(rows) == 0:
                        break
                    store = stores[k]
                    if isinstance(store, np.ndarray):
                        store[filled[k] : filled[k] + len(rows)] = rows.reshape(len(rows), rows.shape[1], -1)
                    else:
                        store.write(np.ascontiguousarray(rows).tobytes())
                    filled[k] += len(rows)
        except BaseException:
            _close_stores(stores)
            raise
        for store in stores:
            if not isinstance(store, np.ndarray):
                store.flush()  # read back with os.pread, past Python's buffer
        return stores

    def read(self, k: int, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        with self._lock:
            if self._stores is None:
                self._stores = self._build()
            stores = self._stores
        w = self.sizes[k][1]
        store = stores[k]
        if isinstance(store, np.ndarray):
            out = store[y0:y1, x0:x1]
        else:
            rb = self._row_bytes(w)
            data = os.pread(store.fileno(), (y1 - y0) * rb, y0 * rb)
            out = np.frombuffer(data, self._dtype).reshape(y1 - y0, w, self._channels)[:, x0:x1]
        out = out[..., 0] if self._channels == 1 else out
        return np.ascontiguousarray(out)

    def close(self) -> None:
        with self._lock:
            if self._stores is not None:
                _close_stores(self._stores)
            self._stores = None


def _close_stores(stores: list[np.ndarray | IO[bytes]]) -> None:
    for store in stores:
        if not isinstance(store, np.ndarray):
            store.close()


class FilePyramid(_Levels):
    """A file's own levels (``_read_file``) and, below the coarsest, levels built by streaming."""

    _file_levels: int
    _built: _Built | None = None

    def _extend(self, file_levels: list[tuple[int, int]], block_rows: int) -> None:
        """Set :attr:`levels`: the file's, then built ones while the smaller side stays >= MIN_SIDE."""
        self._file_levels = len(file_levels)
        more = level_sizes(*file_levels[-1], min_side=MIN_SIDE)[1:]
        self.levels = tuple(file_levels) + tuple(more)
        if more:
            coarsest = self._file_levels - 1
            h, w = file_levels[-1]
            row_bytes = w * self.channels * self.dtype.itemsize
            band = max(2, BAND_BYTES // max(row_bytes, 1))
            band = max(block_rows, band // block_rows * block_rows) if block_rows > 0 else band
            band += band % 2
            self._built = _Built(
                lambda a, b: self._read_file(coarsest, a, b, 0, w),
                (h, w),
                more,
                self.dtype,
                self.channels,
                band,
            )

    def _read(self, level: int, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        if level < self._file_levels:
            return self._read_file(level, y0, y1, x0, x1)
        assert self._built is not None
        return self._built.read(level - self._file_levels, y0, y1, x0, x1)

    def _read_file(self, level: int, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        raise NotImplementedError

    def close(self) -> None:
        if self._built is not None:
            self._built.close()


def whole_or_refuse(path: Path, series: int, pixels: int, why: str) -> Pyramid:
    """A file the windowed readers do not handle: decoded whole when small, refused when large."""
    from .raster import read_raster

    if pixels > WHOLE_READ_PIXELS:
        raise InvalidImageError(
            f"{path}: {why}, which windowed reading does not handle, and at {pixels / 1e6:.0f} MP it is "
            "too large to decode whole; re-export it as a tiled (pyramidal) TIFF"
        )
    raster = read_raster(path, series=series)
    return array_pyramid(raster.pixels, raster.meta, path=path)


def codec_error(path: Path, exc: Exception) -> AHFDError:
    """The error for a segment tifffile could not decode: a missing codec or a corrupt file."""
    text = str(exc)
    if "imagecodecs" in text:
        codec = text.split(" requires", 1)[0].strip("<>").split(":")[0]
        return MissingExtraError(
            f"{path}: reading its {codec} compression needs imagecodecs, which is not installed: "
            "pip install 'ahfd[tiff]'"
        )
    return InvalidImageError(f"{path}: a tile or strip cannot be decoded ({exc}); re-export it")


def ceil_div(a: int, b: int) -> int:
    """``ceil(a / b)`` for positive integers."""
    return -(-a // b)
