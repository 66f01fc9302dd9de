"""Observers: what the pipeline stages show to a viewer while they run.

A stage that has something worth looking at calls a few generic verbs on the
:class:`Observer` it was given (``image``, ``points``, ``lines``, ``boxes``,
``scalar``, ``series``, ``bars``, ``text``, ``step``). The default, :data:`NULL_OBSERVER`, is
disabled: every ``log_*`` hook below returns at once when ``observer.enabled``
is false, so that the pipeline builds nothing it would throw away.

This module never imports a viewer, and knows nothing of the application. The rerun
implementation lives in :mod:`infra.rerun_observer`; the hooks of a matched pair and of a
registration in :mod:`pair.observe` and :mod:`register.observe`; tests and other tools may
subclass :class:`Observer`.

Conventions of every verb:

- ``path`` is an entity path relative to the observer's scope
  (:meth:`Observer.scoped`), parts separated by ``/``.
- Coordinates are (x, y) float32 pixels in OpenCV's convention (integers are
  pixel centres, (0, 0) is the centre of the top-left pixel); an observer
  converts them to its viewer's convention.
- Images are ``(H, W)`` grey, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA, uint8.
- Colours are RGB or RGBA uint8, one per item or one for all.

The hooks ``log_preprocessed``, ``log_detections`` and ``log_features`` are what
:func:`ahfd.extract` calls after each stage. Entity paths are listed in ``docs/rerun.md``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from .image import to_gray_float
from .types import BLOB, CORNER, Features

if TYPE_CHECKING:
    from .detect import Detections
    from .preprocess import Preprocessed

__all__ = [
    "BRANCH_RGB",
    "NULL_OBSERVER",
    "NullObserver",
    "Observer",
    "gray_u8",
    "log_detections",
    "log_features",
    "log_preprocessed",
    "table",
]

#: Keypoint colours by branch (RGB): the same orange and cyan as ``ahfd detect --draw``.
BRANCH_RGB = {CORNER: (255, 140, 0), BLOB: (0, 200, 255)}
#: Branch names, the last part of the keypoint entity paths.
BRANCH_NAMES = {CORNER: "corner", BLOB: "blob"}
#: Colours (RGB) of the selected entropy blocks, of inlier and outlier matches and of the warped outline.
SELECTED_RGB = (255, 255, 255)
INLIER_RGB = (60, 220, 60)
OUTLIER_RGB = (230, 40, 40)
OUTLINE_RGB = (255, 230, 0)
#: Opacity of the entropy heat image over the preprocessed image.
HEAT_OPACITY = 0.55


class Observer:
    """Receiver of what the pipeline stages show; this base class shows nothing.

    Subclasses set ``enabled = True`` and implement the verbs they support;
    verbs they leave alone stay no-ops. An observer is a context manager whose
    exit calls :meth:`close`.

    Attributes
    ----------
    enabled : bool
        Whether anything is received. Hooks return at once when False, before
        building any array to log.
    """

    enabled: bool = False

    def scoped(self, prefix: str) -> Observer:
        """This observer with ``prefix/`` put before every entity path.

        Parameters
        ----------
        prefix : str
            E.g. ``"detect/image1"``.

        Returns
        -------
        Observer
            Sharing this observer's sink; closing it does not close this one.
        """
        return _Scoped(self, prefix) if self.enabled else self

    def step(self, timeline: str, value: int) -> None:
        """Log what follows at ``value`` on the sequence timeline ``timeline`` (e.g. a frame index)."""

    def image(
        self,
        path: str,
        image: np.ndarray,
        *,
        pixel_size: float = 1,
        opacity: float | None = None,
        draw_order: float | None = None,
        jpeg_quality: int | None = None,
    ) -> None:
        """An image: ``(H, W)`` grey, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA uint8.

        ``pixel_size`` != 1 makes each pixel cover that many pixels of the scope's
        images (e.g. a map computed per block, or a downscaled copy of a large
        image), its top-left pixel on theirs. ``jpeg_quality`` (1-100) stores the
        image JPEG-compressed (grey or BGR only): lossy, several times smaller.
        """

    def points(
        self,
        path: str,
        xy: np.ndarray,
        *,
        radii: np.ndarray | float | None = None,
        colors: Any = None,
        class_ids: np.ndarray | None = None,
        labels: Sequence[str] | None = None,
    ) -> None:
        """2-D points ``(N, 2)`` (x, y) with optional radii in pixels, RGB(A) colours, class ids
        and one label per point."""

    def lines(
        self,
        path: str,
        strips: np.ndarray | Sequence[np.ndarray],
        *,
        colors: Any = None,
        radii: float | None = None,
        labels: Sequence[str] | None = None,
    ) -> None:
        """2-D line strips: ``(M, K, 2)`` or a sequence of ``(K_i, 2)`` (x, y) polylines, with
        optional colours (one per strip or one for all) and one label per strip."""

    def boxes(
        self,
        path: str,
        mins: np.ndarray,
        sizes: np.ndarray,
        *,
        colors: Any = None,
        radii: float | None = None,
    ) -> None:
        """Axis-aligned 2-D rectangles: top-left corners ``(N, 2)`` and ``(width, height)`` ``(N, 2)``."""

    def scalar(self, path: str, value: float) -> None:
        """One number, plotted against the current timeline."""

    def series(self, path: str, timeline: str, steps: Sequence[int], values: Sequence[float]) -> None:
        """Numbers at the given steps of the sequence timeline ``timeline``, sent at once.

        Unlike :meth:`scalar` this neither uses nor changes the current time of
        :meth:`step`: ``series("pairs/inliers", "pair", [0, 1, 2], [120, 8, 95])``
        logs three rows of ``pairs/inliers`` at ``pair`` = 0, 1 and 2.
        """

    def bars(self, path: str, values: Sequence[float]) -> None:
        """A bar chart: one bar per value, in order (name them in a text document)."""

    def text(self, path: str, text: str, *, markdown: bool = True) -> None:
        """A text document (Markdown unless ``markdown=False``)."""

    def flush(self) -> None:
        """Wait until everything logged so far has been handed to the sink (encoded and sent)."""

    def close(self) -> None:
        """Finish: flush and release the sink. Idempotent."""

    def __enter__(self) -> Observer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class NullObserver(Observer):
    """The disabled observer: receives nothing and costs nothing (:data:`NULL_OBSERVER`)."""

    def __repr__(self) -> str:
        return "NULL_OBSERVER"


#: The default observer of every stage: disabled.
NULL_OBSERVER: Observer = NullObserver()


class _Scoped(Observer):
    """A view of an observer that prefixes every entity path."""

    def __init__(self, parent: Observer, prefix: str) -> None:
        self._parent = parent
        self._prefix = prefix.strip("/")
        self.enabled = parent.enabled

    def _join(self, path: str) -> str:
        path = path.strip("/")
        return f"{self._prefix}/{path}" if path else self._prefix

    def scoped(self, prefix: str) -> Observer:
        return _Scoped(self._parent, self._join(prefix))

    def step(self, timeline: str, value: int) -> None:
        self._parent.step(timeline, value)

    def image(self, path: str, image: np.ndarray, **kw: Any) -> None:
        self._parent.image(self._join(path), image, **kw)

    def points(self, path: str, xy: np.ndarray, **kw: Any) -> None:
        self._parent.points(self._join(path), xy, **kw)

    def lines(self, path: str, strips: np.ndarray | Sequence[np.ndarray], **kw: Any) -> None:
        self._parent.lines(self._join(path), strips, **kw)

    def boxes(self, path: str, mins: np.ndarray, sizes: np.ndarray, **kw: Any) -> None:
        self._parent.boxes(self._join(path), mins, sizes, **kw)

    def scalar(self, path: str, value: float) -> None:
        self._parent.scalar(self._join(path), value)

    def series(self, path: str, timeline: str, steps: Sequence[int], values: Sequence[float]) -> None:
        self._parent.series(self._join(path), timeline, steps, values)

    def bars(self, path: str, values: Sequence[float]) -> None:
        self._parent.bars(self._join(path), values)

    def flush(self) -> None:
        self._parent.flush()

    def text(self, path: str, text: str, **kw: Any) -> None:
        self._parent.text(self._join(path), text, **kw)

    def __repr__(self) -> str:
        return f"{self._parent!r}.scoped({self._prefix!r})"


# --------------------------------------------------------------------------------------
# Hooks of ahfd.extract: one per stage, each a no-op on a disabled observer.
# --------------------------------------------------------------------------------------


def gray_u8(image: np.ndarray) -> np.ndarray:
    """An 8-bit grey version of any supported image (float grey in [0, 1] included)."""
    gray = image if image.dtype == np.float32 and image.ndim == 2 else to_gray_float(image)
    return cv2.convertScaleAbs(gray, alpha=255.0)


def log_preprocessed(observer: Observer, gray: np.ndarray, pre: Preprocessed) -> None:
    """``input`` (the grey input) and ``preprocessed`` (smoothed, contrast-enhanced) images.

    Parameters
    ----------
    observer : Observer
    gray : (H, W) float32
        The grey input in [0, 1].
    pre : Preprocessed
    """
    if not observer.enabled:
        return
    observer.image("input", gray_u8(gray))
    observer.image("preprocessed", pre.image_u8)


def log_detections(observer: Observer, det: Detections, size: tuple[int, int]) -> None:
    """The block entropy map as a heat image (``entropy/heat``) and the blocks that passed T_H
    (``entropy/selected``).

    Parameters
    ----------
    observer : Observer
    det : Detections
    size : (int, int)
        (height, width) of the image.
    """
    if not observer.enabled:
        return
    h, w = size
    b = det.entropy.block_size
    entropy = det.entropy.entropy
    top = max(float(entropy.max(initial=0.0)), float(np.nan_to_num(det.entropy_threshold)), 1e-6)
    levels = np.clip(np.rint(entropy * (255.0 / top)), 0, 255).astype(np.uint8)
    heat = _inferno()[levels]  # (By, Bx, 3) BGR, one pixel per block
    # Coarse pixels of side p tile both the blocks and the image (partial edge blocks included):
    # the heat image is (H/p, W/p), e.g. one pixel per block for a 512 px image and 32 px blocks.
    p = math.gcd(b, h, w)
    heat = np.repeat(np.repeat(heat, b // p, axis=0), b // p, axis=1)[: h // p, : w // p]
    observer.image(
        "entropy/heat", np.ascontiguousarray(heat), pixel_size=p, opacity=HEAT_OPACITY, draw_order=-5.0
    )
    rows, cols = np.nonzero(det.selected)
    left, top_edge = cols * b, rows * b
    sizes = np.stack([np.minimum(b, w - left), np.minimum(b, h - top_edge)], axis=1).astype(np.float32)
    mins = np.stack([left, top_edge], axis=1).astype(np.float32) - 0.5  # pixel edges, OpenCV convention
    observer.boxes("entropy/selected", mins, sizes, colors=SELECTED_RGB, radii=0.5)


@functools.cache
def _inferno() -> np.ndarray:
    """OpenCV's inferno colour map as a (256, 3) BGR table (applyColorMap rebuilds it every call)."""
    return cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_INFERNO)[:, 0]


def log_features(observer: Observer, features: Features) -> None:
    """Keypoints per branch (``keypoints/corner``, ``keypoints/blob``; radius = SURF scale s)
    and the adaptive choices (``adaptive`` as text, ``adaptive/<name>`` as scalars).

    Parameters
    ----------
    observer : Observer
    features : Features
    """
    if not observer.enabled:
        return
    for branch, name in BRANCH_NAMES.items():
        mine = features.branch == branch
        xy, scale = features.xy[mine], features.scale[mine]
        observer.points(f"keypoints/{name}", xy, radii=scale, colors=BRANCH_RGB[branch])
    counts = features.counts()
    rows = [
        ("keypoints", f"{len(features)} ({counts['corner']} corners, {counts['blob']} blobs)"),
        ("image", f"{features.image_size[1]} x {features.image_size[0]} px"),
    ]
    a = features.adaptive
    if a is not None:
        rows += [
            ("noise sigma", f"{a.noise_sigma:.4f}"),
            ("smoothing sigma", f"{a.smoothing_sigma:.3f} px"),
            ("contrast", a.contrast),
            ("T_H (entropy threshold)", f"{a.entropy_threshold:.3f} bits"),
            ("blocks selected", f"{a.blocks_selected} / {a.blocks_total}"),
        ]
        observer.scalar("adaptive/noise_sigma", a.noise_sigma)
        observer.scalar("adaptive/smoothing_sigma", a.smoothing_sigma)
        observer.scalar("adaptive/entropy_threshold", a.entropy_threshold)
        observer.scalar("adaptive/blocks_selected_share", a.blocks_selected / max(a.blocks_total, 1))
    observer.text("adaptive", table("Adaptive choices", rows))


def table(title: str, rows: Sequence[tuple[str, str]]) -> str:
    """A two-column Markdown table headed ``title``, for :meth:`Observer.text`."""
    lines = [f"### {title}", "", "| | |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in rows]
    return "\n".join(lines) + "\n"
