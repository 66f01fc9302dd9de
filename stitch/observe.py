"""What the stitcher shows to an :class:`~ahfd.observe.Observer` (entity paths in ``docs/rerun.md``).

:meth:`stitch.Stitcher.stitch` calls two hooks, each guarded by ``observer.enabled``
so that a disabled observer costs one attribute test:

- :func:`log_pairs` after pairwise matching: per-pair matches, inliers and
  confidence as scalars on the ``pair`` timeline, and a table of the pairs
  (logged before the match graph is cut, so a stitch that fails there still shows them);
- :func:`log_stitch` at the end: the panorama with each image's footprint (its
  warped border), the match graph drawn on that layout, stage times (scalars on the
  ``stage`` timeline and a bar chart) and a summary.

Each image's detection (``detect/<name>/...``) is logged by :func:`ahfd.extract`
through ``observer.scoped("detect/<name>")``. :func:`stitch_blueprint` lays all of it out.
Geometry is (x, y) panorama pixels, OpenCV convention, as the observer verbs expect.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from ahfd.observe import INLIER_RGB, OUTLIER_RGB, Observer

from .config import StitchConfig
from .types import PairFit, StitchReport, ViewRetry
from .warp import scaled_k, warp_scale

__all__ = [
    "FOOTPRINT_RGB",
    "footprints",
    "log_pairs",
    "log_stitch",
    "stitch_blueprint",
]

#: Footprint outline colours (RGB), one per used image in turn.
FOOTPRINT_RGB = (
    (255, 230, 0),
    (0, 200, 255),
    (255, 90, 200),
    (120, 255, 120),
    (255, 140, 0),
    (160, 120, 255),
)
#: Points per side of an image's border when it is warped onto the panorama surface
#: (the border of a cylindrical or spherical projection is curved).
BORDER_SAMPLES = 16
#: Panoramas with more pixels than this are logged downscaled to at most
#: :data:`PANORAMA_SIDE` pixels a side, JPEG-compressed at :data:`PANORAMA_JPEG`;
#: footprints and graph stay in full panorama pixels (the image is scaled back).
PANORAMA_RAW_PIXELS = 1_500_000
PANORAMA_SIDE = 2048
PANORAMA_JPEG = 90
#: Colour (RGB) of the graph's nodes.
NODE_RGB = (255, 255, 255)


def log_pairs(
    observer: Observer, names: Sequence[str], fits: Sequence[PairFit], views: Sequence[ViewRetry] = ()
) -> None:
    """Per-pair ``stitch/pairs/{matches,inliers,confidence}`` on the ``pair`` timeline, and the
    ``stitch/pairs`` table.

    Step k of the ``pair`` timeline is the k-th pair of ``fits`` (the order of
    ``StitchReport.pairs``).

    Parameters
    ----------
    observer : Observer
    names : sequence of str
        Image names, indexed by ``PairFit.i`` and ``PairFit.j``.
    fits : sequence of PairFit
    views : sequence of ViewRetry
        The pairs matched again on synthetic views: a table after the pairs' when there are any.
    """
    if not observer.enabled:
        return
    if fits:
        steps = list(range(len(fits)))
        observer.series("stitch/pairs/matches", "pair", steps, [f.matches for f in fits])
        observer.series("stitch/pairs/inliers", "pair", steps, [f.inliers for f in fits])
        observer.series("stitch/pairs/confidence", "pair", steps, [f.confidence for f in fits])
    lines = [
        "### Pairs",
        "",
        "| pair | images | matches | inliers | confidence |",
        "| --- | --- | --- | --- | --- |",
    ]
    lines += [
        f"| {k} | {names[f.i]} - {names[f.j]} | {f.matches} | {f.inliers} | "
        f"{f.confidence:.3f}{' (duplicate)' if f.duplicate else ''} |"
        for k, f in enumerate(fits)
    ]
    if views:
        lines += [
            "",
            "### View synthesis (the plain match left an image out)",
            "",
            "| images | verified | views | view pairs tried | inliers (plain) | seconds |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        lines += [
            f"| {v.images[0]} - {v.images[1]} | {'yes' if v.verified else 'no'} | "
            f"{' / '.join(v.views) if v.views else '-'} | {v.tried} | {v.inliers} ({v.plain_inliers}) | "
            f"{v.seconds:.2f} |"
            for v in views
        ]
    observer.text("stitch/pairs", "\n".join(lines) + "\n")


def footprints(
    cameras: Sequence[cv2.detail.CameraParams],
    sizes: Sequence[tuple[int, int]],
    scales: tuple[float, float],
    surface: str,
    origin: tuple[int, int] = (0, 0),
) -> tuple[list[np.ndarray], np.ndarray]:
    """Each image's border and centre on the composed panorama.

    Parameters
    ----------
    cameras : sequence of cv2.detail.CameraParams
        Final cameras of the used images, at the work scale.
    sizes : sequence of (int, int)
        Full-resolution (height, width) of the used images.
    scales : (float, float)
        Work scale and compose scale (relative to full resolution).
    surface : str
        The warper's projection surface.
    origin : (int, int)
        Top-left (x, y) of the crop on the uncropped panorama ((0, 0) without a crop).

    Returns
    -------
    outlines : list of (4 * BORDER_SAMPLES + 1, 2) float32
        Closed polylines, (x, y) panorama pixels (OpenCV convention).
    centres : (N, 2) float32
        Where each image's centre pixel lands.
    """
    work_scale, compose_scale = scales
    aspect = compose_scale / work_scale
    warper = cv2.PyRotationWarper(surface, warp_scale(cameras) * aspect)
    composed = [(round(h * compose_scale), round(w * compose_scale)) for h, w in sizes]
    kmats = [scaled_k(c, aspect) for c in cameras]
    rois = [warper.warpRoi((w, h), k, c.R) for c, k, (h, w) in zip(cameras, kmats, composed, strict=True)]
    shift = np.array([min(r[0] for r in rois) + origin[0], min(r[1] for r in rois) + origin[1]], np.float32)
    t = np.linspace(0.0, 1.0, BORDER_SAMPLES, endpoint=False)
    outlines, centres = [], []
    for cam, kmat, (h, w) in zip(cameras, kmats, composed, strict=True):
        x0, y0, x1, y1 = -0.5, -0.5, w - 0.5, h - 0.5  # pixel edges
        border = np.concatenate(
            [
                np.stack([x0 + (x1 - x0) * t, np.full_like(t, y0)], 1),
                np.stack([np.full_like(t, x1), y0 + (y1 - y0) * t], 1),
                np.stack([x1 - (x1 - x0) * t, np.full_like(t, y1)], 1),
                np.stack([np.full_like(t, x0), y1 - (y1 - y0) * t], 1),
                [[x0, y0]],
            ]
        )
        warped = [warper.warpPoint((float(x), float(y)), kmat, cam.R) for x, y in border]
        outlines.append(np.asarray(warped, np.float32) - shift)
        centre = warper.warpPoint(((w - 1) * 0.5, (h - 1) * 0.5), kmat, cam.R)
        centres.append(np.array(centre, np.float32) - shift)
    return outlines, np.asarray(centres, np.float32).reshape(-1, 2)


def log_stitch(
    observer: Observer,
    report: StitchReport,
    panorama: np.ndarray,
    cameras: Sequence[cv2.detail.CameraParams],
    sizes: Sequence[tuple[int, int]],
    scales: tuple[float, float],
    origin: tuple[int, int],
    config: StitchConfig,
) -> None:
    """The result of a stitch.

    Logs ``stitch/panorama/image``, ``stitch/panorama/footprints`` (one closed
    outline per used image), ``stitch/panorama/graph/nodes`` (image centres) and
    ``stitch/panorama/graph/edges`` (one segment per matched pair of used images,
    green when confident, red otherwise, labelled with the confidence), the stage
    times (``stitch/timings`` bar chart and ``stitch/timings/<stage>`` scalars on the
    ``stage`` timeline) and ``stitch/summary``.

    Parameters
    ----------
    observer : Observer
    report : StitchReport
    panorama : (H, W, 3) uint8
        The panorama as returned (cropped if the crop is on).
    cameras : sequence of cv2.detail.CameraParams
        Final cameras of ``report.images_used``, in that order.
    sizes : sequence of (int, int)
        Full-resolution (height, width) of the used images.
    scales : (float, float)
        Work scale and compose scale.
    origin : (int, int)
        Top-left (x, y) of the crop on the uncropped panorama.
    config : StitchConfig
    """
    if not observer.enabled:
        return
    h, w = panorama.shape[:2]
    if h * w > PANORAMA_RAW_PIXELS:
        factor = max(h, w) / PANORAMA_SIDE
        side = (max(1, round(w / factor)), max(1, round(h / factor)))
        small = cv2.resize(panorama, side, interpolation=cv2.INTER_AREA)
        scale = w / small.shape[1]
        observer.image("stitch/panorama/image", small, pixel_size=scale, jpeg_quality=PANORAMA_JPEG)
    else:
        observer.image("stitch/panorama/image", panorama)
    outlines, centres = footprints(cameras, sizes, scales, config.surface, origin)
    names = report.images_used
    colors = [FOOTPRINT_RGB[k % len(FOOTPRINT_RGB)] for k in range(len(names))]
    observer.lines("stitch/panorama/footprints", outlines, colors=colors, radii=1.5, labels=list(names))
    observer.points("stitch/panorama/graph/nodes", centres, radii=4.0, colors=NODE_RGB, labels=list(names))
    where = {name: k for k, name in enumerate(names)}
    used = [p for p in report.pairs if p.images[0] in where and p.images[1] in where and p.inliers > 0]
    segments = np.array(
        [[centres[where[p.images[0]]], centres[where[p.images[1]]]] for p in used], np.float32
    ).reshape(-1, 2, 2)
    confident = [p.confidence >= config.confidence_threshold for p in used]
    observer.lines(
        "stitch/panorama/graph/edges",
        segments,
        colors=[INLIER_RGB if c else OUTLIER_RGB for c in confident],
        radii=1.0,
        labels=[f"{p.confidence:.2f} ({p.inliers}/{p.matches})" for p in used],
    )
    stages = [(k, v) for k, v in report.timings_s.items() if k != "total"]
    observer.bars("stitch/timings", [v for _, v in stages])
    for n, (stage, seconds) in enumerate(stages):
        observer.series(f"stitch/timings/{stage}", "stage", [n], [seconds])
    observer.text("stitch/summary", summary(report, config))


def summary(report: StitchReport, config: StitchConfig) -> str:
    """The ``stitch/summary`` document: outcome, images, stage times."""
    rows = [
        ("status", report.status),
        ("mode", f"{report.mode} ({report.warper})"),
        ("size", f"{report.size[1]} x {report.size[0]} px"),
        ("images used", ", ".join(report.images_used)),
        ("reprojection error", f"{report.reprojection_error_px:.2f} px"),
        ("confidence threshold", f"{config.confidence_threshold:g}"),
    ]
    rows += [(f"dropped {d.image}", d.reason) for d in report.images_dropped]
    lines = ["### Stitch", "", "| | |", "| --- | --- |", *(f"| {k} | {v} |" for k, v in rows)]
    total = report.timings_s.get("total", math.nan)
    lines += ["", "### Stage times", "", "| step | stage | s |", "| --- | --- | --- |"]
    lines += [
        f"| {n} | {k} | {v:.4f} |"
        for n, (k, v) in enumerate((k, v) for k, v in report.timings_s.items() if k != "total")
    ]
    lines.append(f"| | total | {total:.4f} |")
    return "\n".join(lines) + "\n"


def stitch_blueprint(images: Sequence[str]) -> Any:
    """The default viewer layout of ``ahfd stitch``.

    The panorama with footprints and match graph on top, each image's detection
    tabs below (:func:`infra.rerun_observer.detection_view`); a side column with the
    summary, pair and detection texts (tabs), the pair scalars (on the ``pair``
    timeline, which the time panel starts on) and the stage times (bar chart).

    Parameters
    ----------
    images : sequence of str
        Image names (``detect/<name>``).

    Returns
    -------
    dict
        A layout description (``infra.rerun_observer.rrb``), built into a ``rerun.blueprint.Blueprint``
        where rerun is imported.
    """
    from infra.rerun_observer import detection_view, rrb

    panorama = rrb.Spatial2DView(name="panorama", origin="stitch/panorama")
    rows = [panorama]
    if images:
        views = [detection_view(n) for n in images]
        rows.append(rrb.Horizontal(*views) if len(views) <= 4 else rrb.Grid(*views))
    main = rrb.Vertical(*rows, row_shares=[3, 2][: len(rows)])
    texts = rrb.Tabs(
        rrb.TextDocumentView(name="summary", origin="stitch/summary"),
        rrb.TextDocumentView(name="pairs", origin="stitch/pairs"),
        *(rrb.TextDocumentView(name=f"{n}: adaptive", origin=f"detect/{n}/adaptive") for n in images),
        name="text",
    )
    pairs = rrb.TimeSeriesView(
        name="pairs (timeline: pair)",
        origin="stitch/pairs",
        interaction=rrb.PlotInteraction(points_display="Always"),
    )
    stages = rrb.BarChartView(name="stage times (s)", origin="stitch/timings", contents="$origin")
    side = rrb.Vertical(texts, pairs, stages, row_shares=[2, 1, 1])
    return rrb.Blueprint(
        rrb.Horizontal(main, side, column_shares=[3, 1]),
        rrb.TimePanel(timeline="pair"),
        collapse_panels=False,
    )
