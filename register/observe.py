"""What a registration shows to a viewer (entity paths in ``docs/rerun.md``, under ``register/``)."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ahfd.observe import INLIER_RGB, OUTLINE_RGB, Observer, gray_u8, table

from .io import checkerboard, warp_moving
from .types import Registration

__all__ = ["batch_blueprint", "log_batch_row", "log_batch_summary", "log_registration", "register_blueprint"]


def log_registration(observer: Observer, fixed: np.ndarray, moving: np.ndarray, result: Registration) -> None:
    """Fixed, moving, warped moving, a checkerboard, the inliers and the metrics before and after.

    Through :func:`_log_images` under ``register/``, plus ``register/fixed/outline``
    (the moving image's border in the fixed frame) and ``register/summary`` (status, reasons, TRE).
    A failed registration shows the moving image unwarped (its identity transform).
    """
    if not observer.enabled:
        return
    obs = observer.scoped("register")
    metrics = {
        name: (getattr(result.before, name), getattr(result.after, name))
        for name in ("ncc", "mi", "fraction")
    }
    if result.tre is not None:
        metrics["median_tre_px"] = (float("nan"), result.tre.median)
    _log_images(obs, fixed, moving, warp_moving(moving, result), (result.fixed_xy, result.moving_xy), metrics)
    h, w = result.moving_size
    x, y = w - 0.5, h - 0.5
    corners = np.array([[-0.5, -0.5], [x, -0.5], [x, y], [-0.5, y], [-0.5, -0.5]], np.float64)
    # Each side as 32 segments, so that a spline's bending shows (a 3x3 model keeps them straight).
    t = np.linspace(0.0, 1.0, 33)[:-1, None]
    border = np.vstack([a + t * (b - a) for a, b in itertools.pairwise(corners)] + [corners[:1]])
    obs.lines("fixed/outline", [result.map_points(border).astype(np.float32)], colors=OUTLINE_RGB)
    lines = [
        f"**{result.status}** ({result.modality} modality, from {result.hypothesis}): {result.model}, "
        f"{result.inliers} inliers, {result.matches} ratio-test matches, RMSE {result.inlier_rmse:.2f} px",
        *(f"- {r}" for r in result.reasons),
    ]
    if result.views is not None:
        lines.append(result.views.summary())
    if result.tre is not None:
        lines.append(f"median TRE {result.tre.median:.2f} px (rTRE {result.tre.rtre:.2%})")
    obs.text("summary", "\n\n".join(lines))


def register_blueprint() -> Any:
    """The default viewer layout of ``ahfd register``.

    Fixed (with its inliers and the moving image's outline), warped and checkerboard on
    top, moving (with its inliers) below; a side column with the summary and metric
    texts (tabs) above a plot of the metrics before and after.

    Returns
    -------
    dict
        A layout description (``infra.rerun_observer.rrb``), built into a ``rerun.blueprint.Blueprint``
        where rerun is imported.
    """
    from infra.rerun_observer import rrb

    top = rrb.Horizontal(
        rrb.Spatial2DView(name="fixed", origin="register/fixed"),
        rrb.Spatial2DView(name="warped", origin="register/warped"),
        rrb.Spatial2DView(name="checkerboard", origin="register/checkerboard"),
    )
    main = rrb.Vertical(top, rrb.Spatial2DView(name="moving", origin="register/moving"), row_shares=[3, 2])
    side = rrb.Vertical(
        rrb.Tabs(
            rrb.TextDocumentView(name="summary", origin="register/summary"),
            rrb.TextDocumentView(name="metrics", origin="register/metrics"),
        ),
        rrb.TimeSeriesView(name="metrics before/after", origin="register/metrics"),
        row_shares=[2, 1],
    )
    return rrb.Blueprint(rrb.Horizontal(main, side, column_shares=[3, 1]), collapse_panels=False)


#: Per-pair numbers of ``ahfd register-batch`` logged as scalars (``register_batch/{metric}/{kind}``).
BATCH_METRICS = ("median_tre_px", "inliers", "time_s")


def _kind_path(kind: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in kind.lower()).strip("_") or "pairs"


def log_batch_row(observer: Observer, index: int, row: dict[str, Any]) -> None:
    """One finished pair of a batch: its numbers at step ``index`` of the ``pair`` timeline, per kind."""
    if not observer.enabled:
        return
    for metric in BATCH_METRICS:
        value = row.get(metric)
        if isinstance(value, (int, float)) and np.isfinite(value):
            observer.series(
                f"register_batch/{metric}/{_kind_path(row['kind'])}", "pair", [index], [float(value)]
            )


def log_batch_summary(observer: Observer, rows: Sequence[dict[str, Any]]) -> None:
    """``register_batch/summary``: every pair's status, TRE and time as a Markdown table."""
    if not observer.enabled:
        return
    lines = ["| pair | kind | status | median TRE (px) | time (s) |", "|---|---|---|---|---|"]
    for r in rows:
        tre = "-" if r.get("median_tre_px") is None else f"{r['median_tre_px']:.2f}"
        t = "-" if r.get("time_s") is None else f"{r['time_s']:.2f}"
        lines.append(f"| {r['name']} | {r['kind']} | {r['status']} | {tre} | {t} |")
    observer.text("register_batch/summary", "\n".join(lines) + "\n")


def batch_blueprint() -> Any:
    """The default viewer layout of ``ahfd register-batch``: one plot per metric (a curve per
    kind on the ``pair`` timeline) beside the summary table."""
    from infra.rerun_observer import rrb

    plots = [rrb.TimeSeriesView(name=m, origin=f"register_batch/{m}") for m in BATCH_METRICS]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*plots), rrb.TextDocumentView(name="summary", origin="register_batch/summary")
        ),
        rrb.TimePanel(timeline="pair"),
        collapse_panels=False,
    )


def _log_images(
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
        observer.text("metrics", table("Registration", rows))
        for name, (before, after) in metrics.items():
            observer.scalar(f"metrics/{name}/before", before)
            observer.scalar(f"metrics/{name}/after", after)
