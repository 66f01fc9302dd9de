"""Many registrations from a manifest, on Dask: :func:`run_batch`.

Layout of ``out``: ``<pair name>/`` holds ``warped.png`` (``.tif`` for float images and
for a fixed image with a pixel size or georeference, ``.ome.tif`` for an OME-TIFF one),
``transform.json`` and ``report.json``; ``summary.json`` and ``summary.md`` list every
pair. A pair whose ``report.json`` exists with a status other than ``error``, and
records the same options and input files as this run's, is finished and not redone,
so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from ahfd.errors import AHFDError
from ahfd.observe import NULL_OBSERVER, Observer
from infra.cluster import close_client, map_completed, open_client
from infra.meta import ImageMeta
from infra.output import stamp, write_atomic, write_json
from infra.raster import read_raster

from .config import RegisterConfig
from .errors import RegisterError
from .io import read_points, write_registration
from .observe import log_batch_row, log_batch_summary
from .pipeline import register

__all__ = ["PairSpec", "read_manifest", "run_batch", "run_pair"]

#: Columns of a manifest entry; the ``points_*`` pair is optional, ``kind`` defaults to "pairs".
REQUIRED = ("name", "fixed", "moving")
#: Names a pair folder may not take: the batch's own files.
RESERVED = ("summary.json", "summary.md")
OPTIONAL = ("kind", "points_fixed", "points_moving")


@dataclass(frozen=True)
class PairSpec:
    """One manifest entry, paths resolved against the manifest's folder."""

    name: str
    kind: str
    fixed: Path
    moving: Path
    points_fixed: Path | None = None
    points_moving: Path | None = None


def read_manifest(path: str | Path) -> list[PairSpec]:
    """Entries of a JSON list (``registration/pairs.json`` format) or a CSV file with the same columns.

    Raises
    ------
    RegisterError
        When the file is missing or unreadable, an entry lacks a column, names repeat, or a
        name would leave the output folder.
    """
    # Absolute paths: workers on a Dask cluster do not share this process's working folder.
    path = Path(path).resolve()
    if not path.is_file():
        raise RegisterError(f"{path}: manifest not found; give a JSON list or CSV file of pairs")
    try:
        if path.suffix.lower() == ".csv":
            with path.open(newline="") as fh:
                raw: list[Any] = list(csv.DictReader(fh))
        else:
            raw = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise RegisterError(f"{path}: cannot be read as a manifest ({exc}); give JSON or CSV") from None
    if not isinstance(raw, list):
        raise RegisterError(f"{path}: expected a list of pairs, got {type(raw).__name__}")
    if not raw:
        raise RegisterError(f"{path}: no pairs; give at least one entry with {', '.join(REQUIRED)}")
    specs, seen = [], set()
    for i, entry in enumerate(raw):
        if not isinstance(entry, dict) or any(not entry.get(k) for k in REQUIRED):
            raise RegisterError(f"{path}: entry {i} needs the columns {', '.join(REQUIRED)}; got {entry!r}")
        raw_name = str(entry["name"])
        parts = PurePosixPath(raw_name.replace("\\", "/")).parts
        if not parts or parts[0] == "/" or ".." in parts or parts == (".",):
            raise RegisterError(
                f"{path}: entry {i}: the name {raw_name!r} must be a relative path without '..' "
                "(it names the pair's output folder)"
            )
        name = "/".join(p for p in parts if p != ".")
        if name in RESERVED:
            raise RegisterError(
                f"{path}: entry {i}: the name {raw_name!r} is reserved for the summary; rename it"
            )
        if name in seen:
            raise RegisterError(
                f"{path}: entry {i}: the name {raw_name!r} is used twice (as {name!r}); names must be unique"
            )
        seen.add(name)
        pf, pm = entry.get("points_fixed") or None, entry.get("points_moving") or None
        if (pf is None) != (pm is None):
            raise RegisterError(
                f"{path}: entry {name!r}: give both points_fixed and points_moving, or neither"
            )
        root = path.parent
        specs.append(
            PairSpec(
                name,
                str(entry.get("kind") or "pairs"),
                root / entry["fixed"],
                root / entry["moving"],
                None if pf is None else root / pf,
                None if pm is None else root / pm,
            )
        )
    return specs


def _warped_name(moving: np.ndarray, fixed: ImageMeta) -> str:
    """PNG, or TIFF for float images and for a fixed grid with a pixel size or georeference
    (OME-TIFF when the fixed image is one), so that the warped image keeps it."""
    if fixed.format == "ome-tiff" and fixed.has_grid:
        return "warped.ome.tif"
    return "warped.tif" if moving.dtype.kind == "f" or fixed.has_grid else "warped.png"


def run_pair(spec: PairSpec, out: Path, config: RegisterConfig) -> dict[str, Any]:
    """Register one pair and write its folder; returns its summary row (status ``error`` on bad input)."""
    folder = out / spec.name
    t0 = time.perf_counter()
    row: dict[str, Any] = {"name": spec.name, "kind": spec.kind}
    try:
        fixed_raster, moving_raster = read_raster(spec.fixed), read_raster(spec.moving)
        fixed, moving = fixed_raster.pixels, moving_raster.pixels
        points = None
        if spec.points_fixed is not None and spec.points_moving is not None:
            points = (read_points(spec.points_fixed), read_points(spec.points_moving))
        result = register(fixed, moving, config, points=points)
        write_registration(
            result,
            moving,
            fixed,
            warped=folder / _warped_name(moving, fixed_raster.meta),
            transform=folder / "transform.json",
            report=folder / "report.json",
            extra={"name": spec.name, "kind": spec.kind, **_recorded(spec, config)},
            metas=(fixed_raster.meta, moving_raster.meta),
        )
        row.update(
            status=result.status,
            model=result.model + (" + spline" if result.local_warp is not None else ""),
            inliers=result.inliers,
            reasons=list(result.reasons),
        )
        if result.tre is not None:
            row.update(median_tre_px=result.tre.median, median_rtre=result.tre.rtre)
    except Exception as exc:  # one bad pair is reported; the batch goes on
        message = str(exc) if isinstance(exc, (AHFDError, OSError)) else f"{type(exc).__name__}: {exc}"
        row.update(status="error", reasons=[message.strip()])
        write_json(
            folder / "report.json",
            stamp({"name": spec.name, "status": "error", "reasons": [message.strip()]}),
        )
    row["time_s"] = round(time.perf_counter() - t0, 4)
    return row


def _recorded(spec: PairSpec, config: RegisterConfig) -> dict[str, Any]:
    """What a pair's result depends on, as its report records it: the input files and every option.

    The options are the ``RegisterConfig`` in JSON types (tuples become lists), so that a
    report read back compares equal.
    """
    paths = {
        "fixed": spec.fixed,
        "moving": spec.moving,
        "points_fixed": spec.points_fixed,
        "points_moving": spec.points_moving,
    }
    files = {k: None if v is None else str(v) for k, v in paths.items()}
    return {**files, "options": json.loads(json.dumps(dataclasses.asdict(config)))}


def finished(spec: PairSpec, out: Path, config: RegisterConfig) -> dict[str, Any] | None:
    """The summary row of a pair already done in ``out`` with ``config`` (None: to do).

    A pair counts as done only when its report records the same input files and the
    same options: a re-run with other options or another manifest entry under the same
    name redoes it.
    """
    report = out / spec.name / "report.json"
    try:
        payload = json.loads(report.read_text())
    except (OSError, ValueError):
        return None
    # Anything but a report this module wrote (a status, a dict of timings) is redone.
    if not isinstance(payload, dict) or payload.get("status") not in ("ok", "low_confidence", "failed"):
        return None
    if any(payload.get(k) != v for k, v in _recorded(spec, config).items()):
        return None
    tre, timings, local = (payload.get(k) for k in ("tre", "timings_s", "local"))
    tre = tre if isinstance(tre, dict) else {}
    timings = timings if isinstance(timings, dict) else {}
    row = {
        "name": spec.name,
        "kind": spec.kind,
        "status": payload["status"],
        "model": f"{payload.get('model')} + spline"
        if isinstance(local, dict) and local.get("used")
        else payload.get("model"),
        "inliers": payload.get("inliers"),
        "reasons": list(payload.get("reasons") or []),
        "resumed": True,
        "time_s": timings.get("total"),
    }
    if tre.get("median_px") is not None:
        row.update(median_tre_px=tre["median_px"], median_rtre=tre.get("median_rtre"))
    return row


def _on_dask(
    specs: Sequence[PairSpec], out: Path, config: RegisterConfig, client: Any
) -> Iterator[dict[str, Any]]:
    for spec, row in map_completed(client, run_pair, specs, out=out, config=config):
        if isinstance(row, BaseException):  # a worker died: report the pair, go on
            row = {
                "name": spec.name,
                "kind": spec.kind,
                "status": "error",
                "reasons": [f"{type(row).__name__}: {row}"],
            }
        yield row


def run_batch(
    specs: Sequence[PairSpec],
    out: Path,
    config: RegisterConfig | None = None,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    observer: Observer = NULL_OBSERVER,
    redo: bool = False,
) -> list[dict[str, Any]]:
    """Register every pair not finished yet, write the summary, return every pair's row (manifest order).

    Parameters
    ----------
    workers : int
        Local worker processes, one thread each; 1 runs in this process without Dask.
    scheduler : str, optional
        Address of an existing Dask scheduler (overrides ``workers``).
    progress : callable(done, total), optional
    observer : Observer, optional
        Shown each pair's numbers as it finishes and the summary table (``docs/rerun.md``).
    redo : bool, optional
        Register the pairs already finished in ``out`` again, replacing their files
        (``ahfd register-batch --force``).
    """
    config = config or RegisterConfig()
    out = Path(out).resolve()  # workers may run elsewhere: give them absolute paths
    rows: dict[str, dict[str, Any]] = {}
    if not redo:
        rows = {s.name: r for s in specs if (r := finished(s, out, config)) is not None}
    todo = [s for s in specs if s.name not in rows]
    done = len(rows)
    if progress is not None:
        progress(done, len(specs))
    client, cluster = open_client(workers, scheduler, len(todo))
    try:
        results = (
            (run_pair(s, out, config) for s in todo)
            if client is None
            else _on_dask(todo, out, config, client)
        )
        index = {s.name: i for i, s in enumerate(specs)}
        for row in results:
            rows[row["name"]] = row
            log_batch_row(observer, index[row["name"]], row)
            done += 1
            if progress is not None:
                progress(done, len(specs))
    finally:
        close_client(client, cluster)
    ordered = [rows[s.name] for s in specs]
    log_batch_summary(observer, ordered)
    write_summary(ordered, out)
    return ordered


def success(row: dict[str, Any]) -> bool | None:
    """The evaluation's success criterion (None without points).

    Median rTRE <= 1.5 % for histology (tissue deforms), median TRE <= 5 px otherwise.
    """
    if row.get("median_tre_px") is None:
        return None
    if row["kind"].startswith("histology"):
        return bool(row["median_rtre"] <= 0.015)
    return bool(row["median_tre_px"] <= 5.0)


def write_summary(rows: Sequence[dict[str, Any]], out: Path) -> None:
    """``summary.json`` (every row) and ``summary.md`` (a table by kind, then every pair)."""
    write_json(out / "summary.json", stamp({"pairs": list(rows)}))
    lines = [
        "# Registration summary",
        "",
        "| kind | pairs | ok | low_confidence | failed | error | success (points) "
        "| median TRE (px) | median rTRE | median time (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for kind in sorted({r["kind"] for r in rows}):
        rs = [r for r in rows if r["kind"] == kind]
        count = {s: sum(r["status"] == s for r in rs) for s in ("ok", "low_confidence", "failed", "error")}
        judged = [s for r in rs if (s := success(r)) is not None]
        tres = [r["median_tre_px"] for r in rs if r.get("median_tre_px") is not None]
        rtres = [r["median_rtre"] for r in rs if r.get("median_rtre") is not None]
        times = [r["time_s"] for r in rs if r.get("time_s") is not None]

        def med(v: list[float], fmt: str) -> str:
            return format(float(np.median(v)), fmt) if v else "-"

        lines.append(
            f"| {kind} | {len(rs)} | {count['ok']} | {count['low_confidence']} | {count['failed']} "
            f"| {count['error']} | {f'{sum(judged)}/{len(judged)}' if judged else '-'} "
            f"| {med(tres, '.2f')} | {med(rtres, '.2%')} "
            f"| {med(times, '.2f')} |"
        )
    lines += [
        "",
        "| pair | status | model | inliers | median TRE (px) | rTRE | time (s) | reasons |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        tre_px = "-" if r.get("median_tre_px") is None else f"{r['median_tre_px']:.2f}"
        rtre = "-" if r.get("median_rtre") is None else f"{r['median_rtre']:.2%}"
        t = "-" if r.get("time_s") is None else f"{r['time_s']:.2f}"
        reasons = "; ".join(r.get("reasons") or []).replace("|", "/").replace("\n", " ")
        lines.append(
            f"| {r['name']} | {r['status']} | {r.get('model') or '-'} | {r.get('inliers') or 0} "
            f"| {tre_px} | {rtre} | {t} | {reasons} |"
        )
    write_atomic(out / "summary.md", ("\n".join(lines) + "\n").encode())
