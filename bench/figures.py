"""The benchmark's PNG figures (matplotlib, the ``[bench]`` extra): bar charts of the synthetic pairs
and the real pairs' homography accuracy against the corner-error threshold.

Each figure is an entry of :data:`FIGURES` (bar charts) or :data:`CURVE_FIGURE`;
:func:`write_figures` draws those the report has rows for.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from infra.extras import require

from .methods import is_baseline
from .results import BenchReport, PairResult
from .tables import CURVE_THRESHOLDS, curves, group_names, keypoints, label, select

__all__ = ["CURVE_FIGURE", "FIGURES", "BarFigure", "write_figures"]


@dataclass(frozen=True)
class BarFigure:
    """A bar chart of one per-pair value on the synthetic pairs: a bar per (transformation, method).

    Attributes
    ----------
    file : str
        File name in the output folder.
    title, ylabel : str
    value : callable
        ``PairResult -> float``; non-finite values are left out.
    aggregate : callable
        ``np.mean`` or ``np.median`` over the source images (the bar); whiskers show min and max.
    """

    file: str
    title: str
    ylabel: str
    value: Callable[[PairResult], float]
    aggregate: Callable[[np.ndarray], Any]


#: The bar charts, in the order of the report's file list.
FIGURES: tuple[BarFigure, ...] = (
    BarFigure(
        "fig7_keypoints.png", "Detected keypoints per image (synthetic)", "keypoints", keypoints, np.mean
    ),
    BarFigure(
        "fig8_matching_accuracy.png",
        "Matching accuracy at 3 px (synthetic)",
        "accuracy (%)",
        lambda r: 100 * r.metrics.accuracy,
        np.mean,
    ),
    BarFigure(
        "fig9_time.png",
        "Time per pair: detect+describe both + match, wall clock (synthetic)",
        "seconds",
        lambda r: r.timing.pair,
        np.median,
    ),
    BarFigure(
        "fig10_entropy_coverage.png",
        "Entropy coverage (synthetic)",
        "coverage (%)",
        lambda r: 100 * r.metrics.entropy_coverage,
        np.mean,
    ),
)
#: The real pairs' share of correct homographies against the threshold, one panel per kind and "all".
CURVE_FIGURE = "real_homography_accuracy.png"


def _pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend; one line naming the ``pip install`` if it is missing."""
    require("bench", "ahfd bench")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _bar_chart(report: BenchReport, path: Path, figure: BarFigure) -> None:
    plt = _pyplot()
    groups = group_names(report.rows, "synthetic")
    methods = report.methods
    width = 0.8 / max(1, len(methods))
    fig, ax = plt.subplots(figsize=(max(8.0, 1.4 * len(groups) + 2), 4.8))
    x = np.arange(len(groups))
    for i, method in enumerate(methods):
        centre, low, high = [], [], []
        for g in groups:
            vs = np.array([figure.value(r) for r in select(report.rows, "synthetic", method, g)], float)
            vs = vs[np.isfinite(vs)]
            c = float(figure.aggregate(vs)) if vs.size else np.nan
            centre.append(c)
            low.append(c - vs.min() if vs.size else 0.0)
            high.append(vs.max() - c if vs.size else 0.0)
        ax.bar(
            x + (i - (len(methods) - 1) / 2) * width,
            centre,
            width,
            yerr=[low, high],
            capsize=2,
            label=label(method),
            error_kw={"elinewidth": 0.6},
        )
    ax.set_xticks(x, groups)
    ax.set_ylabel(figure.ylabel)
    aggregate = figure.aggregate.__name__
    ax.set_title(f"{figure.title}\nbars: {aggregate} over source images, whiskers: min-max", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=min(5, len(methods)), loc="upper center", bbox_to_anchor=(0.5, -0.08))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _curve_chart(report: BenchReport, path: Path) -> None:
    plt = _pyplot()
    shares = curves(report, "real")
    panels = list(shares)
    cols = min(3, len(panels))
    nrows = -(-len(panels) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.6 * nrows), squeeze=False)
    for ax, group in zip(axes.ravel(), panels, strict=False):
        for method, share in shares[group].items():
            ax.plot(
                CURVE_THRESHOLDS,
                np.asarray(share) * 100,
                label=label(method),
                linestyle="--" if is_baseline(method) else "-",
                drawstyle="steps-post",
            )
        n = len(select(report.rows, "real", report.methods[0], None if group == "all" else group))
        ax.set_title(f"{group} ({n} pairs)", fontsize=9)
        ax.set_xlabel("corner error threshold (px)")
        ax.set_ylabel("pairs within threshold (%)")
        ax.set_xlim(0, 10)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(panels) :]:
        ax.axis("off")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(5, len(labels)), fontsize=8)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_figures(report: BenchReport, folder: Path) -> list[str]:
    """Draw into ``folder`` the bar charts (if there are synthetic rows) and the curves (if real rows).

    Returns
    -------
    list of str
        The file names written.

    Raises
    ------
    infra.errors.MissingExtraError
        When matplotlib (the ``[bench]`` extra) is not installed.
    """
    written = []
    if any(r.protocol == "synthetic" for r in report.rows):
        for figure in FIGURES:
            _bar_chart(report, folder / figure.file, figure)
            written.append(figure.file)
    if any(r.protocol == "real" for r in report.rows):
        _curve_chart(report, folder / CURVE_FIGURE)
        written.append(CURVE_FIGURE)
    return written
