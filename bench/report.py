"""Outputs of a :class:`~bench.results.BenchReport`: Markdown report, tables (Markdown, CSV), JSON, figures.

Everything is written into a temporary folder beside ``out`` and moved into
place at the end, so ``out`` holds either a complete report or nothing new.
An existing non-empty ``out`` is only replaced with ``force``. The tables are
built by :mod:`bench.tables`, the figures drawn by :mod:`bench.figures`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from infra.output import stamp

from .figures import CURVE_FIGURE, FIGURES, write_figures
from .methods import METHODS, is_baseline
from .results import BenchReport
from .tables import (
    CURVE_THRESHOLDS,
    SYNTHETIC_FORMATS,
    curves,
    label,
    real_formats,
    real_table,
    source_names,
    summary_table,
    synthetic_by_source,
    synthetic_table,
    synthetic_wide,
)
from .transforms import TUNING_IMAGES

__all__ = ["DEFAULT_OUT", "check_out", "report_json", "tuning_note", "write_report"]

#: Default output folder (``/out/`` is ignored by git).
DEFAULT_OUT = Path("out/bench")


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


def report_json(report: BenchReport) -> dict[str, Any]:
    """Everything in one JSON-safe dict: run facts, methods, per-pair rows, skips, tables, curves."""
    rows = []
    for r in report.rows:
        d = _plain(r)
        d["label"] = label(r.method)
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
        "methods": {m: {"label": label(m), "settings": METHODS[m].settings} for m in report.methods},
        "rows": rows,
        "skipped": _plain(report.skipped),
        "tables": {
            "synthetic": _plain(synthetic_table(report).records()),
            "real": _plain(real_table(report).records()),
        },
        "curves": {
            "thresholds_px": CURVE_THRESHOLDS.tolist(),
            "real": _plain(curves(report, "real")),
            "synthetic": _plain(curves(report, "synthetic")),
        },
    }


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


def tuning_note(sources: Sequence[str]) -> str:
    """Warn when synthetic sources include images AHFD was tuned on."""
    tuned = [s for s in sources if s in TUNING_IMAGES]
    if not sources:
        return ""
    if not tuned:
        return " (none of them in AHFD's tuning set)"
    return f" (**{', '.join(tuned)} in AHFD's tuning set: results on them favour AHFD**)"


def _run_facts(report: BenchReport) -> list[str]:
    """Title, run facts and the methods' settings."""
    cfg = report.config
    return [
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
        + (", ".join(f"`{n}`" for n in source_names(report)) or "none")
        + tuning_note(source_names(report))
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
        *(f"- **{label(m)}** (`{m}`): {METHODS[m].settings}" for m in report.methods),
        "",
    ]


def _table_sections(report: BenchReport) -> list[str]:
    """The synthetic, by-source and real tables (those with rows)."""
    lines: list[str] = []
    syn, real = synthetic_table(report), real_table(report)
    if syn.rows:
        lines += ["## Synthetic pairs (paper's Table 1 layout)", "", syn.markdown(SYNTHETIC_FORMATS), ""]
    by_source = synthetic_by_source(report)
    if by_source.rows:
        lines += [
            "## Synthetic pairs by source image (all transformations pooled)",
            "",
            by_source.markdown(SYNTHETIC_FORMATS),
            "",
        ]
    if real.rows:
        lines += [
            "## Real pairs (ground-truth homographies)",
            "",
            "H correct @t: share of pairs whose estimated homography moves the 4 image corners "
            "by at most t px on average from the ground truth.",
            "",
            real.markdown(real_formats(report.config.thresholds)),
            "",
        ]
    return lines


def _summary_sections(report: BenchReport) -> list[str]:
    """Where each AHFD variant wins and loses against the baselines (when both ran)."""
    lines: list[str] = []
    for method in [m for m in report.methods if not is_baseline(m)]:
        table = summary_table(report, method)
        if table.rows and any(is_baseline(m) for m in report.methods):
            lines += [
                f"## Where {label(method)} wins and loses against the baselines",
                "",
                "Rank against the baselines (1 = best, = marks a tie; CPU time: lower is better), "
                "its value and the best baseline's (rates in %, CPU time in s per pair).",
                "",
                table.markdown(),
                "",
            ]
    return lines


def _skips_and_files(report: BenchReport) -> list[str]:
    lines = ["## Skipped", ""]
    lines += [f"- {s.message()}" for s in report.skipped] or ["- nothing"]
    lines += ["", "## Files", "", "- `report.json`: every per-pair row, skips, tables and curves"]
    lines += [
        "- `table_synthetic.md/.csv` (paper layout), `table_synthetic_wide.csv` (rows = method, columns "
        "grouped by transformation), `table_synthetic_by_source.csv`, `table_real.md/.csv`",
        "- figures: " + ", ".join(f"`{f.file}`" for f in FIGURES) + f", `{CURVE_FIGURE}`",
        "",
    ]
    return lines


def _markdown(report: BenchReport) -> str:
    sections = (_run_facts, _table_sections, _summary_sections, _skips_and_files)
    return "\n".join(line for section in sections for line in section(report))


def _write_all(report: BenchReport, folder: Path) -> list[str]:
    written = []

    def put(name: str, text: str) -> None:
        (folder / name).write_text(text, encoding="utf-8")
        written.append(name)

    syn, real = synthetic_table(report), real_table(report)
    put("report.md", _markdown(report))
    put("report.json", json.dumps(stamp(report_json(report)), indent=1, allow_nan=False))
    put("table_synthetic.md", syn.markdown(SYNTHETIC_FORMATS))
    put("table_synthetic.csv", syn.csv())
    put("table_synthetic_wide.csv", synthetic_wide(report).csv())
    put("table_synthetic_by_source.csv", synthetic_by_source(report).csv())
    put("table_real.md", real.markdown(real_formats(report.config.thresholds)))
    put("table_real.csv", real.csv())
    return written + write_figures(report, folder)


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
