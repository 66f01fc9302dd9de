"""Observers: what the pipeline stages show to a viewer while they run.

A stage that has something worth looking at calls a few generic verbs on the
:class:`Observer` it was given (``image``, ``points``, ``lines``, ``boxes``,
``scalar``, ``series``, ``bars``, ``text``, ``step``). The default, :data:`NULL_OBSERVER`, is
disabled: every ``log_*`` hook below returns at once when ``observer.enabled``
is false, so that the pipeline builds nothing it would throw away.

This module never imports a viewer. The rerun implementation lives in
:mod:`ahfd.rerun_observer`; tests and other tools may subclass :class:`Observer`.

Conventions of every verb:

- ``path`` is an entity path relative to the observer's scope
  (:meth:`Observer.scoped`), parts separated by ``/``.
- Coordinates are (x, y) float32 pixels in OpenCV's convention (integers are
  pixel centres, (0, 0) is the centre of the top-left pixel); an observer
  converts them to its viewer's convention.
- Images are ``(H, W)`` grey, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA, uint8.
- Colours are RGB or RGBA uint8, one per item or one for all.

The hooks ``log_preprocessed``, ``log_detections`` and ``log_features`` are what
:func:`ahfd.extract` calls after each stage; :func:`log_match` shows a matched
pair with its homography, :func:`log_registration` a registration. Entity paths are
listed in ``docs/rerun.md``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from .image import to_gray_float
from .types import BLOB, CORNER, Features, Matches

if TYPE_CHECKING:
    from .detect import Detections
    from .preprocess import Preprocessed

__all__ = [
    "BRANCH_RGB",
    "NULL_OBSERVER",
    "NullObserver",
    "Observer",
    "checkerboard",
    "log_detections",
    "log_features",
    "log_match",
    "log_preprocessed",
    "log_registration",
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
    observer.text("adaptive", _table("Adaptive choices", rows))


def _table(title: str, rows: Sequence[tuple[str, str]]) -> str:
    """A two-column Markdown table."""
    lines = [f"### {title}", "", "| | |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in rows]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------
# A matched pair.
# --------------------------------------------------------------------------------------


def side_by_side(image1: np.ndarray, image2: np.ndarray) -> tuple[np.ndarray, float]:
    """Both images as 8-bit grey side by side, tops aligned; and image 2's x offset."""
    g1, g2 = gray_u8(image1), gray_u8(image2)
    h = max(g1.shape[0], g2.shape[0])
    canvas = np.zeros((h, g1.shape[1] + g2.shape[1]), np.uint8)
    canvas[: g1.shape[0], : g1.shape[1]] = g1
    canvas[: g2.shape[0], g1.shape[1] :] = g2
    return canvas, float(g1.shape[1])


def log_match(
    observer: Observer,
    images: tuple[np.ndarray, np.ndarray],
    features: tuple[Features, Features],
    matches: Matches,
    H: np.ndarray | None = None,  # noqa: N803 (the usual name of a homography)
    inliers: np.ndarray | None = None,
    verified: bool | None = None,
) -> None:
    """Both images side by side (``images``), the matches as lines (``inliers``, ``outliers``),
    image 1's border mapped into image 2 by ``H`` (``outline``) and a ``summary``.

    Parameters
    ----------
    observer : Observer
    images : (ndarray, ndarray)
        The two images, any supported dtype and layout.
    features : (Features, Features)
    matches : Matches
    H : (3, 3), optional
        ``x2 ~ H x1``; without it there is no outline.
    inliers : (M,) bool, optional
        Inlier flag per match; without it every match is drawn as an outlier.
    verified : bool, optional
        Whether the caller trusts ``H`` (enough inliers); shown in the summary.
    """
    if not observer.enabled:
        return
    canvas, dx = side_by_side(*images)
    observer.image("images", canvas)
    xy1, xy2 = matches.points(*features)
    strips = np.stack([xy1, xy2 + np.float32([dx, 0.0])], axis=1).astype(np.float32)  # (M, 2, 2)
    good = np.zeros(len(matches), bool) if inliers is None else np.asarray(inliers, bool)
    observer.lines("inliers", strips[good], colors=INLIER_RGB, radii=0.6)
    observer.lines("outliers", strips[~good], colors=OUTLIER_RGB, radii=0.4)
    h1, w1 = features[0].image_size
    if H is not None:
        border = np.float64([[-0.5, -0.5], [w1 - 0.5, -0.5], [w1 - 0.5, h1 - 0.5], [-0.5, h1 - 0.5]])
        warped = cv2.perspectiveTransform(border.reshape(-1, 1, 2), np.asarray(H, np.float64)).reshape(-1, 2)
        outline = np.vstack([warped, warped[:1]]).astype(np.float32) + np.float32([dx, 0.0])
        observer.lines("outline", [outline], colors=OUTLINE_RGB, radii=1.0)
    n, k = len(matches), int(good.sum())
    rows = [
        ("matches", f"{n} of {matches.candidates} candidates"),
        ("tau (ratio threshold)", f"{matches.tau:.3f}"),
        ("inliers", f"{k} ({k / n:.0%})" if n else "0"),
        ("homography", "none" if H is None else _matrix(H)),
    ]
    if verified is not None:
        rows.append(("verified", "yes" if verified else "no (too few inliers)"))
    observer.text("summary", _table("Matching", rows))
    observer.scalar("summary/tau", matches.tau)
    observer.scalar("summary/inlier_share", k / n if n else 0.0)


def _matrix(h: np.ndarray) -> str:
    return "<br>".join("[" + ", ".join(f"{v:.5g}" for v in row) + "]" for row in np.asarray(h).tolist())


# --------------------------------------------------------------------------------------
# A registration.
# --------------------------------------------------------------------------------------


def checkerboard(fixed: np.ndarray, warped: np.ndarray, tiles: int = 8) -> np.ndarray:
    """Grey tiles of ``fixed`` and ``warped`` alternating, ``tiles`` along the longer side.

    Parameters
    ----------
    fixed, warped : ndarray
        Same height and width, any supported dtype and layout.
    tiles : int

    Returns
    -------
    (H, W) uint8
    """
    a, b = gray_u8(fixed), gray_u8(warped)
    if a.shape != b.shape:
        raise ValueError(f"checkerboard: fixed is {a.shape}, warped {b.shape}; give images of one size")
    side = max(1, math.ceil(max(a.shape) / max(1, tiles)))
    rows = (np.arange(a.shape[0]) // side)[:, None]
    cols = (np.arange(a.shape[1]) // side)[None, :]
    return np.where((rows + cols) % 2 == 0, a, b)


def log_registration(
    observer: Observer,
    fixed: np.ndarray,
    moving: np.ndarray,
    warped: np.ndarray,
    inliers: tuple[np.ndarray, np.ndarray] | None = None,
    metrics: Mapping[str, tuple[float, float]] | None = None,
) -> None:
    """A registration: ``fixed``, ``moving`` and ``warped`` images, a ``checkerboard`` of fixed and
    warped, the inliers (``fixed/inliers``, ``moving/inliers``) and the ``metrics`` before and after.

    Parameters
    ----------
    observer : Observer
        Scoped by the caller, e.g. ``observer.scoped("register/pair")``.
    fixed, moving : ndarray
        The two inputs (grey, BGR or BGRA, any supported dtype).
    warped : ndarray
        ``moving`` warped onto ``fixed`` (the fixed image's height and width).
    inliers : ((N, 2), (N, 2)), optional
        Matched (x, y) points kept by the fit, in the fixed and in the moving image.
    metrics : mapping of str to (float, float), optional
        Each metric's value before and after registration, e.g. ``{"ncc": (0.41, 0.93)}``;
        logged as ``metrics/<name>/before`` and ``metrics/<name>/after`` and as a table.
    """
    if not observer.enabled:
        return
    for name, image in (("fixed", fixed), ("moving", moving), ("warped", warped)):
        observer.image(name, image if image.dtype == np.uint8 else gray_u8(image))
    observer.image("checkerboard", checkerboard(fixed, warped))
    if inliers is not None:
        xy_fixed, xy_moving = (np.asarray(p, np.float32).reshape(-1, 2) for p in inliers)
        observer.points("fixed/inliers", xy_fixed, radii=2.0, colors=INLIER_RGB)
        observer.points("moving/inliers", xy_moving, radii=2.0, colors=INLIER_RGB)
    if metrics:
        rows = [(name, f"{before:.5g} -> {after:.5g}") for name, (before, after) in metrics.items()]
        if inliers is not None:
            rows.insert(0, ("inliers", str(len(xy_fixed))))
        observer.text("metrics", _table("Registration", rows))
        for name, (before, after) in metrics.items():
            observer.scalar(f"metrics/{name}/before", before)
            observer.scalar(f"metrics/{name}/after", after)
