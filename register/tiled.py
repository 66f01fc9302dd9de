"""The moving image warped tile by tile: a tile function for ``infra.tiled_writer.write_tiled``.

:func:`warp_tiled` returns a :class:`TileWarp`, a picklable callable: given a window
``(y0, y1, x0, x1)`` of the output grid it reads only the window of the moving image's level 0
that the window's source points reach, and resamples it exactly as :meth:`Transform.warp`
does the whole image (bilinear, zero outside; the same inverse grid for a local model), so
that the tiles put together equal the in-memory warp (within one grey level: OpenCV's fixed-point
interpolation weights). Memory is one tile and its source window at a time.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from concurrent.futures import Executor
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from infra.meta import ImageMeta
from infra.pyramid import Pyramid
from infra.tiled_writer import write_tiled

from .errors import RegisterError
from .geometry import transform_points
from .transform import IMAGE_DTYPES, Transform
from .warp import grid_step, remap_maps

__all__ = [
    "TileWarp",
    "Window",
    "translation",
    "warp_tiled",
    "warp_window",
    "window_transform",
    "write_warped",
]

#: A window of an image: (y0, y1, x0, x1), pixels, ends excluded (``infra.pyramid``'s order).
Window = tuple[int, int, int, int]
#: Pixels read beyond the source points' bounding box on each side (bilinear needs one).
_PAD = 2
#: Channels resampled by one OpenCV call (its documented limit).
_CHANNELS = 4


def translation(dx: float, dy: float) -> np.ndarray:
    """The 3x3 matrix ``p -> p + (dx, dy)``."""
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def window_transform(transform: Transform, offset: tuple[int, int], size: tuple[int, int]) -> Transform:
    """``transform`` with its moving frame a window of the moving image: pixel ``p`` of the window
    is moving pixel ``p + offset`` (``offset`` = (x0, y0), ``size`` = the window's (height, width)).

    Exact: the matrix becomes ``matrix @ translation(offset)``, a local model follows it
    (:meth:`register.warp.LocalWarp.rescaled` with a pure shift).
    """
    shift = translation(float(offset[0]), float(offset[1]))
    if transform.local is None:
        return Transform(transform.matrix @ shift, transform.model, transform.fixed_size, size)
    if transform.inverted:
        raise RegisterError("an inverted local transform cannot be windowed; warp with the forward one")
    local = transform.local.rescaled(np.linalg.inv(shift), np.eye(3))
    return Transform(local.matrix, transform.model, transform.fixed_size, size, local)


@dataclass(frozen=True, eq=False)
class TileWarp:
    """The tile function of :func:`warp_tiled`: ``tile_warp(window)`` is that window of the warped image.

    Picklable when ``moving`` is (it holds the pyramid, the transform and, for a local model,
    the inverse grid of the whole output, about 1e5 points).

    Attributes
    ----------
    moving : Pyramid
        The moving image; only level 0 is read, a window at a time.
    transform : Transform
        Moving level 0 -> fixed level 0.
    out_shape : (int, int)
        (height, width) of the whole output.
    out_to_fixed : (3, 3) float64
        Output pixel ``p`` shows the fixed-frame point ``out_to_fixed @ p``.
    tile : int
        A window larger than this a side is computed in blocks of this side (bounds the maps).
    grid, step :
        For a local model, the moving (x, y) of the output grid every ``step`` pixels
        (:meth:`Transform.source_grid`, the grid :meth:`Transform.warp` samples); else None, 0.
    """

    moving: Pyramid
    transform: Transform
    out_shape: tuple[int, int]
    out_to_fixed: np.ndarray
    tile: int
    grid: np.ndarray | None = field(default=None, repr=False)
    step: int = 0

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(self.moving.dtype)

    def __call__(self, window: Window) -> np.ndarray:
        """The warped image's pixels in ``window`` = (y0, y1, x0, x1) of the output, clipped to it.

        Returns
        -------
        (h, w) or (h, w, C) ndarray
            The moving image's dtype and channels; zero where the moving image does not reach.
        """
        y0, y1, x0, x1 = _clip(window, self.out_shape)
        channels = self.moving.channels
        out = np.zeros((y1 - y0, x1 - x0, *((channels,) if channels > 1 else ())), self.dtype)
        for by in range(y0, y1, self.tile):
            for bx in range(x0, x1, self.tile):
                rows, cols = (by, min(y1, by + self.tile)), (bx, min(x1, bx + self.tile))
                out[rows[0] - y0 : rows[1] - y0, cols[0] - x0 : cols[1] - x0] = self._block(rows, cols)
        return out

    def _block(self, rows: tuple[int, int], cols: tuple[int, int]) -> np.ndarray:
        if self.grid is None:
            return warp_window(self.moving, self.transform, (*rows, *cols), self.out_to_fixed)
        return _remap_grid(self.moving, self.grid, self.step, (rows, cols), self.transform.moving_size)


def warp_tiled(
    moving: Pyramid,
    transform: Transform,
    out_shape: tuple[int, int] | None = None,
    tile: int = 512,
    out_to_fixed: np.ndarray | None = None,
) -> TileWarp:
    """The tile function of the moving image warped onto the fixed grid, for ``write_tiled``.

    Parameters
    ----------
    moving : Pyramid
        The moving image (``infra.pyramid``); its level 0 must be ``transform.moving_size``.
    transform : Transform
        Moving -> fixed, level 0 of both (:func:`register.pyramid.register_pyramid`'s).
    out_shape : (int, int), optional
        (height, width) of the output; default ``transform.fixed_size``.
    tile : int
        Largest block computed at once, pixels a side.
    out_to_fixed : (3, 3), optional
        Output pixel ``p`` shows the fixed-frame point ``out_to_fixed @ p`` (default: the identity).

    Returns
    -------
    TileWarp
        ``tile_warp((y0, y1, x0, x1))`` equals ``transform.warp(whole_moving, out_shape,
        out_to_fixed)[y0:y1, x0:x1]`` within one grey level.

    Raises
    ------
    RegisterError
        When the pyramid's level 0 is not the transform's moving size, its dtype is not one
        :meth:`Transform.warp` keeps, or ``tile`` is not positive.
    """
    if tuple(moving.levels[0]) != tuple(transform.moving_size):
        raise RegisterError(
            f"the moving image is {moving.levels[0][0]} x {moving.levels[0][1]} px at level 0 but the "
            f"transform was found for {transform.moving_size[0]} x {transform.moving_size[1]}; "
            "give the transform of this image (register_pyramid's, or rescaled_to its size)"
        )
    if np.dtype(moving.dtype) not in [np.dtype(d) for d in IMAGE_DTYPES]:
        names = ", ".join(np.dtype(d).name for d in IMAGE_DTYPES)
        raise RegisterError(f"moving image of dtype {moving.dtype}: convert it to one of {names}")
    if not isinstance(tile, int) or tile < 1:
        raise RegisterError(f"tile={tile!r}: give a positive number of pixels, e.g. 512")
    shape = tuple(transform.fixed_size if out_shape is None else out_shape)
    to_fixed = np.eye(3) if out_to_fixed is None else np.asarray(out_to_fixed, np.float64)
    h, w = int(shape[0]), int(shape[1])
    if transform.local is None:
        return TileWarp(moving, transform, (h, w), to_fixed, tile)
    step = grid_step((h, w))
    grid = transform.source_grid((h, w), step, None if out_to_fixed is None else to_fixed)
    return TileWarp(moving, transform, (h, w), to_fixed, tile, grid, step)


def warp_window(
    moving: Pyramid,
    transform: Transform,
    window: Window,
    out_to_fixed: np.ndarray | None = None,
    lock: AbstractContextManager[Any] | None = None,
    step: int | None = None,
) -> np.ndarray:
    """One window of the warped image, computed on its own: a patch, or a tile of a global warp.

    Reads the moving image's level-0 window that the output window's source points reach and
    resamples it as :meth:`Transform.warp` does (the tile origin and the window offset folded
    in). Through a global model this is :meth:`Transform.warp` of the whole image within one grey
    level; through a local model the inverse grid is the window's own, every
    :func:`register.warp.grid_step` pixels of the window (within about 0.01 px of the whole one's).

    Parameters
    ----------
    moving : Pyramid
    transform : Transform
        Moving level 0 -> fixed level 0.
    window : (y0, y1, x0, x1)
        Output pixels; the output pixel ``p`` shows the fixed point ``out_to_fixed @ p``.
    out_to_fixed : (3, 3), optional
        Default the identity.
    lock : context manager, optional
        Held while reading (for a reader that is not thread-safe).
    step : int, optional
        Spacing of a local model's inverse grid over the window (default
        :func:`register.warp.grid_step`'s, as :meth:`Transform.warp`).

    Returns
    -------
    (h, w) or (h, w, C) ndarray
        The moving image's dtype; zero where it does not reach.
    """
    y0, y1, x0, x1 = (int(v) for v in window)
    h, w = y1 - y0, x1 - x0
    channels = moving.channels
    empty = np.zeros((h, w, *((channels,) if channels > 1 else ())), np.dtype(moving.dtype))
    origin = (np.eye(3) if out_to_fixed is None else np.asarray(out_to_fixed, np.float64)) @ translation(
        x0, y0
    )
    if transform.local is not None:
        step = step or grid_step((h, w))
        grid = transform.source_grid((h, w), step, origin)
        return _remap_grid(moving, grid, step, ((0, h), (0, w)), transform.moving_size, lock).reshape(
            empty.shape
        )
    box = _source_box(transform, origin, (h, w), transform.moving_size)
    if box is None:
        return empty
    with lock or contextlib.nullcontext():
        src = moving.read(0, box)
    t = window_transform(transform, (box[2], box[0]), src.shape[:2])
    return t.warp(src, (h, w), origin).reshape(empty.shape)


def write_warped(
    path: str | Path,
    moving: Pyramid,
    transform: Transform,
    meta: ImageMeta,
    *,
    tile: int = 512,
    levels: int | None = None,
    progress: Callable[..., Any] | None = None,
    executor: Executor | None = None,
) -> None:
    """The moving image warped onto the fixed grid, written tile by tile as a tiled pyramidal file.

    A thin front of :func:`warp_tiled` and ``infra.tiled_writer.write_tiled``; ``meta`` is the
    fixed image's (the output lies on its grid). ``executor`` runs the tiles (threads, or Dask
    through ``infra.cluster.tile_executor``); None: in this thread.
    """
    tiles = warp_tiled(moving, transform, tile=tile)
    write_tiled(
        Path(path),
        tiles.out_shape,
        tiles.dtype,
        moving.channels,
        tiles,
        meta,
        tile=tile,
        levels=levels,
        progress=progress,
        executor=executor,
    )


# ---------------------------------------------------------------------- helpers


def _clip(window: Window, shape: tuple[int, int]) -> Window:
    y0, y1, x0, x1 = (int(v) for v in window)
    h, w = shape
    y0, y1, x0, x1 = max(0, y0), min(h, y1), max(0, x0), min(w, x1)
    return y0, max(y0, y1), x0, max(x0, x1)


def _source_box(
    transform: Transform, origin: np.ndarray, size: tuple[int, int], moving_size: tuple[int, int]
) -> Window | None:
    """The window of the moving image that a block of ``size`` (output pixel ``p`` at the fixed point
    ``origin @ p``) reaches through a global ``transform``, padded and clipped; None when outside.

    The block's border is sampled every 16 px: a homography maps straight lines to straight lines,
    so the border's image bounds the block's; a border point beyond the horizon (w <= 0) reaches
    the whole moving image.
    """
    h, w = size
    xs = np.unique(np.r_[np.arange(0, w, 16), w - 1]).astype(np.float64)
    ys = np.unique(np.r_[np.arange(0, h, 16), h - 1]).astype(np.float64)
    border = np.concatenate(
        [
            np.c_[xs, np.zeros_like(xs)],
            np.c_[xs, np.full_like(xs, h - 1)],
            np.c_[np.zeros_like(ys), ys],
            np.c_[np.full_like(ys, w - 1), ys],
        ]
    )
    back = np.linalg.inv(transform.matrix) @ origin
    homogeneous = np.c_[border, np.ones(len(border))] @ back.T
    mh, mw = moving_size
    if np.any(homogeneous[:, 2] <= 1e-12):
        return 0, mh, 0, mw
    src = transform_points(back, border)
    x0, y0 = np.floor(src.min(0)).astype(int) - _PAD
    x1, y1 = np.ceil(src.max(0)).astype(int) + _PAD + 1
    x0, y0, x1, y1 = max(0, x0), max(0, y0), min(mw, x1), min(mh, y1)
    if x1 <= x0 or y1 <= y0:
        return None
    return int(y0), int(y1), int(x0), int(x1)


def _remap_grid(
    moving: Pyramid,
    grid: np.ndarray,
    step: int,
    block: tuple[tuple[int, int], tuple[int, int]],
    moving_size: tuple[int, int],
    lock: AbstractContextManager[Any] | None = None,
) -> np.ndarray:
    """The output pixels ``block`` = (rows, cols) resampled from the moving image's level 0 where
    ``grid`` (moving (x, y) every ``step`` output pixels, from the grid's origin) says, as
    :func:`register.transform.remap_tiles` does: only the window the maps reach is read."""
    rows, cols = block
    shape = (rows[1] - rows[0], cols[1] - cols[0], *((moving.channels,) if moving.channels > 1 else ()))
    map_x, map_y = remap_maps(grid, step, rows, cols)
    mh, mw = moving_size
    inside = (map_x > -1) & (map_x < mw) & (map_y > -1) & (map_y < mh)
    if not inside.any():
        return np.zeros(shape, np.dtype(moving.dtype))
    box = (
        max(0, int(np.floor(map_y[inside].min())) - 1),
        min(mh, int(np.ceil(map_y[inside].max())) + _PAD),
        max(0, int(np.floor(map_x[inside].min())) - 1),
        min(mw, int(np.ceil(map_x[inside].max())) + _PAD),
    )
    with lock or contextlib.nullcontext():
        src = moving.read(0, box)
    if src.dtype == np.float64:
        src = src.astype(np.float32)
    out = _remap(src, map_x - np.float32(box[2]), map_y - np.float32(box[0]))
    return out.reshape(shape).astype(moving.dtype, copy=False)


def _remap(src: np.ndarray, map_x: np.ndarray, map_y: np.ndarray) -> np.ndarray:
    """``cv2.remap`` bilinear, zero outside, at most :data:`_CHANNELS` channels per call."""

    def one(part: np.ndarray) -> np.ndarray:
        return cv2.remap(part, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    if src.ndim == 2 or src.shape[2] <= _CHANNELS:
        return one(np.ascontiguousarray(src))
    parts = [
        one(np.ascontiguousarray(src[:, :, c : c + _CHANNELS])) for c in range(0, src.shape[2], _CHANNELS)
    ]
    return np.concatenate([p if p.ndim == 3 else p[:, :, None] for p in parts], axis=2)
