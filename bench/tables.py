"""The benchmark's tables: a :class:`BenchReport`'s rows aggregated per method and group.

Aggregation over pairs: counts and rates are means of the per-pair values;
times are medians (per pair: detect+describe both images + match; per
image: detect+describe); homography accuracy is the share of pairs whose
corner error is at most the threshold (no homography counts as a failure).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import metrics
from .methods import METHODS, is_baseline
from .results import BenchReport, PairResult

__all__ = [
    "BY_SOURCE_COLUMNS",
    "CURVE_THRESHOLDS",
    "SYNTHETIC_COLUMNS",
    "SYNTHETIC_FORMATS",
    "Table",
    "curves",
    "group_names",
    "keypoints",
    "label",
    "real_formats",
    "real_table",
    "select",
    "source_names",
    "summary_table",
    "synthetic_by_source",
    "synthetic_table",
    "synthetic_wide",
]

#: Thresholds (px) of the accuracy-vs-threshold curves.
CURVE_THRESHOLDS = np.round(np.linspace(0.0, 10.0, 201), 2)


@dataclass(frozen=True)
class Table:
    """A rectangular table.

    Attributes
    ----------
    columns : tuple of str
    rows : tuple of tuples
        Cells are str, int or float (NaN when undefined).
    """

    columns: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]

    def csv(self) -> str:
        """CSV text (floats with full precision, NaN as empty)."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(self.columns)
        for row in self.rows:
            writer.writerow(["" if isinstance(v, float) and not math.isfinite(v) else v for v in row])
        return buf.getvalue()

    def markdown(self, formats: dict[str, str] | None = None) -> str:
        """GitHub Markdown; ``formats`` maps a column to a format spec (e.g. ``".1f"``)."""
        formats = formats or {}

        def cell(column: str, v: Any) -> str:
            if isinstance(v, float):
                return "–" if not math.isfinite(v) else format(v, formats.get(column, ".3g"))
            return str(v)

        lines = ["| " + " | ".join(self.columns) + " |", "|" + "|".join("---" for _ in self.columns) + "|"]
        lines += [
            "| " + " | ".join(cell(c, v) for c, v in zip(self.columns, row, strict=True)) + " |"
            for row in self.rows
        ]
        return "\n".join(lines) + "\n"

    def records(self) -> list[dict[str, Any]]:
        """Rows as dicts (for JSON)."""
        return [dict(zip(self.columns, row, strict=True)) for row in self.rows]


def label(method: str) -> str:
    """The method's label in tables and figures (its name if it is not in the table)."""
    return METHODS[method].label if method in METHODS else method


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def _median(values: Sequence[float]) -> float:
    return float(np.median(values)) if len(values) else float("nan")


def group_names(rows: Sequence[PairResult], protocol: str) -> list[str]:
    """The groups (transformation labels or manifest kinds) of ``protocol``, in order of appearance."""
    return list(dict.fromkeys(r.group for r in rows if r.protocol == protocol))


def select(
    rows: Sequence[PairResult], protocol: str, method: str, group: str | None = None
) -> list[PairResult]:
    """The rows of one protocol and method (and group, unless None)."""
    return [
        r
        for r in rows
        if r.protocol == protocol and r.method == method and (group is None or r.group == group)
    ]


def keypoints(r: PairResult) -> float:
    """Keypoints per image of one row (mean of the pair's two images)."""
    return 0.5 * (r.metrics.keypoints1 + r.metrics.keypoints2)


def _h_share(rs: Sequence[PairResult], t: float) -> float:
    return float(metrics.share_within(np.array([r.metrics.corner_error for r in rs]), np.array([t]))[0])


SYNTHETIC_COLUMNS = (
    "Method",
    "Transformation",
    "Pairs",
    "KP",
    "Matches",
    "Repeatability (%)",
    "Rep. top-1000 (%)",
    "Accuracy (%)",
    "FMK",
    "Entropy coverage (%)",
    "H correct @3px (%)",
    "Loc. error (px)",
    "Time (s)",
    "CPU (s)",
)
SYNTHETIC_FORMATS = {
    "KP": ".0f",
    "Matches": ".0f",
    "Repeatability (%)": ".1f",
    "Rep. top-1000 (%)": ".1f",
    "Accuracy (%)": ".1f",
    "FMK": ".3f",
    "Entropy coverage (%)": ".1f",
    "H correct @3px (%)": ".0f",
    "Loc. error (px)": ".2f",
    "Time (s)": ".3f",
    "CPU (s)": ".3f",
}


def _synthetic_cells(rs: Sequence[PairResult], px: float) -> tuple[Any, ...]:
    loc = [r.metrics.localisation_error for r in rs if math.isfinite(r.metrics.localisation_error)]
    return (
        len(rs),
        _mean([keypoints(r) for r in rs]),
        _mean([r.metrics.matches for r in rs]),
        100 * _mean([r.metrics.repeatability for r in rs]),
        100 * _mean([r.metrics.repeatability_top for r in rs]),
        100 * _mean([r.metrics.accuracy for r in rs]),
        _mean([r.metrics.fmk for r in rs]),
        100 * _mean([r.metrics.entropy_coverage for r in rs]),
        100 * _h_share(rs, px),
        _mean(loc),
        _median([r.timing.pair for r in rs]),
        _median([r.timing.cpu_pair for r in rs]),
    )


def synthetic_table(report: BenchReport) -> Table:
    """The paper's Table 1 layout: one row per (method, transformation), methods grouped."""
    rows = []
    for method in report.methods:
        for group in group_names(report.rows, "synthetic"):
            rs = select(report.rows, "synthetic", method, group)
            if rs:
                rows.append((label(method), group, *_synthetic_cells(rs, report.config.px)))
    return Table(SYNTHETIC_COLUMNS, tuple(rows))


def synthetic_wide(report: BenchReport) -> Table:
    """Rows = method, columns grouped by transformation (``"<transformation> | <metric>"``)."""
    groups = group_names(report.rows, "synthetic")
    measures = SYNTHETIC_COLUMNS[2:]
    columns = ("Method", *(f"{g} | {m}" for g in groups for m in measures))
    rows = []
    for method in report.methods:
        cells: list[Any] = [label(method)]
        for group in groups:
            rs = select(report.rows, "synthetic", method, group)
            cells += list(_synthetic_cells(rs, report.config.px)) if rs else [float("nan")] * len(measures)
        rows.append(tuple(cells))
    return Table(columns, tuple(rows))


BY_SOURCE_COLUMNS = (
    "Method",
    "Source",
    "Pairs",
    "KP",
    "Matches",
    "Repeatability (%)",
    "Accuracy (%)",
    "FMK",
    "Entropy coverage (%)",
    "H correct @3px (%)",
    "CPU (s)",
)


def synthetic_by_source(report: BenchReport) -> Table:
    """Synthetic pairs per (method, source image), all transformations pooled.

    Shows whether a mean is carried by one or two images (e.g. low-contrast
    sources on which fixed-threshold detectors find almost nothing).
    """
    sources = source_names(report)
    rows = []
    for method in report.methods:
        for source in sources:
            rs = [r for r in select(report.rows, "synthetic", method) if r.pair.rsplit("/", 1)[0] == source]
            if not rs:
                continue
            rows.append(
                (
                    label(method),
                    source,
                    len(rs),
                    _mean([keypoints(r) for r in rs]),
                    _mean([r.metrics.matches for r in rs]),
                    100 * _mean([r.metrics.repeatability for r in rs]),
                    100 * _mean([r.metrics.accuracy for r in rs]),
                    _mean([r.metrics.fmk for r in rs]),
                    100 * _mean([r.metrics.entropy_coverage for r in rs]),
                    100 * _h_share(rs, report.config.px),
                    _median([r.timing.cpu_pair for r in rs]),
                )
            )
    return Table(BY_SOURCE_COLUMNS, tuple(rows))


def _real_columns(thresholds: Sequence[float]) -> tuple[str, ...]:
    return (
        "Method",
        "Kind",
        "Pairs",
        *(f"H correct @{t:g}px (%)" for t in thresholds),
        "KP",
        "Matches",
        "Repeatability (%)",
        "Rep. top-1000 (%)",
        "Accuracy (%)",
        "FMK",
        "Entropy coverage (%)",
        "Time/image (s)",
        "CPU/image (s)",
    )


def real_table(report: BenchReport) -> Table:
    """Real pairs: one row per (method, kind) plus ``all`` per method."""
    thresholds = report.config.thresholds
    groups = group_names(report.rows, "real")
    rows = []
    for method in report.methods:
        for group in [*groups, "all"] if groups else []:
            rs = select(report.rows, "real", method, None if group == "all" else group)
            if not rs:
                continue
            rows.append(
                (
                    label(method),
                    group,
                    len(rs),
                    *(100 * _h_share(rs, t) for t in thresholds),
                    _mean([keypoints(r) for r in rs]),
                    _mean([r.metrics.matches for r in rs]),
                    100 * _mean([r.metrics.repeatability for r in rs]),
                    100 * _mean([r.metrics.repeatability_top for r in rs]),
                    100 * _mean([r.metrics.accuracy for r in rs]),
                    _mean([r.metrics.fmk for r in rs]),
                    100 * _mean([r.metrics.entropy_coverage for r in rs]),
                    _median([t for r in rs for t in (r.timing.detect1, r.timing.detect2)]),
                    _median([t for r in rs for t in (r.timing.cpu_detect1, r.timing.cpu_detect2)]),
                )
            )
    return Table(_real_columns(thresholds), tuple(rows))


def real_formats(thresholds: Sequence[float]) -> dict[str, str]:
    out = {f"H correct @{t:g}px (%)": ".0f" for t in thresholds}
    out.update({k: v for k, v in SYNTHETIC_FORMATS.items() if k not in ("Time (s)", "CPU (s)")})
    out["Time/image (s)"] = out["CPU/image (s)"] = ".3f"
    return out


@dataclass(frozen=True)
class _Measure:
    """One column of the summary: its name, its value on a group of rows, its direction and display scale."""

    name: str
    value: Callable[[Sequence[PairResult]], float]
    higher_is_better: bool = True
    scale: float = 100.0  # rates are shown in %


_SUMMARY = (
    _Measure("Repeatability", lambda rs: _mean([r.metrics.repeatability for r in rs])),
    _Measure("Rep. top-1000", lambda rs: _mean([r.metrics.repeatability_top for r in rs])),
    _Measure("Accuracy", lambda rs: _mean([r.metrics.accuracy for r in rs])),
    _Measure("FMK", lambda rs: _mean([r.metrics.fmk for r in rs])),
    _Measure("Entropy coverage", lambda rs: _mean([r.metrics.entropy_coverage for r in rs])),
    _Measure("H @3px", lambda rs: _h_share(rs, 3.0)),
    _Measure("CPU time", lambda rs: _median([r.timing.cpu_pair for r in rs]), False, 1.0),
)


def _summary_cell(scores: dict[str, float], method: str, measure: _Measure) -> str:
    """``rank/N (value; best baseline LABEL value)`` of ``method`` among the finite ``scores``."""
    scores = {m: v for m, v in scores.items() if math.isfinite(v)}
    if method not in scores:
        return "–"
    higher, scale = measure.higher_is_better, measure.scale
    mine = scores[method]
    better = sum(1 for v in scores.values() if (v > mine if higher else v < mine))
    tied = sum(1 for m, v in scores.items() if m != method and v == mine)
    others = sorted((m for m in scores if m != method), key=lambda m: -scores[m] if higher else scores[m])
    text = f"{'=' if tied else ''}{better + 1}/{len(scores)} ({scale * mine:.3g}"
    if others:
        text += f"; best baseline {label(others[0])} {scale * scores[others[0]]:.3g}"
    return text + ")"


def summary_table(report: BenchReport, method: str) -> Table:
    """Where ``method`` wins and loses against the baselines (:attr:`bench.methods.Method.baseline`).

    Each cell reads ``rank/N (value; best baseline LABEL value)``; rank 1 is
    best and ``=`` marks a tie. Rates are in %, CPU time in seconds per pair.
    """
    baselines = [m for m in report.methods if is_baseline(m)]
    columns = ("Protocol", "Group", *(measure.name for measure in _SUMMARY))
    rows = []
    for protocol in ("synthetic", "real"):
        groups = group_names(report.rows, protocol)
        for group in [*groups, "all"] if groups else []:
            key = None if group == "all" else group
            if not select(report.rows, protocol, method, key):
                continue
            cells: list[Any] = [protocol, group]
            for measure in _SUMMARY:
                scores = {
                    m: measure.value(select(report.rows, protocol, m, key)) for m in [method, *baselines]
                }
                cells.append(_summary_cell(scores, method, measure))
            rows.append(tuple(cells))
    return Table(columns, tuple(rows))


def curves(report: BenchReport, protocol: str) -> dict[str, dict[str, list[float]]]:
    """Share of pairs within each of :data:`CURVE_THRESHOLDS`: ``{group or "all": {method: shares}}``."""
    out: dict[str, dict[str, list[float]]] = {}
    groups = group_names(report.rows, protocol)
    for group in [*groups, "all"] if groups else []:
        out[group] = {}
        for method in report.methods:
            rs = select(report.rows, protocol, method, None if group == "all" else group)
            if rs:
                errors = np.array([r.metrics.corner_error for r in rs])
                out[group][method] = metrics.share_within(errors, CURVE_THRESHOLDS).tolist()
    return out


def source_names(report: BenchReport) -> list[str]:
    """The synthetic protocol's source images, in order of appearance."""
    return list(dict.fromkeys(r.pair.rsplit("/", 1)[0] for r in report.rows if r.protocol == "synthetic"))
