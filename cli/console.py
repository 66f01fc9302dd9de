"""What the command line says: errors, warnings, summaries, details and progress.

One style for every command:

- ``ahfd: error: <what is wrong>; <what to do>`` on stderr, one line, then exit
  :data:`EXIT_USAGE` (bad input, option or output path) or another code of :data:`EXIT_CODES`;
- ``ahfd: warning: ...`` on stderr, and the command goes on;
- the summary on stdout (on stderr when a JSON output goes to stdout, ``-o -``), not
  with ``--quiet``; details on stderr with ``--verbose``;
- progress bars on stderr, and only when stderr is a terminal (never in a file or a pipe).

Option names in messages are the flags a user types (:func:`name_flags` turns a config's
``work_megapix=0`` into ``--work-megapix 0``). This module imports no domain code, and
rich's progress only when a bar is shown.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import typer

__all__ = [
    "EXIT_CODES",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_TERMINATED",
    "EXIT_USAGE",
    "EXIT_WARNING",
    "Steps",
    "Terminated",
    "counter",
    "detail",
    "echo",
    "error",
    "fail",
    "name_flags",
    "steps",
    "warn",
]

#: Exit codes, the same for every command.
EXIT_OK = 0
EXIT_WARNING = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
#: What each exit code means (``ahfd --help``, each command's help and docs/cli.md).
EXIT_CODES = {
    EXIT_OK: "success",
    EXIT_WARNING: "finished with a warning status (no verified homography, images left out of a "
    "panorama, a low_confidence or failed registration, unreadable pairs, no results)",
    EXIT_USAGE: "bad input, option or output path, or a usage error",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C)",
    EXIT_TERMINATED: "terminated (SIGTERM)",
}
EXIT_CODES_HELP = (
    "Exit codes: " + "; ".join(f"{code} {meaning}" for code, meaning in EXIT_CODES.items()) + "."
)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is (:func:`cli.main` installs the handler): it unwinds
    like Ctrl-C, so temporary files are removed, and ends with :data:`EXIT_TERMINATED`."""


@dataclass
class _State:
    """How chatty this run is, and whether stdout carries a JSON document."""

    quiet: bool = False
    verbose: bool = False
    stdout_taken: bool = False


STATE = _State()


@contextmanager
def session(quiet: bool = False, verbose: bool = False) -> Iterator[None]:
    """The console settings of one command run (``-q``, ``-v``), restored afterwards."""
    before = (STATE.quiet, STATE.verbose, STATE.stdout_taken)
    STATE.quiet, STATE.verbose, STATE.stdout_taken = quiet, verbose and not quiet, False
    try:
        yield
    finally:
        STATE.quiet, STATE.verbose, STATE.stdout_taken = before


def take_stdout() -> None:
    """Mark stdout as carrying a JSON document: summaries go to stderr from now on."""
    STATE.stdout_taken = True


def error(message: str) -> None:
    """Print ``ahfd: error: message`` on stderr (one line)."""
    typer.echo(f"ahfd: error: {' '.join(message.split())}", err=True)


def fail(message: str, code: int = EXIT_USAGE) -> typer.Exit:
    """Print ``ahfd: error: message`` on stderr and return the exit to raise."""
    error(message)
    return typer.Exit(code)


def warn(message: str) -> None:
    """Print ``ahfd: warning: message`` on stderr; the command goes on."""
    typer.echo(f"ahfd: warning: {message}", err=True)


def echo(lines: Sequence[str]) -> None:
    """Print summary lines: on stdout (stderr when stdout carries JSON); nothing with ``--quiet``."""
    if lines and not STATE.quiet:
        typer.echo("\n".join(lines), err=STATE.stdout_taken)


def detail(lines: Sequence[str]) -> None:
    """Print lines on stderr with ``--verbose`` only."""
    if lines and STATE.verbose:
        typer.echo("\n".join(lines), err=True)


def name_flags(message: str, flags: Mapping[str, str]) -> str:
    """``message`` with config field names turned into the flags that set them.

    ``work_megapix=0.0 is invalid`` becomes ``--work-megapix 0.0 is invalid`` and
    ``BenchConfig.methods is empty`` becomes ``--methods is empty``; a bare name is turned
    only when it has an underscore (``reproj_threshold``), so that words like ``mode`` in
    prose stay words.

    Parameters
    ----------
    message : str
    flags : mapping
        ``{field: "--flag"}`` of the command.

    Returns
    -------
    str
    """
    if not flags:
        return message
    names = "|".join(sorted(map(re.escape, flags), key=len, reverse=True))

    def flag(match: re.Match[str]) -> str:
        prefix, name, assigned = match.group(1), match.group(2), match.group(3)
        if assigned:
            return f"{flags[name]} "
        return flags[name] if prefix or "_" in name else match.group(0)

    return re.sub(rf"(?<![\w.-])([A-Z]\w*Config\.)?({names})\b(=)?", flag, message)


def _bar_shown() -> bool:
    return not STATE.quiet and sys.stderr.isatty()


class _Quiet:
    """The interface of a rich progress bar that shows nothing (rich is not imported)."""

    def add_task(self, description: str, total: float | None = None) -> int:
        return 0

    def update(self, task: int, **fields: object) -> None:
        return None


@contextmanager
def _bar(columns: str) -> Iterator[Any]:
    """A rich progress bar on stderr (with elapsed and remaining time when ``columns == "timed"``),
    or :class:`_Quiet` when none is shown."""
    if not _bar_shown():
        yield _Quiet()
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        SpinnerColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    times = [TimeElapsedColumn(), TimeRemainingColumn()] if columns == "timed" else []
    progress = Progress(
        SpinnerColumn(),
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        *times,
        console=Console(stderr=True),
        transient=True,
    )
    with progress:
        yield progress


class Steps:
    """``step(description)`` marks the previous step done and names the next;
    ``step.count(done, total)`` shows a count within the current one (tiles written)."""

    def __init__(self, progress: Any, task: int) -> None:
        self._progress, self._task = progress, task
        self._started, self._description = False, ""

    def __call__(self, description: str) -> None:
        self._progress.update(self._task, description=description, advance=1 if self._started else 0)
        self._started, self._description = True, description

    def count(self, done: int, total: int) -> None:
        self._progress.update(self._task, description=f"{self._description}: {done}/{total}")


@contextmanager
def steps(total: int) -> Iterator[Steps]:
    """A transient bar counting ``total`` steps, on stderr and only on a terminal (:class:`Steps`)."""
    with _bar("steps") as progress:
        yield Steps(progress, progress.add_task("", total=total))


@contextmanager
def counter(description: str) -> Iterator[Callable[[int, int], None]]:
    """A bar with elapsed and remaining time, on stderr and only on a terminal.

    Yields ``update(done, total)``.
    """
    with _bar("timed") as progress:
        task = progress.add_task(description, total=None)

        def update(done: int, total: int) -> None:
            progress.update(task, completed=done, total=total)

        yield update
