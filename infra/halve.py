"""Pyramid levels by halving, whole or streamed in row bands: ``cv2.resize``'s ``INTER_AREA``.

A level is its finer level resized to ``((w + 1) // 2, (h + 1) // 2)`` with ``INTER_AREA``; pixel
centres relate by :func:`infra.meta.scale_matrix` of the sizes' ratio, exactly. :class:`Halver`
makes the same level from row bands pushed in order, never holding the finer level: identical to
``cv2.resize`` when both sides are even (each output pixel is a 2 x 2 mean), within one grey level
otherwise (the same area weights in float32, rounded to nearest).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = ["CV_RESIZE_DTYPES", "Halver", "halve", "halved_size", "level_sizes"]

#: Dtypes ``cv2.resize`` resamples; others go through the float path.
CV_RESIZE_DTYPES = ("uint8", "uint16", "int16", "float32", "float64")
#: Rows of the float path's horizontal pass at a time (bounds its float32 buffer).
_CHUNK_ROWS = 32


def halved_size(h: int, w: int) -> tuple[int, int]:
    """``(h, w)`` of the level below ``(h, w)``: ``((h + 1) // 2, (w + 1) // 2)``."""
    return (h + 1) // 2, (w + 1) // 2


def level_sizes(h: int, w: int, *, min_side: int = 1, max_side: int | None = None) -> list[tuple[int, int]]:
    """``(h, w)`` of level 0 and the halved levels below it.

    Parameters
    ----------
    h, w : int
        Level 0's size.
    min_side : int
        A level is added only while its smaller side stays at least ``min_side``.
    max_side : int, optional
        Stop once a level's larger side is at most ``max_side``.
    """
    sizes = [(h, w)]
    while max_side is None or max(sizes[-1]) > max_side:
        smaller = halved_size(*sizes[-1])
        if smaller == sizes[-1] or min(smaller) < min_side:
            break
        sizes.append(smaller)
    return sizes


def halve(image: np.ndarray) -> np.ndarray:
    """``image`` resized to ``((w + 1) // 2, (h + 1) // 2)`` by ``INTER_AREA`` (any dtype, channels)."""
    h, w = image.shape[:2]
    nh, nw = halved_size(h, w)
    if image.dtype.name in CV_RESIZE_DTYPES and (image.ndim == 2 or image.shape[2] <= 4):
        out = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA)
        return out.reshape(nh, nw, *image.shape[2:])
    halver = Halver(h, w)
    return halver.push(image)


def _area_table(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices and weights ``(n_out, 3)`` of ``INTER_AREA`` from ``n_in`` to ``n_out <= n_in`` samples.

    Output ``i`` averages the input over ``[i s, (i + 1) s)``, ``s = n_in / n_out`` (at most 2 here, so
    at most 3 input samples), each weighted by its overlap.
    """
    s = n_in / n_out
    start = np.arange(n_out, dtype=np.float64) * s
    first = np.floor(start).astype(np.int64)
    idx = first[:, None] + np.arange(3)[None, :]
    lo = np.maximum(idx, start[:, None])
    hi = np.minimum(idx + 1, (start + s)[:, None])
    weight = np.clip(hi - lo, 0.0, None)
    weight[idx >= n_in] = 0.0
    weight /= weight.sum(axis=1, keepdims=True)
    # Samples of no weight point at the first one, so that no read goes past what the band holds.
    return np.where(weight > 0, idx, first[:, None]), weight.astype(np.float32)


def _cast(values: np.ndarray, dtype: np.dtype) -> np.ndarray:
    if dtype.kind in "ui":
        info = np.iinfo(dtype)
        return np.clip(np.rint(values), info.min, info.max).astype(dtype)
    return values.astype(dtype)


class Halver:
    """The level below an ``(h, w)`` image, from its row bands pushed top to bottom.

    Parameters
    ----------
    h, w : int
        Size of the image whose rows are pushed.

    Notes
    -----
    Holds at most the pushed rows not yet used (fewer than two output rows' worth, or one band).
    """

    def __init__(self, h: int, w: int) -> None:
        self.h, self.w = h, w
        self.out_h, self.out_w = halved_size(h, w)
        self._scale_y = h / self.out_h
        self._even = h % 2 == 0 and w % 2 == 0
        self._xidx, self._xw = _area_table(w, self.out_w)
        self._buf: np.ndarray | None = None
        self._buf_y = 0  # input row of the buffer's first row
        self._received = 0
        self._next = 0  # next output row to emit

    @property
    def done(self) -> bool:
        """Whether every output row has been emitted."""
        return self._next >= self.out_h

    def push(self, rows: np.ndarray) -> np.ndarray:
        """Take the next input rows; return the output rows they complete (maybe none).

        Parameters
        ----------
        rows : ndarray
            ``(n, w)`` or ``(n, w, C)``, the rows after those pushed before.

        Returns
        -------
        ndarray
            ``(m, out_w[, C])``, same dtype, the output rows after those returned before.
        """
        if rows.shape[1] != self.w:
            raise ValueError(f"rows of width {rows.shape[1]} pushed into a Halver of width {self.w}")
        self._buf = rows if self._buf is None or len(self._buf) == 0 else np.concatenate([self._buf, rows])
        self._received += len(rows)
        end = self._next
        while end < self.out_h and min(math.ceil((end + 1) * self._scale_y - 1e-9), self.h) <= self._received:
            end += 1
        if end == self._next:
            return self._buf[:0, : self.out_w]
        out = self._emit(self._next, end)
        self._next = end
        keep = math.floor(end * self._scale_y + 1e-9) if end < self.out_h else self._received
        self._buf = self._buf[keep - self._buf_y :]
        self._buf_y = keep
        return out

    def _emit(self, r0: int, r1: int) -> np.ndarray:
        assert self._buf is not None
        buf = self._buf
        if self._even and buf.dtype.name in CV_RESIZE_DTYPES and (buf.ndim == 2 or buf.shape[2] <= 4):
            band = buf[2 * r0 - self._buf_y : 2 * r1 - self._buf_y]
            out = cv2.resize(band, (self.out_w, r1 - r0), interpolation=cv2.INTER_AREA)
            return out.reshape(r1 - r0, self.out_w, *buf.shape[2:])
        yidx, yw = _area_table(self.h, self.out_h)
        yidx, yw = yidx[r0:r1] - self._buf_y, yw[r0:r1]
        lo, hi = int(yidx.min()), int(yidx.max()) + 1
        across = np.zeros((hi - lo, self.out_w, *buf.shape[2:]), np.float32)
        wx = self._xw.reshape(self.out_w, 3, *([1] * (buf.ndim - 2)))
        for y in range(lo, hi, _CHUNK_ROWS):
            part = buf[y : min(y + _CHUNK_ROWS, hi)].astype(np.float32)
            across[y - lo : y - lo + len(part)] = (part[:, self._xidx] * wx).sum(axis=2)
        out = np.empty((r1 - r0, self.out_w, *buf.shape[2:]), buf.dtype)
        for i in range(0, r1 - r0, _CHUNK_ROWS):
            j = min(i + _CHUNK_ROWS, r1 - r0)
            acc = np.zeros((j - i, self.out_w, *buf.shape[2:]), np.float32)
            for k in range(3):
                weight = yw[i:j, k].reshape(j - i, *([1] * (buf.ndim - 1)))
                acc += across[yidx[i:j, k] - lo] * weight
            out[i:j] = _cast(acc, buf.dtype)
        return out
