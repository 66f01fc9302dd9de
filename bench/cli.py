"""``ahfd bench``: the command line of the benchmark.

Register it on the project's Typer app with ``app.command("bench")(bench.cli.bench)``;
``python -m bench`` runs it on its own.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any

import typer

from ahfd.errors import InvalidParameterError
from infra.rerun_observer import RerunSink, open_observer, parse_rerun_spec

from .methods import METHODS, split_known
from .observe import bench_blueprint
from .report import DEFAULT_OUT, check_out, write_report
from .run import BenchConfig, run_bench

__all__ = ["bench"]

_DEFAULT: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(BenchConfig)}


def bench(
    out: Annotated[
        Path, typer.Option(help="Folder for tables, JSON and figures (written atomically).")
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
        bool, typer.Option(help="Replace an existing non-empty --out folder (and --rerun recording).")
    ] = False,
    rerun: Annotated[
        str,
        typer.Option(
            help="Log every pair's metrics per method to the rerun viewer: spawn (open one), "
            "save:PATH.rrd (a recording outside --out; --force replaces it), connect:URL "
            "(a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy) or off. See docs/rerun.md."
        ),
    ] = "off",
) -> None:
    """Compare AHFD with SIFT, SURF, ORB, BRISK, FAST/Harris+BRIEF and AKAZE on synthetic and real pairs."""
    try:
        check_out(out, force)
        sink = parse_rerun_spec(rerun)
        check_recording(sink, out, force)
    except (FileExistsError, NotADirectoryError, InvalidParameterError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    try:
        config = BenchConfig(
            methods=methods,
            quick=quick,
            workers=workers,
            scheduler=scheduler,
            images=images,
            manifest=manifest,
        )
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    for name in split_known(config.methods)[1]:
        typer.echo(f"warning: unknown method {name!r} skipped; known methods: {', '.join(METHODS)}", err=True)

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        transient=False,
    ) as bar:
        task = bar.add_task("pairs", total=None)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        with open_observer(sink, blueprint=bench_blueprint, warn=_warn) as observer:
            report = run_bench(config, progress, observer)
    for skip in report.skipped:
        typer.echo(f"skipped: {skip.message()}", err=True)
    try:
        write_report(report, out, force)
    except (FileExistsError, NotADirectoryError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    typer.echo(
        f"{len(report.rows)} method-pair results from {report.tasks} pairs in {report.wall_time:.1f} s "
        f"({report.execution}; {len(report.skipped)} skipped) -> {out / 'report.md'}"
    )
    if sink is not None and sink.path is not None and sink.path.exists():
        typer.echo(f"wrote {sink.path}")
    if not report.rows:
        raise typer.Exit(1)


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


def _warn(message: str) -> None:
    typer.echo(f"warning: {message}", err=True)
