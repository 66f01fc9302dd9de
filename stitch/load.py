"""Stage 1, load: decode the inputs, read their masks, and make the work and seam images.

The first image fixes the scales of every stage (:class:`Scales`): features and cameras at
``work_megapix``, exposure and seams at ``seam_megapix``, the composed panorama at
``compose_megapix`` (full resolution when None).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ahfd.errors import InvalidImageError, InvalidMaskError
from ahfd.image import bit_depth, check_image, unit_float, validate_mask
from infra.io import is_tiff, read_head, read_image
from infra.levels import FilePyramid
from infra.meta import ImageMeta
from infra.pyramid import Pyramid, open_pyramid
from infra.raster import read_raster

from .errors import StitchError
from .threads import map2

#: TIFF inputs above this many pixels are read from the pyramid level the stages before
#: compositing need (whole-slide images, scans), never whole; composing then reads windows.
WHOLE_INPUT_PIXELS = 2**27

__all__ = [
    "WHOLE_INPUT_PIXELS",
    "ImageInput",
    "Loaded",
    "Scales",
    "alpha_mask",
    "full_image",
    "keep_alpha",
    "load",
    "read_input",
    "read_mask",
    "resize",
    "scale_for",
    "scales_for",
    "to_bgr",
    "to_bgr8",
]

ImageInput = np.ndarray | str | Path


@dataclass(frozen=True)
class Scales:
    """Image scales of the stages, relative to full resolution (all from the first image).

    Attributes
    ----------
    work : float
        Features and cameras (``work_megapix``).
    seam : float
        Exposure and seams (``seam_megapix``).
    compose : float
        The composed panorama (``compose_megapix``; 1 for full resolution).
    """

    work: float
    seam: float
    compose: float


@dataclass(frozen=True)
class Loaded:
    """The inputs at the scales the stages need.

    Attributes
    ----------
    names : tuple of str
    sources : tuple of (ndarray or path)
        The inputs as given, read again when composed if not kept.
    sizes : tuple of (int, int)
        Full-resolution (height, width) of each image.
    depth : {numpy.uint8, numpy.uint16}
        Pixel type of the panorama: 16 bit when any input is.
    scales : Scales
    work : tuple of (h, w, 3) uint8
        BGR at the work scale.
    work_masks : tuple of ((h, w) uint8 or None)
        Feature masks at the work scale (255 where features may be found): the user's, and
        only where a transparent image is at least half opaque.
    seam : tuple of (h, w, 3 or 4) uint8
        BGR at the seam scale; BGRA (alpha 0 or 255) for an image with transparent pixels.
    full : tuple of (ndarray or None)
        BGR (BGRA when it has transparent pixels) at full resolution and the input's depth;
        None for an image read again, one
        at a time, when composed (inputs above ``keep_megapix`` in all).
    metas : tuple of ImageMeta
        What each file says beside its pixels (pixel size, ...); empty metadata for arrays.
    notes : tuple of str
        What was changed on the way in, for the report's warnings (float images made 16-bit).
    labels : tuple of str
        How messages name each image: the names given, else a file as its path was given (the
        report and the viewer use ``names``, file names by default).
    """

    names: tuple[str, ...]
    sources: tuple[ImageInput, ...]
    sizes: tuple[tuple[int, int], ...]
    depth: type
    scales: Scales
    work: tuple[np.ndarray, ...]
    work_masks: tuple[np.ndarray | None, ...]
    seam: tuple[np.ndarray, ...]
    full: tuple[np.ndarray | None, ...]
    metas: tuple[ImageMeta, ...] = ()
    notes: tuple[str, ...] = ()
    labels: tuple[str, ...] = ()


def to_bgr8(image: np.ndarray) -> np.ndarray:
    """8-bit BGR view of a grey, BGR or BGRA image of depth 8, 16 or float in [0, 1]."""
    image = to_bgr(image)
    if image.dtype == np.uint16:  # by the values' bit depth: a 16-bit file of 0..255 stays visible
        image = (image >> (bit_depth(image) - 8)).astype(np.uint8)
    return image


def to_bgr(image: np.ndarray) -> np.ndarray:
    """BGR view of a grey, BGR or BGRA image: 8 and 16 bit kept, float as 16 bit (its values scaled
    to [0, 1] as the detector does: :func:`ahfd.image.unit_float`)."""
    if image.dtype not in (np.uint8, np.uint16):
        image = np.rint(unit_float(np.asarray(image)) * 65535.0).astype(np.uint16)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return np.ascontiguousarray(image)


def keep_alpha(image: np.ndarray) -> np.ndarray:
    """:func:`to_bgr`, but a BGRA image with transparent pixels stays BGRA (its alpha is its mask)."""
    if image.ndim == 3 and image.shape[2] == 4:
        alpha = image[:, :, 3]
        opaque = 1.0 if image.dtype.kind == "f" else np.iinfo(image.dtype).max
        if np.any(alpha < opaque):
            bgr = to_bgr(image)
            return np.dstack([bgr, alpha]) if bgr.dtype == alpha.dtype else _bgra(bgr, alpha)
    return to_bgr(image)


def _bgra(bgr: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """BGR of one depth and an alpha of another (float in [0, 1]) as one BGRA image of the BGR's depth."""
    top = np.iinfo(bgr.dtype).max
    scaled = np.clip(np.rint(np.asarray(alpha, np.float64) * top), 0, top).astype(bgr.dtype)
    return np.dstack([bgr, scaled])


def alpha_mask(image: np.ndarray) -> np.ndarray | None:
    """255 where a BGRA image is at least half opaque, 0 elsewhere; None for an image without alpha."""
    if image.ndim != 3 or image.shape[2] != 4:
        return None
    half = (int(np.iinfo(image.dtype).max) + 1) // 2
    return np.where(image[:, :, 3] >= half, np.uint8(255), np.uint8(0))


def _work_mask(given: _Input, user: np.ndarray | None, scale: float) -> np.ndarray | None:
    """The feature mask at the work scale: the user's, and only where the image is not transparent."""
    alpha = alpha_mask(given.image)
    if alpha is None:
        return user
    alpha = dataclasses.replace(given, image=alpha).at(scale, cv2.INTER_NEAREST)
    return alpha if user is None else cv2.bitwise_and(alpha, user)


def _seam_image(given: _Input, work: np.ndarray, scales: Scales) -> np.ndarray:
    """The seam-scale image (8-bit BGR, or BGRA keeping a transparent image's alpha)."""
    if scales.seam <= scales.work:
        seam = resize(work, scales.seam / scales.work)
    else:
        seam = to_bgr8(given.at(scales.seam))
    alpha = alpha_mask(given.image)
    if alpha is None:
        return seam
    alpha = cv2.resize(alpha, (seam.shape[1], seam.shape[0]), interpolation=cv2.INTER_NEAREST)
    return np.dstack([seam, alpha])


def read_input(source: ImageInput, name: str) -> np.ndarray:
    """One input as BGR at its own depth (8 or 16 bit); BGRA when it has transparent pixels.

    Raises
    ------
    StitchError
        For an unreadable, empty or undecodable file, or an array that is no image.
    """
    return _read_input(source, name)[0]


def _read_input(
    source: ImageInput, name: str, pyramid: Pyramid | None = None, level: int = 0
) -> tuple[np.ndarray, ImageMeta, str | None]:
    """:func:`read_input` (or ``level`` of the file's open ``pyramid``) and the file's metadata
    (empty for an array; level 0's for a level)."""
    try:
        if pyramid is not None:
            img, meta = pyramid.read(level), pyramid.meta
        elif isinstance(source, (str, Path)):
            raster = read_raster(source)
            img, meta = raster.pixels, raster.meta
        else:
            img, meta = source, ImageMeta()
        img = check_image(img, name)  # the detector's checks, before any work: the same messages
    except InvalidImageError as exc:
        raise StitchError(f"cannot stitch: {exc}; or leave {name} out") from None
    return keep_alpha(img), meta, _note(img, name)


@dataclass(frozen=True)
class _Input:
    """An input as the stages before compositing see it: ``image`` is level 0, or for a TIFF over
    :data:`WHOLE_INPUT_PIXELS` the finest pyramid level the stages need (``level_scale`` its
    scale; its full size ``size``), so that a whole-slide image is never decoded whole."""

    image: np.ndarray
    size: tuple[int, int]
    level_scale: float
    meta: ImageMeta
    note: str | None

    def at(self, scale: float, interpolation: int = cv2.INTER_AREA) -> np.ndarray:
        """The image at ``scale`` of its full size (the size ``resize`` of level 0 would give)."""
        if self.level_scale == 1.0:
            return resize(self.image, scale, interpolation)
        h, w = self.size
        return cv2.resize(self.image, (round(w * scale), round(h * scale)), interpolation=interpolation)


def _open_input(source: ImageInput, name: str, need: Callable[[tuple[int, int]], float]) -> _Input:
    """``source`` read whole, or a large TIFF's finest level at least ``need(size)`` of its size."""
    if isinstance(source, (str, Path)) and is_tiff(_head(Path(source))):
        try:
            pyramid = open_pyramid(source)
        except InvalidImageError as exc:
            raise StitchError(f"cannot stitch: {exc}; or leave {name} out") from None
        with pyramid:
            levels = pyramid.levels
            size = levels[0]
            if size[0] * size[1] > WHOLE_INPUT_PIXELS:
                scale = need(size)
                level = max(k for k, (_, w) in enumerate(levels) if k == 0 or w >= scale * size[1] - 0.5)
                image, meta, note = _read_input(source, name, pyramid, level)
                return _Input(image, size, levels[level][1] / size[1], meta, note)
            if not isinstance(pyramid, FilePyramid):  # decoded whole already (an oriented TIFF...)
                image, meta, note = _read_input(source, name, pyramid, 0)
                return _Input(image, size, 1.0, meta, note)
    image, meta, note = _read_input(source, name)
    return _Input(image, (int(image.shape[0]), int(image.shape[1])), 1.0, meta, note)


def _need(scales: Scales) -> float:
    """The finest scale the stages before compositing read an image at."""
    return max(scales.work, scales.seam)


def _head(path: Path) -> bytes:
    try:
        return read_head(path)
    except InvalidImageError:
        return b""  # read_raster names the problem


def _note(image: np.ndarray, name: str) -> str | None:
    if image.dtype.kind != "f":
        return None
    return (
        f"{name} is {image.dtype}: stitched as 16-bit, its values [{float(image.min()):.4g}, "
        f"{float(image.max()):.4g}] scaled to 0..65535 (the detector's range); a float panorama is not made"
    )


def read_mask(source: ImageInput, name: str, size: tuple[int, int]) -> np.ndarray:
    """A feature mask as (h, w) uint8, 255 where non-zero, checked against the image ``size``.

    Raises
    ------
    StitchError
        For an unreadable mask or one whose size is not the image's.
    """
    try:
        mask = read_image(source) if isinstance(source, (str, Path)) else np.asarray(source)
        if mask.ndim == 3 and mask.shape[2] in (3, 4) and mask.dtype.kind in "biuf":
            # non-zero where any colour channel is (alpha ignored)
            channels = cv2.split(mask.view(np.uint8) if mask.dtype == bool else mask)[:3]
            mask = functools.reduce(cv2.max, channels[1:], channels[0])
        # The shared check (ahfd.image.validate_mask): the messages the detector gives
        mask = np.asarray(validate_mask(mask, size, "its mask"), np.uint8)
    except (InvalidImageError, InvalidMaskError) as exc:
        raise StitchError(f"{name}: cannot use its mask: {exc}") from None
    if not mask.any():
        raise StitchError(
            f"{name}: its mask covers nothing (all zero); give a mask that is non-zero where features "
            "may be found, or leave it out"
        )
    return cv2.threshold(mask, 0, 255, cv2.THRESH_BINARY)[1]


def scale_for(shape: tuple[int, ...], megapix: float | None) -> float:
    """The scale (at most 1) that brings an image of ``shape`` to ``megapix`` megapixels."""
    if megapix is None:
        return 1.0
    return min(1.0, math.sqrt(megapix * 1e6 / (shape[0] * shape[1])))


def scales_for(
    shape: tuple[int, ...], work_megapix: float, seam_megapix: float, compose_megapix: float | None
) -> Scales:
    """The stages' scales for images like one of ``shape`` (the first input)."""
    return Scales(
        scale_for(shape, work_megapix), scale_for(shape, seam_megapix), scale_for(shape, compose_megapix)
    )


def resize(image: np.ndarray, scale: float, interpolation: int = cv2.INTER_AREA) -> np.ndarray:
    """``image`` scaled by ``scale`` (unchanged at 1)."""
    if scale == 1.0:
        return image
    return cv2.resize(image, None, fx=scale, fy=scale, interpolation=interpolation)


def _checked(
    images: Sequence[ImageInput], masks: Sequence[ImageInput | None] | None, names: Sequence[str] | None
) -> tuple[tuple[str, ...], tuple[str, ...], list[ImageInput | None]]:
    """The images' names (file names or ``image<k>`` by default), their labels in messages (the
    names given, else a path as given) and one mask entry per image.

    Raises
    ------
    StitchError
        For fewer than two images or a mask count that is not the image count.
    """
    labels = None if names is None else tuple(str(n) for n in names)
    if names is None:
        names = [
            Path(x).name if isinstance(x, (str, Path)) else f"image{k + 1}" for k, x in enumerate(images)
        ]
    names = tuple(str(n) for n in names)
    if labels is None:
        labels = tuple(
            str(x) if isinstance(x, (str, Path)) else n for x, n in zip(images, names, strict=True)
        )
    if len(images) < 2:
        given = ", ".join(labels) or "none"
        raise StitchError(
            f"stitching needs at least two overlapping images (given: {given}); add more images"
        )
    if masks is not None and len(masks) != len(images):
        raise StitchError(f"{len(masks)} masks for {len(images)} images; give one mask per image (or none)")
    return names, labels, list(masks) if masks is not None else [None] * len(images)


def load(
    images: Sequence[ImageInput],
    masks: Sequence[ImageInput | None] | None,
    names: Sequence[str] | None,
    megapix: tuple[float, float, float | None],
    keep_megapix: float,
) -> Loaded:
    """Read the inputs (paths or arrays) and make their work and seam images.

    The first image fixes the scales: ``megapix`` is the image area, in megapixels, of the
    work, seam and composed images (None: full resolution). Full-resolution pixels are kept
    for compositing when ``n`` times the first image's area is at most ``keep_megapix``
    (arrays given by the caller are always kept: they are in memory anyway); otherwise each
    file is read again when it is composed, so that at most two full-resolution inputs are
    in memory at once. Files are decoded two at a time.

    Raises
    ------
    StitchError
        For fewer than two images, an unreadable or empty file, a mask that does not fit.
    """
    images = list(images)
    names, labels, mask_list = _checked(images, masks, names)
    first = _open_input(images[0], labels[0], lambda size: _need(scales_for(size, *megapix)))
    scales = scales_for(first.size, *megapix)
    keep_files = len(images) * first.size[0] * first.size[1] <= keep_megapix * 1e6

    def prepare(k: int) -> tuple[Any, ...]:
        given = first if k == 0 else _open_input(images[k], labels[k], lambda size: _need(scales))
        work = to_bgr8(given.at(scales.work))
        seam = _seam_image(given, work, scales)
        source = mask_list[k]
        mask = None
        if source is not None:
            mask = resize(read_mask(source, labels[k], given.size), scales.work, cv2.INTER_NEAREST)
        mask = _work_mask(given, mask, scales.work)
        whole = given.level_scale == 1.0
        kept = given.image if whole and (keep_files or not isinstance(images[k], (str, Path))) else None
        return work, seam, mask, kept, given.size, given.image.dtype, given.meta, given.note

    prepared = zip(*map2(prepare, range(len(images))), strict=True)
    work, seam, work_masks, full, sizes, dtypes, metas, notes = prepared
    return Loaded(
        names=names,
        sources=tuple(images),
        sizes=sizes,
        depth=np.uint16 if np.uint16 in dtypes else np.uint8,
        scales=scales,
        work=work,
        work_masks=work_masks,
        seam=seam,
        full=full,
        metas=metas,
        notes=tuple(n for n in notes if n),
        labels=labels,
    )


def full_image(loaded: Loaded, k: int) -> np.ndarray:
    """Image ``k`` at full resolution and the panorama's depth (read again if not kept)."""
    img = loaded.full[k]
    if img is None:
        img = read_input(loaded.sources[k], (loaded.labels or loaded.names)[k])
    if img.dtype != loaded.depth:  # an 8-bit image among 16-bit ones
        img = img.astype(np.uint16) * np.uint16(257)
    return img
