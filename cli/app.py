"""The ``ahfd`` typer app: the table of commands, loaded on dispatch, and one error style.

:data:`COMMANDS` names each command's module, function and one-line help. ``ahfd --help``
lists them from the table alone; a command's module (and the library it drives) is
imported only when that command runs or shows its own help, so the app starts at once.
:class:`CommandGroup` also prints click's and typer's usage errors as one
``ahfd: error: ...`` line (no boxed panel) and gives every command the same exit codes
(:data:`cli.console.EXIT_CODES`).
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Annotated, Any

import typer
from typer import _click as click
from typer._click import exceptions as click_errors
from typer.core import TyperCommand, TyperGroup
from typer.main import get_command_from_info
from typer.models import CommandInfo

from cli.coerce import PlainParams
from cli.console import EXIT_CODES_HELP, EXIT_INTERRUPTED, EXIT_TERMINATED, EXIT_USAGE, Terminated, error

__all__ = ["COMMANDS", "CommandGroup", "Entry", "app", "load"]


@dataclass(frozen=True)
class Entry:
    """One command of :data:`COMMANDS`.

    Attributes
    ----------
    module : str
        Module defining the command (imported on dispatch).
    function : str
        The command function in it (made by :func:`cli.options.command`), or a table
        ``{subcommand: function}`` for a command with subcommands (``ahfd transform apply``).
    help : str
        One line for ``ahfd --help``: the first line of the function's docstring.
    """

    module: str
    function: str
    help: str


#: The commands, in the order ``ahfd --help`` lists them. A new command is one entry here
#: and one module in ``cli/commands/``.
COMMANDS: dict[str, Entry] = {
    "demo": Entry(
        "cli.commands.demo",
        "demo",
        "Run the main jobs on the embedded samples: match a pair, stitch a panorama, register.",
    ),
    "detect": Entry(
        "cli.commands.detect",
        "detect",
        "Detect and describe AHFD keypoints of IMAGE; summarise, and write JSON, .npy and a drawing.",
    ),
    "match": Entry(
        "cli.commands.match",
        "match",
        "Match IMAGE1 to IMAGE2 and fit a homography x2 ~ H x1; exit 1 when none is verified.",
    ),
    "stitch": Entry(
        "cli.commands.stitch",
        "stitch",
        "Stitch overlapping photos (--mode panorama) or scans (--mode scans) into one image.",
    ),
    "register": Entry(
        "cli.commands.register",
        "register",
        "Align MOVING onto FIXED; exit 1 when the result is low_confidence or failed (see the report).",
    ),
    "register-batch": Entry(
        "cli.commands.register",
        "register_batch",
        "Register every pair of MANIFEST into OUT (resumes: finished pairs are not redone without --force).",
    ),
    "transform": Entry(
        "cli.commands.transform",
        "SUBCOMMANDS",
        "Use a saved transform again: warp images (apply), map points (points), export it for ITK or OpenCV.",
    ),
    "bench": Entry(
        "cli.commands.bench",
        "bench",
        "Compare AHFD with SIFT, SURF, ORB, BRISK, FAST/Harris+BRIEF and AKAZE on synthetic and real pairs.",
    ),
}

_loaded: dict[str, click.Command] = {}
#: A flag quoted in click's messages: ``'--corners'``, ``'-o' / '--out'``.
_QUOTED_FLAG = re.compile(r"'(-{1,2}[\w-]+)'")


def load(name: str) -> click.Command:
    """The click command ``name`` of :data:`COMMANDS`, its module imported now (once)."""
    if name not in _loaded:
        entry = COMMANDS[name]
        target = getattr(importlib.import_module(entry.module), entry.function)
        if isinstance(target, Mapping):
            group = SubcommandGroup(name=name, help=entry.help, epilog=EXIT_CODES_HELP, no_args_is_help=True)
            for sub, function in target.items():
                group.add_command(_command(sub, function))
            _loaded[name] = group
        else:
            _loaded[name] = _command(name, target)
    return _loaded[name]


def _command(name: str, function: Callable[..., None]) -> click.Command:
    info = CommandInfo(name=name, cls=Command, callback=function, epilog=EXIT_CODES_HELP)
    return get_command_from_info(info, pretty_exceptions_short=True, rich_markup_mode="rich")


class Command(PlainParams, TyperCommand):
    """An ``ahfd`` command: typer's, its flags converted without pydantic (:mod:`cli.coerce`)."""


class SubcommandGroup(PlainParams, TyperGroup):
    """A command with subcommands (``ahfd transform apply``); its errors go through the app's."""


class Interrupted(click.ClickException):
    """Ctrl-C or SIGTERM outside a command's body (parsing its flags, importing its module):
    typer would end it with exit 130 and no word, SIGTERM's too."""

    def __init__(self, terminated: bool) -> None:
        super().__init__("terminated" if terminated else "interrupted")
        self.exit_code = EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


@contextmanager
def interruptions() -> Iterator[None]:
    """Ctrl-C and SIGTERM as :class:`Interrupted`, which the app prints as one line."""
    try:
        yield
    except KeyboardInterrupt as exc:
        raise Interrupted(isinstance(exc, Terminated)) from None


class CommandGroup(PlainParams, TyperGroup):
    """The ``ahfd`` group: commands from :data:`COMMANDS`, errors as ``ahfd: error: ...``."""

    _listing = False

    def make_context(self, *args: Any, **kwargs: Any) -> click.Context:
        with interruptions():
            return super().make_context(*args, **kwargs)

    def invoke(self, ctx: click.Context) -> Any:
        with interruptions():
            return super().invoke(ctx)

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        entry = COMMANDS.get(cmd_name)
        if entry is None:
            return None
        if self._listing:  # the group's help needs names and one line each, not the modules
            return TyperCommand(cmd_name, help=entry.help, short_help=entry.help)
        return load(cmd_name)

    @contextmanager
    def _listed(self) -> Iterator[None]:
        self._listing = True
        try:
            yield
        finally:
            self._listing = False

    def format_help(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        with self._listed():
            super().format_help(ctx, formatter)

    def resolve_command(
        self, ctx: click.Context, args: list[str]
    ) -> tuple[str | None, click.Command | None, list[str]]:
        try:
            return super().resolve_command(ctx, args)
        except click_errors.UsageError as exc:
            from difflib import get_close_matches

            close = get_close_matches(args[0], list(COMMANDS)) if args else []
            if close and "Did you mean" not in exc.message:
                exc.message = f"{exc.message.rstrip('.')}; did you mean {' or '.join(close)}?"
            raise

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        windows_expand_args: bool = True,
        **extra: Any,
    ) -> Any:
        """Run the command line; usage errors print one ``ahfd: error:`` line and exit 2."""
        code = self._run(args, complete_var, windows_expand_args, **extra)
        if standalone_mode:
            sys.exit(code)
        return code

    def _run(self, args: Sequence[str] | None, complete_var: str | None, expand: bool, **extra: Any) -> int:
        try:
            result = super().main(args, "ahfd", complete_var, False, expand, **extra)
        except click_errors.NoArgsIsHelpError as exc:  # ``ahfd`` alone: the help
            exc.show()
            return EXIT_USAGE
        except click_errors.UsageError as exc:
            error(usage_message(exc, sys.argv[1:] if args is None else args))
            return exc.exit_code
        except click.ClickException as exc:
            error(exc.format_message())
            return exc.exit_code
        except typer.Abort:  # end of input at a prompt
            error("interrupted")
            return EXIT_INTERRUPTED
        return result if isinstance(result, int) else 0


def usage_message(exc: click_errors.UsageError, args: Sequence[str] = ()) -> str:
    """Click's or typer's usage error as one line naming the flag as typed, and where to read more.

    An unknown option that is a file of the command line (``-scan.png``) is named as the file.
    """
    dashed = [a for a in args if a.startswith("-") and a != "-" and os.path.isfile(a)]
    if isinstance(exc, click_errors.NoSuchOption) and dashed:
        return (
            f"{dashed[0]}: a name starting with '-' reads as an option; give the file as ./{dashed[0]} "
            "or after --"
        )
    message = exc.format_message().replace("Value error, ", "").strip().rstrip(".")
    message = message[:1].lower() + message[1:]
    message = _QUOTED_FLAG.sub(r"\1", message)
    if exc.ctx is not None:
        message += f"{' S' if message.endswith('?') else '; s'}ee {exc.ctx.command_path} --help"
    return message


def show_version(value: bool) -> None:
    """``--version``: print the version and exit."""
    if value:
        import ahfd

        typer.echo(f"ahfd {ahfd.__version__}")
        raise typer.Exit()


app = typer.Typer(
    name="ahfd",
    cls=CommandGroup,
    epilog=EXIT_CODES_HELP,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


#: The help of ``ahfd --help`` (paragraphs; rich keeps each line break).
ROOT_HELP = (
    "Image stitching and registration on AHFD, the Adaptive Hybrid Feature Detector.\n\n"
    "Every command takes -q/--quiet, -v/--verbose, --threads N, --force (replace existing outputs) "
    "and --rerun; JSON outputs accept - for standard output. See docs/cli.md."
)


@app.callback(help=ROOT_HELP)
def root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=show_version, is_eager=True, help="Show the version and exit."),
    ] = False,
) -> None:
    """The options before the command (``ahfd --version``)."""
