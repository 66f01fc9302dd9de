"""Stage 8, compose, tile by tile: the panorama written as a tiled, pyramidal TIFF, never held whole.

:func:`compose_tiled` is :func:`stitch.compose.compose` for canvases bigger than memory (or than
OpenCV's 32,767 px a side). The panorama is cut into square blocks (``tile_size`` px); each block
is composed on its own, on a *region*: the block and a margin around it (:func:`margin_for`),
clipped to the canvas. For every image whose warp meets the region and whose seam mask is not
empty there, only the window of its level 0 that the region's pixels sample is read
(``infra.pyramid.open_pyramid(path).read(0, window)``, or a slice of an array), warped onto the
region (the inverse affine of scans, or the warper's maps built for the region alone), given its
exposure gains (the gain map stretched as over the whole warp) and its seam mask (the seam-scale
mask stretched as over the whole warp), and fed to a blender prepared for the region: the
same ``cv2.detail`` blender, with the whole canvas's transition width. The block is the region's
result without its margin. Blocks are composed two at a time (threads) one row of blocks at a
time, and :func:`infra.tiled_writer.write_tiled` writes them as 512 px TIFF tiles with their
coarser levels.

Agreement with the in-memory panorama. Feather: exact where the margin (the transition width
plus 2 px) holds every mask edge that weighs on a block's pixel, but for the warps' fixed-point
rounding (warp offsets differ per region) and the seam masks' stretch (``cv2.warpAffine``
instead of ``cv2.resize``). Multi-band: the region's pyramids are aligned on the canvas's
2^bands grid, so they are the canvas's but within a few 2^k px of the region's border at level
k; the margin (:data:`MARGIN_BANDS` x 2^bands px) keeps that off the block. ``none``: exact.

Not supported tile by tile: the crop (it needs the whole panorama's mask) and a compose scale
other than 1 (``compose_megapix``): refused with a message.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from infra.meta import ImageMeta
from infra.pyramid import Pyramid, open_pyramid
from infra.tiled_writer import write_tiled

from .blend import Claims, bands_for, feedable, from_blender, make_blender, transition_width
from .errors import StitchError
from .exposure import apply_gains
from .load import Loaded, alpha_mask, to_bgr
from .warp import COARSE_MAPS_MIN_PIXELS, MAP_STEP, coarse_maps, scaled_k, warp_scale

__all__ = [
    "MARGIN_BANDS",
    "TILED_MODES",
    "TILED_SUFFIXES",
    "Placement",
    "TiledComposer",
    "compose_tiled",
    "margin_for",
    "place",
]

#: When the panorama is composed tile by tile (``tiled`` / ``--tiled``).
TILED_MODES: dict[str, str] = {
    "auto": "tile by tile when the canvas is over max_canvas_side or max_canvas_megapix "
    "(the output must then be a .tif, .tiff or .ome.tif)",
    "on": "always tile by tile, written as a tiled, pyramidal TIFF (.tif, .tiff or .ome.tif)",
    "off": "always in memory: larger canvases are refused",
}
#: Outputs the tiled path writes (``infra.tiled_writer.write_tiled``'s).
TILED_SUFFIXES = (".ome.tif", ".ome.tiff", ".tif", ".tiff")
#: The multi-band blender's region margin, in units of its coarsest cell (2^bands px).
MARGIN_BANDS = 2
#: Side of the TIFF's tiles (when the block side is a multiple of it; else the block side).
TIFF_TILE = 512
#: Blocks composed at once.
THREADS = 2
#: Source pixels read beyond the bilinear footprint on every side.
PAD = 2
#: The region's border is back-projected every this many px (rotation warpers).
BORDER_STEP = 16
#: Source pixels added around the back-projected region (rotation warpers).
SOURCE_PAD = 8

#: An (x0, y0, x1, y1) rectangle on the surface, ends excluded.
Rect = tuple[int, int, int, int]


@dataclass(frozen=True)
class Placement:
    """Where one composed image lies on the surface, as :func:`stitch.warp.project` puts it.

    Attributes
    ----------
    corner : (x, y) int
        Top-left of the warped image on the surface.
    size : (width, height) int
        Of the warped image (its gains and seams are stretched over it).
    source : (width, height) int
        Of the image.
    kmat, rot : (3, 3) float32
        Its camera at the compose scale.
    inverse : (2, 3) float64 or None
        Warped pixel -> source pixel when the projection is affine (images of at least
        :data:`stitch.warp.COARSE_MAPS_MIN_PIXELS`, as ``project`` warps them).
    maps : (xmap, ymap) or None
        The whole maps of a small image (``buildMaps``, as ``project`` builds them).
    """

    corner: tuple[int, int]
    size: tuple[int, int]
    source: tuple[int, int]
    kmat: np.ndarray
    rot: np.ndarray
    inverse: np.ndarray | None
    maps: tuple[np.ndarray, np.ndarray] | None

    @property
    def rect(self) -> Rect:
        x, y = self.corner
        return x, y, x + self.size[0], y + self.size[1]


def place(
    warper: cv2.PyRotationWarper,
    coarse: cv2.PyRotationWarper,
    size: tuple[int, int],
    kmat: np.ndarray,
    rot: np.ndarray,
) -> Placement:
    """The :class:`Placement` of an image of ``size`` (w, h), with the choices of ``project``."""
    w, h = size
    if w * h >= COARSE_MAPS_MIN_PIXELS:
        maps = coarse_maps(warper, coarse, (w, h), kmat, rot)
        inverse = maps.affine()
        return Placement(
            maps.corner,
            maps.size,
            (w, h),
            kmat,
            rot,
            None if inverse is None else inverse.astype(np.float64),
            None,
        )
    roi, xmap, ymap = warper.buildMaps((w, h), kmat, rot)
    corner = (int(roi[0]), int(roi[1]))
    return Placement(corner, (xmap.shape[1], xmap.shape[0]), (w, h), kmat, rot, None, (xmap, ymap))


def margin_for(kind: str, width: float) -> int:
    """Px composed around a block so that its pixels blend as on the whole canvas: the feather
    blender's transition width (plus 2), :data:`MARGIN_BANDS` x 2^bands for multi-band, 0 else."""
    if width < 1 or kind == "none":
        return 0
    if kind == "feather":
        return math.ceil(width) + 2
    return MARGIN_BANDS * 2 ** bands_for(width)


def _meet(a: Rect, b: Rect) -> Rect | None:
    x0, y0, x1, y1 = max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])
    return (x0, y0, x1, y1) if x0 < x1 and y0 < y1 else None


def _span(lo: float, hi: float, n: int) -> tuple[int, int]:
    """The source columns (or rows) ``[a, b)`` that samples in ``[lo, hi]`` read from an image
    ``n`` px wide, with ``BORDER_REFLECT`` at its borders and bilinear neighbours."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < -n or hi > 2 * n - 1:
        return 0, n
    a, b = max(lo, 0.0), min(hi, n - 1.0)
    if lo < 0:  # reflected: x -> -x - 1
        b = max(b, min(n - 1.0, -lo))
    if hi > n - 1:  # reflected: x -> 2n - 1 - x
        a = min(a, max(0.0, 2 * n - 1 - hi))
    if a > b:
        a, b = b, a
    return max(0, math.floor(a) - PAD), min(n, math.ceil(b) + PAD + 1)


def _window(xs: np.ndarray, ys: np.ndarray, size: tuple[int, int]) -> tuple[int, int, int, int]:
    """The source window (y0, y1, x0, x1) the sample points ``xs, ys`` read from."""
    finite = np.isfinite(xs) & np.isfinite(ys)
    if not finite.any():
        return 0, 1, 0, 1
    fx, fy = xs[finite], ys[finite]
    x0, x1 = _span(float(fx.min()), float(fx.max()), size[0])
    y0, y1 = _span(float(fy.min()), float(fy.max()), size[1])
    return y0, y1, x0, x1


class Sources:
    """The composed images' pixels, window by window, as :func:`stitch.load.full_image` gives
    them (BGR, or BGRA for an image with transparent pixels, at the panorama's depth).

    Arrays kept at load time are sliced; files are opened once with
    :func:`infra.pyramid.open_pyramid` (TIFFs are read tile by tile; other formats are decoded
    whole, so at most :data:`DECODED` of them stay open).
    """

    DECODED = 2

    def __init__(self, loaded: Loaded) -> None:
        self.loaded = loaded
        self._open: dict[int, Pyramid] = {}
        self._decoded: list[int] = []
        self._lock = threading.Lock()  # the pyramids' reads are thread-safe (infra.pyramid)

    def _label(self, k: int) -> str:
        """How messages name image ``k`` (:attr:`stitch.load.Loaded.labels`)."""
        return (self.loaded.labels or self.loaded.names)[k]

    def alpha(self, k: int) -> bool:
        seam = self.loaded.seam[k]
        return seam.ndim == 3 and seam.shape[2] == 4

    def _pyramid(self, k: int) -> Pyramid:
        with self._lock:
            pyramid = self._open.get(k)
            if pyramid is None:
                source = self.loaded.sources[k]
                if not isinstance(source, (str, Path)):  # arrays are kept at load time
                    raise StitchError(f"{self._label(k)}: its pixels were not kept")
                try:
                    pyramid = open_pyramid(source)
                except Exception as exc:  # the file changed since it was loaded
                    raise StitchError(
                        f"{self._label(k)}: cannot be read again to compose it ({exc})"
                    ) from None
                self._open[k] = pyramid
                if pyramid.path is not None and pyramid.path.suffix.lower() not in (".tif", ".tiff"):
                    self._decoded.append(k)
                    if len(self._decoded) > self.DECODED:  # dropped, not closed: a thread may be reading it
                        self._open.pop(self._decoded.pop(0))
            return pyramid

    def read(self, k: int, window: tuple[int, int, int, int]) -> np.ndarray:
        """Image ``k``'s pixels in ``window`` (y0, y1, x0, x1)."""
        y0, y1, x0, x1 = window
        full = self.loaded.full[k]
        pixels = full[y0:y1, x0:x1] if full is not None else self._pyramid(k).read(0, window)
        if self.alpha(k):
            if pixels.ndim == 2 or pixels.shape[2] != 4:
                raise StitchError(f"{self._label(k)}: its transparency changed since it was loaded")
        else:
            pixels = to_bgr(pixels if pixels.ndim == 2 or pixels.shape[2] != 4 else pixels[:, :, :3])
        if pixels.dtype != self.loaded.depth:
            pixels = pixels.astype(np.uint16) * np.uint16(257)
        return np.ascontiguousarray(pixels)

    def close(self) -> None:
        for pyramid in self._open.values():
            pyramid.close()
        self._open.clear()


@dataclass(frozen=True)
class Blending:
    """The blender of the whole canvas: its kind, transition width and the canvas (x0, y0, x1, y1)."""

    kind: str
    width: float
    canvas: Rect

    @property
    def grid(self) -> int:
        """The multi-band blender's coarsest cell (regions start on it), else 1."""
        if self.width < 1 or self.kind != "multiband":
            return 1
        return int(2 ** bands_for(self.width))


class TiledComposer:
    """The panorama's tile function for :func:`infra.tiled_writer.write_tiled`: composes one
    row of blocks at a time (:data:`THREADS` blocks at once) and serves its tiles."""

    def __init__(
        self,
        sources: Sources,
        keep: Sequence[int],
        placements: Sequence[Placement],
        gains: Sequence[np.ndarray],
        seams: Sequence[np.ndarray],
        blending: Blending,
        panorama: Rect,
        block: int,
        surface: tuple[str, float],
    ) -> None:
        self.sources, self.keep, self.places = sources, list(keep), list(placements)
        self.gains = list(gains)
        self.seams = [cv2.dilate(s, np.ones((3, 3), np.uint8)) for s in seams]  # as compose does
        self.blending, self.panorama, self.block = blending, panorama, block
        self.margin = margin_for(blending.kind, blending.width)
        self.surface = surface  # a warper per call: one holds the camera it last projected with
        self.depth = sources.loaded.depth
        self.alpha = any(sources.alpha(k) for k in self.keep)
        self._band: tuple[int, np.ndarray] | None = None

    @property
    def shape(self) -> tuple[int, int]:
        x0, y0, x1, y1 = self.panorama
        return y1 - y0, x1 - x0

    @property
    def channels(self) -> int:
        return 4 if self.alpha else 3

    def __call__(self, window: tuple[int, int, int, int]) -> np.ndarray:
        """The panorama's pixels in ``window`` (y0, y1, x0, x1), within one row of blocks."""
        y0, y1, x0, x1 = window
        row = y0 // self.block
        if self._band is None or self._band[0] != row:
            self._band = None  # the previous row's pixels go before the next is composed
            self._band = (row, self._compose_row(row))
        top = row * self.block
        return self._band[1][y0 - top : y1 - top, x0:x1]

    def _compose_row(self, row: int) -> np.ndarray:
        px, py, px1, py1 = self.panorama
        top, bottom = py + row * self.block, min(py1, py + (row + 1) * self.block)
        rects = [(x, top, min(px1, x + self.block), bottom) for x in range(px, px1, self.block)]
        with ThreadPoolExecutor(THREADS) as pool:
            return np.concatenate(list(pool.map(self.compose_block, rects)), axis=1)

    def region(self, rect: Rect) -> Rect:
        """The block ``rect`` with its margin, clipped to the canvas, starting on the blender's grid."""
        cx0, cy0, cx1, cy1 = self.blending.canvas
        grid, m = self.blending.grid, self.margin
        x0 = cx0 + max(0, (rect[0] - m - cx0) // grid * grid)
        y0 = cy0 + max(0, (rect[1] - m - cy0) // grid * grid)
        return x0, y0, min(cx1, rect[2] + m), min(cy1, rect[3] + m)

    def compose_block(self, rect: Rect) -> np.ndarray:
        """The panorama's pixels of ``rect`` (x0, y0, x1, y1 on the surface): (h, w, 3 or 4)."""
        region = self.region(rect)
        rx0, ry0, rx1, ry1 = region
        blender = make_blender(self.blending.kind, self.blending.width)
        blender.prepare((rx0, ry0, rx1 - rx0, ry1 - ry0))
        claims = Claims((rx0, ry0, rx1 - rx0, ry1 - ry0)) if self.depth == np.uint16 else None
        fed = 0
        for n in range(len(self.keep)):
            clip = _meet(region, self.places[n].rect)
            if clip is None:
                continue
            seam = self._seam(n, clip)
            if not cv2.countNonZero(seam):
                continue  # a zero mask adds nothing to any blender
            warped, mask = self._warp(n, clip)
            mask = cv2.bitwise_and(seam, mask)
            if claims is not None:
                mask = claims.claim((clip[0], clip[1]), mask)
            blender.feed(feedable(blender, warped), mask, (clip[0], clip[1]))
            fed += 1
        h, w = rect[3] - rect[1], rect[2] - rect[0]
        if not fed:
            return np.zeros((h, w, self.channels), self.depth)
        result, result_mask = blender.blend(None, None)  # type: ignore[call-overload]
        inner = np.s_[rect[1] - ry0 : rect[3] - ry0, rect[0] - rx0 : rect[2] - rx0]
        pixels = from_blender(result[inner], self.depth)
        if not self.alpha:
            return pixels
        top = np.iinfo(self.depth).max
        return np.dstack([pixels, (result_mask[inner] > 0).astype(self.depth) * top])

    def _offset(self, n: int, clip: Rect) -> tuple[int, int, int, int]:
        """``clip``'s (x, y, w, h) in image ``n``'s warp."""
        x, y = self.places[n].corner
        return clip[0] - x, clip[1] - y, clip[2] - clip[0], clip[3] - clip[1]

    def _seam(self, n: int, clip: Rect) -> np.ndarray:
        """Image ``n``'s dilated seam mask stretched over its warp (as ``cv2.resize``), on ``clip``."""
        ox, oy, cw, ch = self._offset(n, clip)
        seam = self.seams[n]
        width, height = self.places[n].size
        sx, sy = seam.shape[1] / width, seam.shape[0] / height
        stretch = np.array([[sx, 0, (ox + 0.5) * sx - 0.5], [0, sy, (oy + 0.5) * sy - 0.5]], np.float64)
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        return cv2.warpAffine(seam, stretch, (cw, ch), flags=flags, borderMode=cv2.BORDER_REPLICATE)

    def _warp(self, n: int, clip: Rect) -> tuple[np.ndarray, np.ndarray]:
        """Image ``n`` warped on ``clip``, with its gains, and its mask (255 where it has pixels)."""
        p, k = self.places[n], self.keep[n]
        ox, oy, cw, ch = self._offset(n, clip)
        flags = cv2.WARP_INVERSE_MAP
        if p.inverse is not None:
            a = p.inverse
            corners = np.array(
                [[ox, oy], [ox + cw - 1, oy], [ox, oy + ch - 1], [ox + cw - 1, oy + ch - 1]], float
            )
            src = corners @ a[:, :2].T + a[:, 2]
            win = _window(src[:, 0], src[:, 1], p.source)
            image, full = self._read(k, win)
            shifted = a.copy()
            shifted[:, 2] = a[:, 2] + a[:, :2] @ np.array([ox, oy], float) - np.array([win[2], win[0]], float)
            warped = cv2.warpAffine(
                image, shifted, (cw, ch), flags=flags | cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
            )
            mask = cv2.warpAffine(
                full, shifted, (cw, ch), flags=flags | cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT
            )
        else:
            xmap, ymap = self._maps(n, clip)
            win = _window(xmap, ymap, p.source)
            image, full = self._read(k, win)
            xmap, ymap = xmap - np.float32(win[2]), ymap - np.float32(win[0])
            warped = cv2.remap(image, xmap, ymap, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            mask = cv2.remap(full, xmap, ymap, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
        return apply_gains(warped, self.gains[n], (ox, oy), p.size), mask

    def _read(self, k: int, window: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Image ``k``'s BGR pixels in ``window`` and their mask (alpha, or all 255)."""
        pixels = self.sources.read(k, window)
        alpha = alpha_mask(pixels)
        if alpha is None:
            return pixels, np.full(pixels.shape[:2], 255, np.uint8)
        return np.ascontiguousarray(pixels[:, :, :3]), alpha

    def _maps(self, n: int, clip: Rect) -> tuple[np.ndarray, np.ndarray]:
        """Source (x, y) of ``clip``'s pixels, float32, for a projection that is not affine."""
        p = self.places[n]
        if p.maps is not None:
            ox, oy, cw, ch = self._offset(n, clip)
            return p.maps[0][oy : oy + ch, ox : ox + cw], p.maps[1][oy : oy + ch, ox : ox + cw]
        # The warper's maps of a source rectangle holding the clip's back-projection: its roi
        # holds the clip (the image of a rectangle is bounded by the image of its border).
        x0, y0, x1, y1 = clip
        xs = np.unique(np.r_[np.arange(x0, x1, BORDER_STEP), x1 - 1])
        ys = np.unique(np.r_[np.arange(y0, y1, BORDER_STEP), y1 - 1])
        border = [(x, y) for x in xs for y in (y0, y1 - 1)] + [(x, y) for y in ys for x in (x0, x1 - 1)]
        warper = cv2.PyRotationWarper(*self.surface)
        for pad in (SOURCE_PAD, 8 * SOURCE_PAD):
            back = np.array(
                [warper.warpPointBackward((float(u), float(v)), p.kmat, p.rot) for u, v in border]
            )
            back = back[np.isfinite(back).all(axis=1)]
            sx0, sy0 = np.floor(back.min(axis=0)).astype(int) - pad
            sx1, sy1 = np.ceil(back.max(axis=0)).astype(int) + pad
            kmat = p.kmat.copy()
            kmat[0, 2] -= sx0
            kmat[1, 2] -= sy0
            roi, xmap, ymap = warper.buildMaps((int(sx1 - sx0), int(sy1 - sy0)), kmat, p.rot)
            inside = _meet((roi[0], roi[1], roi[0] + roi[2], roi[1] + roi[3]), clip) == clip
            if inside:
                rows = np.s_[y0 - roi[1] : y1 - roi[1], x0 - roi[0] : x1 - roi[0]]
                return xmap[rows] + np.float32(sx0), ymap[rows] + np.float32(sy0)
        raise StitchError(
            f"{self.sources._label(self.keep[n])}: its projection cannot be composed tile by tile"
        )


def compose_tiled(
    path: Path,
    loaded: Loaded,
    keep: Sequence[int],
    cameras: Sequence[cv2.detail.CameraParams],
    gains: Sequence[np.ndarray],
    seams: Sequence[np.ndarray],
    surface: str,
    blend: tuple[str, float],
    meta: ImageMeta,
    tile_size: int,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[int, int]:
    """Compose images ``keep`` at full resolution onto ``surface`` tile by tile and write the
    panorama to ``path`` (a tiled, pyramidal TIFF; OME-TIFF for ``.ome.tif``) with ``meta``.

    ``blend`` is the blender's name and strength (percent); ``tile_size`` the blocks' side;
    ``progress(tiles_done, tiles_total)`` is ``write_tiled``'s (all levels counted). The pixels
    are those :func:`stitch.compose.compose` gives (see the module's note).

    Returns
    -------
    (height, width)
        Of the panorama written.

    Raises
    ------
    StitchError
        For a compose scale other than 1, or an input that cannot be read again.
    OutputError
        When the output cannot be written (``write_tiled``'s, e.g. not enough disk).
    """
    if loaded.scales.compose != 1.0:
        raise StitchError(
            "the panorama is composed tile by tile at full resolution only: omit --compose-megapix "
            f"(scale {loaded.scales.compose:.3g} asked for), or --tiled off with a canvas within the limits"
        )
    aspect = 1.0 / loaded.scales.work
    scale = warp_scale(cameras) * aspect
    warper = cv2.PyRotationWarper(surface, scale)
    coarse = cv2.PyRotationWarper(surface, scale / MAP_STEP)
    placements = []
    for k, cam in zip(keep, cameras, strict=True):
        h, w = loaded.sizes[k]
        kmat = scaled_k(cam, aspect)
        placements.append(place(warper, coarse, (w, h), kmat, cam.R))
    rois = [warper.warpRoi(p.source, p.kmat, p.rot) for p in placements]
    canvas = (
        min(r[0] for r in rois),
        min(r[1] for r in rois),
        max(r[0] + r[2] for r in rois),
        max(r[1] + r[3] for r in rois),
    )
    panorama = (
        min(p.rect[0] for p in placements),
        min(p.rect[1] for p in placements),
        max(p.rect[2] for p in placements),
        max(p.rect[3] for p in placements),
    )
    kind, strength = blend
    width = transition_width((0, 0, canvas[2] - canvas[0], canvas[3] - canvas[1]), strength)
    sources = Sources(loaded)
    composer = TiledComposer(
        sources,
        keep,
        placements,
        gains,
        seams,
        Blending(kind, width, canvas),
        panorama,
        tile_size,
        (surface, scale),
    )
    tile = TIFF_TILE if tile_size % TIFF_TILE == 0 else tile_size
    try:
        write_tiled(
            path,
            composer.shape,
            composer.depth,
            composer.channels,
            composer,
            meta,
            tile=tile,
            progress=progress,
        )
    finally:
        sources.close()
    return composer.shape
