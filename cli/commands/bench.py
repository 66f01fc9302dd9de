"""``ahfd bench``: AHFD against classical detectors on synthetic and real pairs (:mod:`bench`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any

import typer

from ahfd.errors import InvalidParameterError
from bench import METHODS, BenchConfig, run_bench
from bench.methods import split_known
from bench.observe import bench_blueprint
from bench.report import DEFAULT_OUT, check_out, write_report
from cli.console import EXIT_WARNING, counter, echo, fail, warn
from cli.options import command
from cli.outputs import observing, written
from infra.errors import OutputError
from infra.rerun_observer import RerunSink, parse_rerun_spec

__all__ = ["bench", "check_recording"]

_DEFAULT: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(BenchConfig)}


def check_recording(sink: RerunSink | None, out: Path, force: bool) -> None:
    """Refuse a ``save:`` recording that exists (without ``force``), is a folder or lies in ``out``.

    Raises
    ------
    FileExistsError, NotADirectoryError
        Naming the path.
    """
    path = sink.path if sink is not None else None
    if path is None:
        return
    if path.is_dir():
        raise NotADirectoryError(f"{path}: is a folder; give the recording a file name")
    if out.resolve() in path.resolve().parents:
        raise FileExistsError(f"{path}: is inside --out {out}, which is replaced whole; save it elsewhere")
    if path.exists() and not force:
        raise FileExistsError(f"{path}: already exists; pass --force to overwrite it or choose another path")


@command()
def bench(
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Folder for tables, JSON and figures (written atomically).")
    ] = DEFAULT_OUT,
    methods: Annotated[
        str, typer.Option(help=f"Comma-separated methods, from: {', '.join(METHODS)}.")
    ] = ",".join(_DEFAULT["methods"]),
    quick: Annotated[
        bool, typer.Option(help="Smoke run: 2 source images, every transformation, 1 real pair per kind.")
    ] = _DEFAULT["quick"],
    workers: Annotated[
        int, typer.Option(min=1, help="Local worker processes, 1 thread each (1: in-process, no Dask).")
    ] = _DEFAULT["workers"],
    scheduler: Annotated[
        str | None, typer.Option(help="Address of an existing Dask scheduler (overrides --workers).")
    ] = _DEFAULT["scheduler"],
    images: Annotated[
        Path | None,
        typer.Option(help="Folder of source images for the synthetic pairs (default: skimage.data)."),
    ] = _DEFAULT["images"],
    manifest: Annotated[
        Path | None, typer.Option(help="Manifest of real pairs with ground-truth homographies (pairs.json).")
    ] = _DEFAULT["manifest"],
    force: Annotated[
        bool,
        typer.Option(
            "--force", "-f", help="Replace existing outputs (a non-empty --out folder, the recording)."
        ),
    ] = False,
    rerun: Annotated[
        str,
        typer.Option(
            help="Log every pair's metrics per method to the rerun viewer: spawn (open one), "
            "save:PATH.rrd (a recording outside --out; --force replaces it), connect:URL "
            "(a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy) or off. See docs/rerun.md.",
            rich_help_panel="Visual debugging",
        ),
    ] = "off",
) -> None:
    """Compare AHFD with SIFT, SURF, ORB, BRISK, FAST/Harris+BRIEF and AKAZE on synthetic and real pairs.

    Exit 1 when no method gave a result.
    """
    sink = parse_rerun_spec(rerun)
    # Given on the command line, a missing source is a mistake (the library skips it: the
    # default manifest, ../shared/data, may be absent).
    if images is not None and not images.is_dir():
        raise fail(f"--images {images}: no such folder; give a folder of images, or leave --images out")
    if manifest is not None and manifest != _DEFAULT["manifest"] and not manifest.is_file():
        raise fail(f"--manifest {manifest}: no such file; give a pairs.json, or leave --manifest out")
    try:
        check_out(out, force)
        check_recording(sink, out, force)
        config = BenchConfig(
            methods=tuple(m.strip() for m in methods.split(",") if m.strip()),
            quick=quick,
            workers=workers,
            scheduler=scheduler,
            images=images,
            manifest=manifest,
        )
    except (FileExistsError, NotADirectoryError) as exc:
        raise OutputError(str(exc)) from None
    except ValueError as exc:  # BenchConfig's checks name its fields: the decorator names the flags
        raise InvalidParameterError(str(exc)) from None
    for name in split_known(config.methods)[1]:
        warn(f"unknown method {name!r} skipped; known methods: {', '.join(METHODS)}")
    with counter("pairs") as progress, observing(sink, images=(), blueprint=bench_blueprint) as observer:
        report = run_bench(config, progress, observer)
    for skip in report.skipped:
        warn(f"skipped: {skip.message()}")
    try:
        write_report(report, out, force)
    except (FileExistsError, NotADirectoryError) as exc:
        raise OutputError(str(exc)) from None
    echo(
        [
            f"{len(report.rows)} method-pair results from {report.tasks} pairs in {report.wall_time:.1f} s "
            f"({report.execution}; {len(report.skipped)} skipped) -> {out / 'report.md'}",
            *written(
                [sink.path if sink is not None and sink.path is not None and sink.path.exists() else None]
            ),
        ]
    )
    if not report.rows:
        raise fail("no method gave a result; see the skipped pairs above", EXIT_WARNING)
