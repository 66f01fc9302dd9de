"""Many registrations from a manifest, on Dask: :func:`run_batch`.

Layout of ``out``: ``<pair name>/`` holds ``warped.png`` (``.tif`` for float images and
for a fixed image with a pixel size or georeference, ``.ome.tif`` for an OME-TIFF one),
``transform.json`` and ``report.json``; ``summary.json`` and ``summary.md`` list every
pair. A pair is finished, and not redone, when its ``report.json`` has a status other
than ``error``, records the same options, input files, input contents and times (a cheap
fingerprint: :func:`fingerprint`) and ``ahfd`` version as this run's, and its outputs
exist and read back; so an interrupted run resumes where it stopped, and a replaced
input or a deleted or truncated output is redone.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

import ahfd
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
from .prepare import check_pair
from .transform import Transform

__all__ = ["PairSpec", "fingerprint", "read_manifest", "run_batch", "run_pair", "same_options"]

#: Columns of a manifest entry; the ``points_*`` pair is optional, ``kind`` defaults to "pairs".
REQUIRED = ("name", "fixed", "moving")
#: The columns that name files (relative to the manifest's folder).
PATHS = ("fixed", "moving", "points_fixed", "points_moving")
#: Names a pair folder may not take: the batch's own files.
RESERVED = ("summary.json", "summary.md")
OPTIONAL = ("kind", "points_fixed", "points_moving")
#: The longest folder name most file systems take (bytes of UTF-8).
NAME_MAX = 255
#: Blocks of a file's content read by :func:`fingerprint`: their number and size.
FINGERPRINT_BLOCKS, FINGERPRINT_BLOCK = 16, 1 << 16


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
    typed = Path(path)  # named as the user typed it in messages
    # Absolute paths: workers on a Dask cluster do not share this process's working folder.
    path = typed.resolve()
    if not path.is_file():
        raise RegisterError(f"{typed}: manifest not found; give a JSON list or CSV file of pairs")
    raw = _read_entries(path, typed)
    if not isinstance(raw, list):
        raise RegisterError(f"{typed}: expected a list of pairs, got {type(raw).__name__}")
    if not raw:
        raise RegisterError(f"{typed}: no pairs; give at least one entry with {', '.join(REQUIRED)}")
    specs, seen = [], set()
    for i, entry in enumerate(raw, start=1):  # entries counted from 1 in messages, as a person counts
        if not isinstance(entry, dict) or any(not entry.get(k) for k in REQUIRED):
            raise RegisterError(f"{typed}: entry {i} needs the columns {', '.join(REQUIRED)}; got {entry!r}")
        odd = [k for k in (*PATHS, "kind") if entry.get(k) and not isinstance(entry[k], str)]
        if odd:
            raise RegisterError(
                f"{typed}: entry {i}: {odd[0]} is {entry[odd[0]]!r}; give it as a path in a string"
            )
        raw_name = str(entry["name"])
        name = _folder_name(raw_name, f"{typed}: entry {i}")
        if name in seen:
            raise RegisterError(
                f"{typed}: entry {i}: the name {raw_name!r} is used twice (as {name!r}); names must be unique"
            )
        seen.add(name)
        pf, pm = entry.get("points_fixed") or None, entry.get("points_moving") or None
        if (pf is None) != (pm is None):
            raise RegisterError(
                f"{typed}: entry {name!r}: give both points_fixed and points_moving, or neither"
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
    _check_nesting([spec.name for spec in specs], typed)
    return specs


def _check_nesting(names: list[str], typed: Path) -> None:
    """Refuse a pair name inside another pair's folder (``x`` and ``x/warped.png``): its folder
    would take the place of the other pair's outputs, or hold them."""
    entry = {name: i for i, name in enumerate(names, start=1)}
    for b, name in enumerate(names, start=1):
        parents = ("/".join(name.split("/")[:k]) for k in range(1, name.count("/") + 1))
        parent = next((p for p in parents if p in entry), None)
        if parent is not None:
            a = entry[parent]
            raise RegisterError(
                f"{typed}: entry {b}: the name {name!r} lies in the folder of the pair {parent!r} "
                f"(entry {a}), which holds that pair's outputs; give the pairs folders side by side"
            )


def _read_entries(path: Path, typed: Path) -> list[Any]:
    """The entries of a manifest file: UTF-8 (a BOM accepted) JSON, or CSV with a header."""
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise RegisterError(f"{typed}: cannot be read ({exc.strerror}); check its permissions") from None
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[: exc.start].count(b"\n") + 1
        raise RegisterError(f"{typed}, line {line}: not UTF-8 text; save the manifest as UTF-8") from None
    if path.suffix.lower() == ".csv":
        return list(csv.DictReader(text.splitlines()))
    try:
        raw = json.loads(text)
    except ValueError as exc:
        raise RegisterError(f"{typed}: not JSON ({exc}); give a JSON list or a CSV file of pairs") from None
    if not isinstance(raw, list):
        raise RegisterError(f"{typed}: expected a list of pairs, got {type(raw).__name__}")
    return raw


def _folder_name(raw: str, where: str) -> str:
    """A pair's name as the relative folder it names, or a RegisterError saying why it cannot be one."""
    if "\x00" in raw or any(ord(c) < 32 for c in raw):
        raise RegisterError(
            f"{where}: the name {raw!r} holds a control character, which a folder name cannot; rename it"
        )
    parts = PurePosixPath(raw.replace("\\", "/")).parts
    if not parts or parts[0] == "/" or ".." in parts or parts == (".",):
        raise RegisterError(
            f"{where}: the name {raw!r} must be a relative path without '..' "
            "(it names the pair's output folder)"
        )
    parts = tuple(p for p in parts if p != ".")
    if parts[0] in RESERVED:
        raise RegisterError(f"{where}: the name {raw!r} is reserved for the summary; rename it")
    long = [p for p in parts if len(p.encode("utf-8")) > NAME_MAX]
    if long:
        raise RegisterError(
            f"{where}: the name {raw!r} has a part of {len(long[0].encode('utf-8'))} bytes; a folder name "
            f"takes at most {NAME_MAX}: shorten it"
        )
    return "/".join(parts)


def fingerprint(path: Path) -> str | None:
    """A cheap fingerprint of a file: its size, its modification time and :data:`FINGERPRINT_BLOCKS`
    blocks of its content spread over it (the whole file when small), hashed; None when it cannot
    be read.

    The time catches an edit in place that keeps the size and misses the blocks (an uncompressed
    TIFF rewritten with other content: found by an adversarial sweep, the old result was kept); a
    file moved keeps its time, a file copied without it (``cp`` without ``-p``) is redone.
    """
    try:
        stat = path.stat()
        size = stat.st_size
        digest = hashlib.blake2b(f"{size} {stat.st_mtime_ns}".encode(), digest_size=16)
        with path.open("rb") as fh:
            if size <= FINGERPRINT_BLOCKS * FINGERPRINT_BLOCK:
                digest.update(fh.read())
            else:
                step = (size - FINGERPRINT_BLOCK) // (FINGERPRINT_BLOCKS - 1)
                for k in range(FINGERPRINT_BLOCKS):
                    fh.seek(k * step)
                    digest.update(fh.read(FINGERPRINT_BLOCK))
    except OSError:
        return None
    return digest.hexdigest()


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
        names = (str(spec.fixed), str(spec.moving))
        fixed, moving = check_pair(fixed_raster.pixels, moving_raster.pixels, names, config.channel)
        points = None
        if spec.points_fixed is not None and spec.points_moving is not None:
            points = (read_points(spec.points_fixed), read_points(spec.points_moving))
        result = register(fixed, moving, config, points=points)
        warped = _warped_name(moving, fixed_raster.meta)
        outputs = {"warped": None if result.status == "failed" else warped, "transform": "transform.json"}
        write_registration(
            result,
            moving,
            fixed,
            warped=folder / warped,
            transform=folder / "transform.json",
            report=folder / "report.json",
            extra={"name": spec.name, "kind": spec.kind, **_recorded(spec, config), "outputs": outputs},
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
    prints = {k: None if v is None else fingerprint(v) for k, v in paths.items()}
    return {**files, "fingerprints": prints, "options": _json(config)}


def _json(config: RegisterConfig) -> dict[str, Any]:
    """The options of ``config`` in JSON types (tuples become lists)."""
    options: dict[str, Any] = json.loads(json.dumps(dataclasses.asdict(config)))
    return options


def same_options(recorded: Any, current: dict[str, Any], defaults: dict[str, Any]) -> bool:
    """Whether a report's ``recorded`` options are ``current`` ones (both in JSON types).

    An option that the report lacks counts as recorded at its default: it was added
    after the report was written, and its default does what the code did before.
    Nested options (``local_options``, ``features``) follow the same rule.
    """
    if not isinstance(recorded, dict) or set(recorded) - set(current):
        return False
    for key, value in current.items():
        if key not in recorded:
            if value != defaults.get(key, object()):
                return False
        elif isinstance(value, dict) and isinstance(recorded[key], dict):
            if not same_options(recorded[key], value, defaults.get(key) or {}):
                return False
        elif recorded[key] != value:
            return False
    return True


def finished(spec: PairSpec, out: Path, config: RegisterConfig) -> dict[str, Any] | None:
    """The summary row of a pair already done in ``out`` with ``config`` (None: to do).

    A pair counts as done only when its report records the same input files, input
    contents, options and ``ahfd`` version, and its outputs exist and read back: a re-run
    with other options, a replaced input, another manifest entry under the same name or a
    deleted or truncated output redoes it.
    """
    report = out / spec.name / "report.json"
    try:
        payload = json.loads(report.read_text())
    except (OSError, ValueError):
        return None
    # Anything but a report this module wrote (a status, a dict of timings) is redone.
    if not isinstance(payload, dict) or payload.get("status") not in ("ok", "low_confidence", "failed"):
        return None
    if payload.get("ahfd_version") != ahfd.__version__:
        return None
    recorded = _recorded(spec, config)
    if any(payload.get(k) != v for k, v in recorded.items() if k != "options"):
        return None
    if not same_options(payload.get("options"), recorded["options"], _json(RegisterConfig())):
        return None
    if not _outputs_read_back(out / spec.name, payload.get("outputs")):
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


def _outputs_read_back(folder: Path, outputs: Any) -> bool:
    """Whether the outputs a report lists are there and decode (a truncated image does not)."""
    if not isinstance(outputs, dict) or not isinstance(outputs.get("transform"), str):
        return False
    try:
        Transform.load(folder / os.path.basename(outputs["transform"]))
        if isinstance(outputs.get("warped"), str):
            read_raster(folder / os.path.basename(outputs["warped"]))
    except (AHFDError, OSError, ValueError):
        return False
    return True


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
