"""Flags generated from the frozen config dataclasses, and the decorator that makes a command of a function.

An :class:`OptionGroup` offers some fields of a config as ``--field-name`` flags, with the
config's defaults and the help of its numpydoc ``Attributes`` section
(:func:`attribute_help`), so each default has one home. :func:`command` gives a function
the flags of its groups and the options every command has (``-q/--quiet``,
``-v/--verbose``, ``--threads N``), builds the configs from the flags and turns every
:class:`ahfd.AHFDError` into one ``ahfd: error:`` line that names flags, not fields.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import inspect
import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import typer

from ahfd.config import (
    CONTRAST_METHODS,
    CORNER_METHODS,
    DESCRIPTORS,
    AHFDConfig,
    DescribeConfig,
    DetectConfig,
    EntropyConfig,
    MatchConfig,
    PreprocessConfig,
)
from ahfd.errors import AHFDError
from cli.console import EXIT_INTERRUPTED, EXIT_TERMINATED, Terminated, detail, fail, name_flags, session
from infra.rerun_observer import parse_rerun_spec
from pair.homography import ESTIMATORS, HomographyConfig

__all__ = [
    "AHFD_OPTIONS",
    "HOMOGRAPHY_OPTIONS",
    "MATCH_OPTIONS",
    "RERUN_OPTIONS",
    "DrawOpt",
    "ForceOpt",
    "ImageArg",
    "OptionGroup",
    "attribute_help",
    "command",
    "flag_of",
]


def flag_of(field: str) -> str:
    """The flag of a field or parameter, as typer names it: ``work_megapix`` -> ``--work-megapix``."""
    return "--" + field.replace("_", "-")


def attribute_help(*config_types: type) -> dict[str, str]:
    """Each attribute's description from the numpydoc "Attributes" sections of classes.

    Parameters
    ----------
    *config_types : type
        Classes whose docstring has an ``Attributes`` section.

    Returns
    -------
    dict
        ``{attribute: one-line description}``, RST literals unquoted.
    """
    helps: dict[str, str] = {}
    for cls in config_types:
        section = (inspect.getdoc(cls) or "").partition("Attributes\n----------\n")[2]
        section = re.split(r"\n\S[^\n]*\n-{3,}\n", section)[0]  # up to the next section
        names: list[str] = []
        for line in section.splitlines():
            if line and not line[0].isspace():
                names = [n.strip() for n in line.partition(" :")[0].split(",")]
                helps.update(dict.fromkeys(names, ""))
            elif line.strip():
                for n in names:
                    helps[n] = f"{helps[n]} {line.strip()}".strip()
    return {k: _first_clause(v) for k, v in helps.items()}


def _first_clause(text: str) -> str:
    """``text`` up to its first ``;`` or sentence end, without RST markup, as a sentence."""
    text = re.sub(r":\w+:`([^`]*)`", r"\1", text).replace("``", "")
    depth = 0
    for i, ch in enumerate(text):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if depth == 0 and ch in ";." and text[i + 1 : i + 2] in (" ", ""):
            text = text[:i]
            break
    return f"{text}." if text else ""


@dataclass(frozen=True)
class OptionGroup:
    """Flags for some fields of a config, shown in one help panel.

    Attributes
    ----------
    keyword : str
        Keyword argument through which a command receives the built config.
    panel : str
        Help panel title.
    types : Mapping[str, Any]
        ``{field: annotation}`` of the fields offered as ``--field-name`` flags.
    defaults : Mapping[str, Any]
        ``{field: default}``, taken from the config dataclass.
    build : callable
        ``build(**{field: value}) -> config``.
    helps : Mapping[str, str]
        ``{field: help text}``.
    when_omitted : Mapping[str, str]
        What a field whose default is None means (else: chosen adaptively).
    """

    keyword: str
    panel: str
    types: Mapping[str, Any]
    defaults: Mapping[str, Any]
    build: Callable[..., Any]
    helps: Mapping[str, str]
    when_omitted: Mapping[str, str] = dataclasses.field(default_factory=dict)

    def parameters(self) -> list[inspect.Parameter]:
        """The flags as keyword-only parameters typer understands."""
        return [
            inspect.Parameter(
                name,
                inspect.Parameter.KEYWORD_ONLY,
                default=self.defaults[name],
                annotation=Annotated[tp, typer.Option(help=self.help(name), rich_help_panel=self.panel)],
            )
            for name, tp in self.types.items()
        ]

    def help(self, name: str) -> str:
        """Help of one flag; a field whose default is None is chosen adaptively."""
        if self.defaults[name] is None:
            return f"{self.helps.get(name, '')} {self.when_omitted.get(name, 'Adaptive when omitted.')}"
        return self.helps.get(name, "")


# ------------------------------------------------------------------ options of every command

#: The most ``--threads`` a command takes: far more than any machine's cores, far fewer than the
#: threads a process may start (100,000 made OpenCV print one line per thread it failed to start).
MAX_THREADS = 1024
#: Help panel of the options every command has.
COMMON_PANEL = "Output and threads"
_COMMON: dict[str, tuple[Any, Any]] = {
    "quiet": (
        bool,
        typer.Option(
            "--quiet",
            "-q",
            help="Print errors and warnings only: no summary, no progress.",
            rich_help_panel=COMMON_PANEL,
        ),
    ),
    "verbose": (
        bool,
        typer.Option(
            "--verbose",
            "-v",
            help="Also print every setting and stage times on stderr.",
            rich_help_panel=COMMON_PANEL,
        ),
    ),
    "threads": (
        int | None,
        typer.Option(
            "--threads",
            min=1,
            max=MAX_THREADS,
            metavar="N",
            help="Threads of OpenCV and of AHFD's pool (cv2.setNumThreads), at most "
            f"{MAX_THREADS}. [default: OpenCV's, every core]",
            rich_help_panel=COMMON_PANEL,
        ),
    ),
}
_COMMON_DEFAULTS: dict[str, Any] = {"quiet": False, "verbose": False, "threads": None}


def _common_parameters() -> list[inspect.Parameter]:
    return [
        inspect.Parameter(
            name,
            inspect.Parameter.KEYWORD_ONLY,
            default=_COMMON_DEFAULTS[name],
            annotation=Annotated[tp, info],
        )
        for name, (tp, info) in _COMMON.items()
    ]


@contextlib.contextmanager
def threads_set(threads: int | None) -> Iterator[None]:
    """``cv2.setNumThreads(threads)`` for the command (AHFD's pool follows it), restored afterwards."""
    if threads is None:
        yield
        return
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


def command(*groups: OptionGroup) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Make a function a command with the flags of ``groups`` and the options every command has.

    The function declares ``*, <group.keyword>: <config type>`` for each group and
    receives the config built from the flags. Every :class:`ahfd.AHFDError` becomes a
    one-line message naming flags (:func:`cli.console.name_flags`) and exit code 2;
    Ctrl-C becomes exit code 130. ``cli.app`` registers the result by name.

    Parameters
    ----------
    *groups : OptionGroup

    Returns
    -------
    callable
        The decorator; the command it returns carries ``flags``, ``{field: flag}``.
    """

    def decorate(fn: Callable[..., None]) -> Callable[..., None]:
        signature = inspect.signature(fn, eval_str=True)  # the modules use postponed annotations
        keywords = {g.keyword for g in groups}
        own = [p for p in signature.parameters.values() if p.name not in keywords]
        params = [*own, *(p for g in groups for p in g.parameters()), *_common_parameters()]
        flags = {p.name: flag_of(p.name) for p in own} | {n: flag_of(n) for g in groups for n in g.types}

        @functools.wraps(fn)
        def run(**kwargs: Any) -> None:
            common = {name: kwargs.pop(name) for name in _COMMON}
            with session(common["quiet"], common["verbose"]), threads_set(common["threads"]):
                try:
                    values = {g.keyword: {name: kwargs.pop(name) for name in g.types} for g in groups}
                    detail([_settings(g, values[g.keyword]) for g in groups])
                    for g in groups:
                        kwargs[g.keyword] = g.build(**values[g.keyword])
                    fn(**kwargs)
                except AHFDError as exc:
                    raise fail(name_flags(str(exc), flags)) from None
                except Terminated:
                    raise fail("terminated", EXIT_TERMINATED) from None
                except KeyboardInterrupt:
                    raise fail("interrupted", EXIT_INTERRUPTED) from None
                except SystemError as exc:  # Ctrl-C inside a compiled call ("returned ... exception set")
                    cause = exc.__cause__ or exc.__context__
                    if not isinstance(cause, KeyboardInterrupt):
                        raise
                    terminated = isinstance(cause, Terminated)
                    code = EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
                    raise fail("terminated" if terminated else "interrupted", code) from None

        run.__signature__ = signature.replace(parameters=params)  # type: ignore[attr-defined]
        run.__annotations__ = {p.name: p.annotation for p in params}
        run.flags = flags  # type: ignore[attr-defined]
        return run

    return decorate


def _settings(group: OptionGroup, values: Mapping[str, Any]) -> str:
    """One ``--verbose`` line: the group's flags as they could be typed (``auto``: chosen adaptively)."""

    def typed(name: str, value: Any) -> str:
        if isinstance(value, bool):
            return flag_of(name) if value else "--no-" + flag_of(name)[2:]
        return f"{flag_of(name)} {'auto' if value is None else value}"

    return f"{group.panel}: " + " ".join(typed(k, v) for k, v in values.items())


# ------------------------------------------------------------------ the shared option groups

AHFD_OPTIONS = OptionGroup(
    keyword="config",
    panel="AHFD detector",
    types={
        "max_keypoints": int,
        "corners": Literal[CORNER_METHODS],
        "blobs": bool,
        "descriptor": Literal[DESCRIPTORS],
        "upright": bool,
        "contrast": Literal[CONTRAST_METHODS],
        "sigma": float | None,
        "entropy_threshold": float | None,
        "block_size": int,
        "fast_threshold": int,
        "hessian_threshold": float,
        "octaves": int,
    },
    defaults=AHFDConfig().options(),
    build=AHFDConfig.from_options,
    helps=attribute_help(PreprocessConfig, EntropyConfig, DetectConfig, DescribeConfig),
)
MATCH_OPTIONS = OptionGroup(
    keyword="match_config",
    panel="Matching",
    types={"ratio": float, "adaptive_ratio": bool, "min_matches": int, "max_ratio": float, "mutual": bool},
    defaults=dataclasses.asdict(MatchConfig()),
    build=MatchConfig,
    helps=attribute_help(MatchConfig),
)
HOMOGRAPHY_OPTIONS = OptionGroup(
    keyword="homography",
    panel="Homography",
    types={"estimator": Literal[tuple(ESTIMATORS)], "reproj_threshold": float, "min_inliers": int},
    defaults=dataclasses.asdict(HomographyConfig()),
    build=HomographyConfig,
    helps=attribute_help(HomographyConfig),
)
RERUN_OPTIONS = OptionGroup(
    keyword="rerun",
    panel="Visual debugging",
    types={"rerun": str},
    defaults={"rerun": "off"},
    build=lambda rerun: parse_rerun_spec(rerun),
    helps={
        "rerun": "Log every stage to the rerun viewer: spawn (open one), save:PATH.rrd (a recording; "
        "--force replaces it), connect:URL (a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy) "
        "or off. See docs/rerun.md."
    },
)

# ------------------------------------------------------------------ arguments several commands share

ImageArg = Annotated[Path, typer.Argument(help="Input image (PNG, JPEG, TIFF, ...); never modified.")]
DrawOpt = Annotated[Path | None, typer.Option("--draw", help="Write a drawing (PNG) here.")]
#: ``--force`` means the same in every command: replace what exists.
FORCE_HELP = "Replace existing outputs (files, the --rerun recording)."
ForceOpt = Annotated[bool, typer.Option("--force", "-f", help=FORCE_HELP)]
#: The suffix of the help of a JSON output.
TO_STDOUT = " (- for standard output)"
