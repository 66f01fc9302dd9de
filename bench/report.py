"""Outputs of a :class:`bench.run.BenchReport`: tables (Markdown, CSV), JSON and PNG figures.

Everything is written into a temporary folder beside ``out`` and moved into
place at the end, so ``out`` holds either a complete report or nothing new.
An existing non-empty ``out`` is only replaced with ``force``.

Aggregation over pairs: counts and rates are means of the per-pair values;
times are medians (per pair: detect+describe both images + match; per
image: detect+describe); homography accuracy is the share of pairs whose
corner error is at most the threshold (no homography counts as a failure).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import metrics
from .methods import METHODS, is_baseline
from .results import BenchReport, PairResult
from .transforms import TUNING_IMAGES

__all__ = [
    "CURVE_THRESHOLDS",
    "DEFAULT_OUT",
    "Table",
    "check_out",
    "real_table",
    "report_json",
    "summary_table",
    "synthetic_by_source",
    "synthetic_table",
    "synthetic_wide",
    "write_report",
]

#: Default output folder (``/out/`` is ignored by git).
DEFAULT_OUT = Path("out/bench")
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


def _label(method: str) -> str:
    return METHODS[method].label if method in METHODS else method


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def _median(values: Sequence[float]) -> float:
    return float(np.median(values)) if len(values) else float("nan")


def _groups(rows: Sequence[PairResult], protocol: str) -> list[str]:
    return list(dict.fromkeys(r.group for r in rows if r.protocol == protocol))


def _select(
    rows: Sequence[PairResult], protocol: str, method: str, group: str | None = None
) -> list[PairResult]:
    return [
        r
        for r in rows
        if r.protocol == protocol and r.method == method and (group is None or r.group == group)
    ]


def _kp(r: PairResult) -> float:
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
_SYNTHETIC_FORMATS = {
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
        _mean([_kp(r) for r in rs]),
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
        for group in _groups(report.rows, "synthetic"):
            rs = _select(report.rows, "synthetic", method, group)
            if rs:
                rows.append((_label(method), group, *_synthetic_cells(rs, report.config.px)))
    return Table(SYNTHETIC_COLUMNS, tuple(rows))


def synthetic_wide(report: BenchReport) -> Table:
    """Rows = method, columns grouped by transformation (``"<transformation> | <metric>"``)."""
    groups = _groups(report.rows, "synthetic")
    measures = SYNTHETIC_COLUMNS[2:]
    columns = ("Method", *(f"{g} | {m}" for g in groups for m in measures))
    rows = []
    for method in report.methods:
        cells: list[Any] = [_label(method)]
        for group in groups:
            rs = _select(report.rows, "synthetic", method, group)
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
    sources = _sources(report)
    rows = []
    for method in report.methods:
        for source in sources:
            rs = [r for r in _select(report.rows, "synthetic", method) if r.pair.rsplit("/", 1)[0] == source]
            if not rs:
                continue
            rows.append(
                (
                    _label(method),
                    source,
                    len(rs),
                    _mean([_kp(r) for r in rs]),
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
    groups = _groups(report.rows, "real")
    rows = []
    for method in report.methods:
        for group in [*groups, "all"] if groups else []:
            rs = _select(report.rows, "real", method, None if group == "all" else group)
            if not rs:
                continue
            rows.append(
                (
                    _label(method),
                    group,
                    len(rs),
                    *(100 * _h_share(rs, t) for t in thresholds),
                    _mean([_kp(r) for r in rs]),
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


def _real_formats(thresholds: Sequence[float]) -> dict[str, str]:
    out = {f"H correct @{t:g}px (%)": ".0f" for t in thresholds}
    out.update({k: v for k, v in _SYNTHETIC_FORMATS.items() if k not in ("Time (s)", "CPU (s)")})
    out["Time/image (s)"] = out["CPU/image (s)"] = ".3f"
    return out


# Metrics of the AHFD summary: (name, value of a group of rows, higher is better).
_SUMMARY: tuple[tuple[str, Callable[[Sequence[PairResult]], float], bool], ...] = (
    ("Repeatability", lambda rs: _mean([r.metrics.repeatability for r in rs]), True),
    ("Rep. top-1000", lambda rs: _mean([r.metrics.repeatability_top for r in rs]), True),
    ("Accuracy", lambda rs: _mean([r.metrics.accuracy for r in rs]), True),
    ("FMK", lambda rs: _mean([r.metrics.fmk for r in rs]), True),
    ("Entropy coverage", lambda rs: _mean([r.metrics.entropy_coverage for r in rs]), True),
    ("H @3px", lambda rs: _h_share(rs, 3.0), True),
    ("CPU time", lambda rs: _median([r.timing.cpu_pair for r in rs]), False),
)


def summary_table(report: BenchReport, method: str) -> Table:
    """Where ``method`` wins and loses against the baselines (:attr:`bench.methods.Method.baseline`).

    Each cell reads ``rank/N (value; best baseline LABEL value)``; rank 1 is
    best and ``=`` marks a tie. Rates are in %, CPU time in seconds per pair.
    """
    baselines = [m for m in report.methods if is_baseline(m)]
    columns = ("Protocol", "Group", *(name for name, _, _ in _SUMMARY))
    rows = []
    for protocol in ("synthetic", "real"):
        groups = _groups(report.rows, protocol)
        for group in [*groups, "all"] if groups else []:
            key = None if group == "all" else group
            if not _select(report.rows, protocol, method, key):
                continue
            cells: list[Any] = [protocol, group]
            for name, value, higher in _SUMMARY:
                scores = {m: value(_select(report.rows, protocol, m, key)) for m in [method, *baselines]}
                scores = {m: v for m, v in scores.items() if math.isfinite(v)}
                if method not in scores:
                    cells.append("–")
                    continue
                mine = scores[method]
                better = sum(1 for v in scores.values() if (v > mine if higher else v < mine))
                tied = sum(1 for m, v in scores.items() if m != method and v == mine)
                others = sorted(
                    (m for m in scores if m != method), key=lambda m: -scores[m] if higher else scores[m]
                )
                scale = 1.0 if name == "CPU time" else 100.0
                text = f"{'=' if tied else ''}{better + 1}/{len(scores)} ({scale * mine:.3g}"
                if others:
                    text += f"; best baseline {_label(others[0])} {scale * scores[others[0]]:.3g}"
                cells.append(text + ")")
            rows.append(tuple(cells))
    return Table(columns, tuple(rows))


# --------------------------------------------------------------------------- JSON


def _plain(value: Any) -> Any:
    """JSON-safe copy: dataclasses and tuples unrolled, numpy scalars to Python, inf/NaN to None."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _curves(report: BenchReport, protocol: str) -> dict[str, dict[str, list[float]]]:
    out: dict[str, dict[str, list[float]]] = {}
    groups = _groups(report.rows, protocol)
    for group in [*groups, "all"] if groups else []:
        out[group] = {}
        for method in report.methods:
            rs = _select(report.rows, protocol, method, None if group == "all" else group)
            if rs:
                errors = np.array([r.metrics.corner_error for r in rs])
                out[group][method] = metrics.share_within(errors, CURVE_THRESHOLDS).tolist()
    return out


def report_json(report: BenchReport) -> dict[str, Any]:
    """Everything in one JSON-safe dict: run facts, methods, per-pair rows, skips, tables, curves."""
    rows = []
    for r in report.rows:
        d = _plain(r)
        d["label"] = _label(r.method)
        d["timing"]["pair"] = r.timing.pair
        rows.append(d)
    return {
        "run": {
            "started": report.started,
            "wall_time_s": report.wall_time,
            "execution": report.execution,
            "pairs_at_once": report.at_once,
            "opencv_threads_per_worker": report.cv_threads,
            "pairs_planned": report.tasks,
            "environment": _plain(report.environment),
        },
        "config": _plain(report.config),
        "methods": {m: {"label": _label(m), "settings": METHODS[m].settings} for m in report.methods},
        "rows": rows,
        "skipped": _plain(report.skipped),
        "tables": {
            "synthetic": _plain(synthetic_table(report).records()),
            "real": _plain(real_table(report).records()),
        },
        "curves": {
            "thresholds_px": CURVE_THRESHOLDS.tolist(),
            "real": _plain(_curves(report, "real")),
            "synthetic": _plain(_curves(report, "synthetic")),
        },
    }


# --------------------------------------------------------------------------- figures


def _bar_chart(
    report: BenchReport,
    path: Path,
    title: str,
    ylabel: str,
    value: Callable[[PairResult], float],
    aggregate: Callable[[np.ndarray], Any],
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _groups(report.rows, "synthetic")
    methods = report.methods
    width = 0.8 / max(1, len(methods))
    fig, ax = plt.subplots(figsize=(max(8.0, 1.4 * len(groups) + 2), 4.8))
    x = np.arange(len(groups))
    for i, method in enumerate(methods):
        centre, low, high = [], [], []
        for g in groups:
            vs = np.array([value(r) for r in _select(report.rows, "synthetic", method, g)], float)
            vs = vs[np.isfinite(vs)]
            c = float(aggregate(vs)) if vs.size else np.nan
            centre.append(c)
            low.append(c - vs.min() if vs.size else 0.0)
            high.append(vs.max() - c if vs.size else 0.0)
        ax.bar(
            x + (i - (len(methods) - 1) / 2) * width,
            centre,
            width,
            yerr=[low, high],
            capsize=2,
            label=_label(method),
            error_kw={"elinewidth": 0.6},
        )
    ax.set_xticks(x, groups)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title}\nbars: {aggregate.__name__} over source images, whiskers: min-max", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=min(5, len(methods)), loc="upper center", bbox_to_anchor=(0.5, -0.08))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _curve_chart(report: BenchReport, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = _curves(report, "real")
    panels = list(curves)
    cols = min(3, len(panels))
    nrows = -(-len(panels) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.6 * nrows), squeeze=False)
    for ax, group in zip(axes.ravel(), panels, strict=False):
        for method, share in curves[group].items():
            ax.plot(
                CURVE_THRESHOLDS,
                np.asarray(share) * 100,
                label=_label(method),
                linestyle="--" if is_baseline(method) else "-",
                drawstyle="steps-post",
            )
        n = len(_select(report.rows, "real", report.methods[0], None if group == "all" else group))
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


FIGURES: tuple[tuple[str, str, str, Callable[[PairResult], float], Callable[[np.ndarray], Any]], ...] = (
    ("fig7_keypoints.png", "Detected keypoints per image (synthetic)", "keypoints", _kp, np.mean),
    (
        "fig8_matching_accuracy.png",
        "Matching accuracy at 3 px (synthetic)",
        "accuracy (%)",
        lambda r: 100 * r.metrics.accuracy,
        np.mean,
    ),
    (
        "fig9_time.png",
        "Time per pair: detect+describe both + match, wall clock (synthetic)",
        "seconds",
        lambda r: r.timing.pair,
        np.median,
    ),
    (
        "fig10_entropy_coverage.png",
        "Entropy coverage (synthetic)",
        "coverage (%)",
        lambda r: 100 * r.metrics.entropy_coverage,
        np.mean,
    ),
)


# --------------------------------------------------------------------------- writing


def check_out(out: Path, force: bool) -> None:
    """Refuse an existing non-empty ``out`` unless ``force``.

    Raises
    ------
    FileExistsError
        When ``out`` is a non-empty folder and ``force`` is False.
    NotADirectoryError
        When ``out`` exists and is not a folder.
    """
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{out} exists and is not a folder; choose another --out")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise FileExistsError(
            f"{out} exists and is not empty; pass --force to replace it or choose another --out"
        )


def _sources(report: BenchReport) -> list[str]:
    return list(dict.fromkeys(r.pair.rsplit("/", 1)[0] for r in report.rows if r.protocol == "synthetic"))


def tuning_note(sources: Sequence[str]) -> str:
    """Warn when synthetic sources include images AHFD was tuned on."""
    tuned = [s for s in sources if s in TUNING_IMAGES]
    if not sources:
        return ""
    if not tuned:
        return " (none of them in AHFD's tuning set)"
    return f" (**{', '.join(tuned)} in AHFD's tuning set: results on them favour AHFD**)"


def _markdown(report: BenchReport) -> str:
    cfg = report.config
    lines = [
        "# AHFD benchmark",
        "",
        f"- started {report.started}, wall time {report.wall_time:.1f} s, {report.tasks} pairs planned, "
        f"{len(report.rows)} method-pair rows, {len(report.skipped)} skipped",
        f"- execution: {report.execution}; at most {report.at_once} pair(s) ran at once, one pair at a time "
        f"per worker; OpenCV threads per worker while timing: {report.cv_threads} "
        f"(AHFD's thread pool follows OpenCV's setting)",
        f"- matcher: brute-force 2-NN with each method's norm, ratio {cfg.ratio}; RANSAC "
        f"`cv2.findHomography` {cfg.ransac_px} px, {cfg.ransac_iters} iterations; correctness {cfg.px} px; "
        f"synthetic seed {cfg.seed}" + ("; **quick run (subset)**" if cfg.quick else ""),
        f"- environment: Python {report.environment.python}, {report.environment.platform}, "
        f"{report.environment.cpu_count} CPUs, load average at start "
        + "/".join(f"{v:.2f}" for v in report.environment.load_average)
        + "; "
        + ", ".join(f"{n} {v}" for n, v in report.environment.versions)
        + f"; ahfd source sha256 {report.environment.ahfd_source}",
        "- synthetic sources: "
        + (", ".join(f"`{n}`" for n in _sources(report)) or "none")
        + tuning_note(_sources(report))
        + (
            f"; real manifest `{cfg.manifest}`"
            if cfg.manifest is not None and "real" in cfg.protocols
            else ""
        ),
        "- metric definitions: `docs/metrics.md`. Times are medians, everything else means over pairs. "
        "FMK is an F1 score in [0, 1] (not the paper's ~8 scale).",
        "",
        "## Methods",
        "",
        *(f"- **{_label(m)}** (`{m}`): {METHODS[m].settings}" for m in report.methods),
        "",
    ]
    syn, real = synthetic_table(report), real_table(report)
    if syn.rows:
        lines += ["## Synthetic pairs (paper's Table 1 layout)", "", syn.markdown(_SYNTHETIC_FORMATS), ""]
    by_source = synthetic_by_source(report)
    if by_source.rows:
        lines += [
            "## Synthetic pairs by source image (all transformations pooled)",
            "",
            by_source.markdown(_SYNTHETIC_FORMATS),
            "",
        ]
    if real.rows:
        lines += [
            "## Real pairs (ground-truth homographies)",
            "",
            "H correct @t: share of pairs whose estimated homography moves the 4 image corners "
            "by at most t px on average from the ground truth.",
            "",
            real.markdown(_real_formats(cfg.thresholds)),
            "",
        ]
    for method in [m for m in report.methods if not is_baseline(m)]:
        table = summary_table(report, method)
        if table.rows and any(is_baseline(m) for m in report.methods):
            lines += [
                f"## Where {_label(method)} wins and loses against the baselines",
                "",
                "Rank against the baselines (1 = best, = marks a tie; CPU time: lower is better), "
                "its value and the best baseline's (rates in %, CPU time in s per pair).",
                "",
                table.markdown(),
                "",
            ]
    lines += ["## Skipped", ""]
    lines += [f"- {s.message()}" for s in report.skipped] or ["- nothing"]
    lines += ["", "## Files", "", "- `report.json`: every per-pair row, skips, tables and curves"]
    lines += [
        "- `table_synthetic.md/.csv` (paper layout), `table_synthetic_wide.csv` (rows = method, columns "
        "grouped by transformation), `table_synthetic_by_source.csv`, `table_real.md/.csv`",
        "- figures: " + ", ".join(f"`{f[0]}`" for f in FIGURES) + ", `real_homography_accuracy.png`",
        "",
    ]
    return "\n".join(lines)


def _write_all(report: BenchReport, folder: Path) -> list[str]:
    written = []

    def put(name: str, text: str) -> None:
        (folder / name).write_text(text, encoding="utf-8")
        written.append(name)

    syn, wide, real = synthetic_table(report), synthetic_wide(report), real_table(report)
    put("report.md", _markdown(report))
    put("report.json", json.dumps(report_json(report), indent=1, allow_nan=False))
    put("table_synthetic.md", syn.markdown(_SYNTHETIC_FORMATS))
    put("table_synthetic.csv", syn.csv())
    put("table_synthetic_wide.csv", wide.csv())
    put("table_synthetic_by_source.csv", synthetic_by_source(report).csv())
    put("table_real.md", real.markdown(_real_formats(report.config.thresholds)))
    put("table_real.csv", real.csv())
    if syn.rows:
        for name, title, ylabel, value, aggregate in FIGURES:
            _bar_chart(report, folder / name, title, ylabel, value, aggregate)
            written.append(name)
    if real.rows:
        _curve_chart(report, folder / "real_homography_accuracy.png")
        written.append("real_homography_accuracy.png")
    return written


def write_report(report: BenchReport, out: Path, force: bool = False) -> list[Path]:
    """Write every output into ``out`` atomically.

    Parameters
    ----------
    report : BenchReport
    out : Path
        Created if missing; an existing non-empty folder needs ``force``.
    force : bool

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    FileExistsError, NotADirectoryError
        See :func:`check_out`.
    """
    out = Path(out)
    check_out(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        names = _write_all(report, tmp)
        tmp.chmod(0o755)
        check_out(out, force)
        if out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            old.rmdir()
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out / n for n in names]
