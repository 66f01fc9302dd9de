"""Typer's conversion of the commands' flag values, without importing pydantic.

Typer (0.2x) converts every parameter value through a pydantic ``TypeAdapter``: the first
command-line value converted imports pydantic and builds one adapter per parameter, about
0.2-0.3 s of every ``ahfd`` run on this machine before any work. The commands use plain
annotations only (``bool``, ``int``, ``float``, ``str``, ``Path``, ``Literal`` choices and
lists of them); a command with :class:`PlainParams` gives those parameters a converter with
the same rules and messages (:func:`converter`), and leaves any other parameter, or a typer
without these internals, to typer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, get_args, get_origin

from typer import _click as click
from typer._click.exceptions import BadParameter

__all__ = ["PlainParams", "converter"]

try:  # typer's internals: without them, typer converts as it always does
    from typer._coercion import RuntimeParam
    from typer._param_types import coerce_cli_choice
    from typer._typing import is_literal_type, literal_values
except ImportError:  # pragma: no cover (another typer)
    RuntimeParam = None  # type: ignore[assignment,misc]

#: ``convert(value, ctx) -> value``, raising ValueError with the message to show.
Convert = Callable[[Any, Any], Any]


def _integer(value: Any, ctx: Any) -> int:
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    text = str(value).strip()
    try:
        return int(text)
    except ValueError:
        pass
    try:
        number = float(text) if "e" not in text.lower() else math.nan  # "5.0" is 5, "1e3" is not
    except ValueError:
        number = math.nan
    if not (math.isfinite(number) and number.is_integer()):
        raise ValueError("Input should be a valid integer, unable to parse string as an integer")
    return int(number)


def _number(value: Any, ctx: Any) -> float:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    try:
        return float(str(value).strip())
    except ValueError:
        raise ValueError("Input should be a valid number, unable to parse string as a number") from None


def _ranged(convert: Convert, low: float | None, high: float | None) -> Convert:
    def ranged(value: Any, ctx: Any) -> Any:
        number = convert(value, ctx)
        if low is not None and number < low:
            raise ValueError(f"Input should be greater than or equal to {low}")
        if high is not None and number > high:
            raise ValueError(f"Input should be less than or equal to {high}")
        return number

    return ranged


_TRUE = ("1", "on", "t", "true", "y", "yes")
_FALSE = ("", "0", "off", "f", "false", "n", "no")


def _boolean(value: Any, ctx: Any) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    raise ValueError("Input should be a valid boolean, unable to interpret input")


def _path(value: Any, ctx: Any) -> Path:
    return value if isinstance(value, Path) else Path(value)


def _text(value: Any, ctx: Any) -> str:
    return value if isinstance(value, str) else str(value)


def _plain_path(info: Any) -> bool:
    """Whether a ``Path`` parameter sets none of typer's path checks (exists, resolve_path, ...)."""
    checks = ("exists", "writable", "resolve_path", "allow_dash", "path_type")
    permissive = ("file_okay", "dir_okay", "readable")
    return not any(getattr(info, k, None) for k in checks) and all(getattr(info, k, True) for k in permissive)


def converter(annotation: Any, info: Any) -> Convert | None:
    """The converter of one parameter's annotation, or None to leave it to typer.

    Parameters
    ----------
    annotation : type
        The parameter's annotation as typer resolved it (``Optional`` removed).
    info : typer.models.ParameterInfo
        Its ``typer.Option`` / ``typer.Argument`` settings.
    """
    if getattr(info, "parser", None) is not None or getattr(info, "click_type", None) is not None:
        return None
    if get_origin(annotation) is list:
        inner = converter(get_args(annotation)[0], info)
        return None if inner is None else (lambda value, ctx: [inner(v, ctx) for v in value])
    if is_literal_type(annotation):
        choices, sensitive = tuple(literal_values(annotation)), info.case_sensitive
        return lambda value, ctx: coerce_cli_choice(value, choices=choices, case_sensitive=sensitive, ctx=ctx)
    if annotation in (int, float):
        number = _integer if annotation is int else _number
        if getattr(info, "clamp", False):
            return None
        return number if info.min is None and info.max is None else _ranged(number, info.min, info.max)
    if annotation is str:
        return _text
    if annotation is bool:
        return _boolean
    if annotation is Path and _plain_path(info):
        return _path
    return None


if RuntimeParam is not None:

    @dataclass(frozen=True)
    class PlainParam(RuntimeParam):
        """A typer runtime parameter converting with :func:`converter`'s function."""

        convert: Convert

        def _coerce_value(self, value: Any, param: Any, ctx: click.Context) -> Any:
            try:
                return self.convert(value, ctx)
            except ValueError as exc:
                raise BadParameter(str(exc), ctx=ctx, param=param) from None


def _install(param: click.Parameter) -> None:
    descriptor = getattr(param, "type_descriptor", None)
    if descriptor is None or descriptor.file_annotation or getattr(param, "_runtime_param", 0) is not None:
        return
    convert = converter(descriptor.annotation, descriptor.parameter_info)
    if convert is not None:
        param._runtime_param = PlainParam(  # type: ignore[attr-defined]
            parameter_info=descriptor.parameter_info, annotation=descriptor.annotation, convert=convert
        )


class PlainParams:
    """Mixin of a typer command or group: every parameter it parses, ``--help`` included, converted
    by :func:`converter`'s functions where they apply."""

    def get_params(self, ctx: click.Context) -> list[click.Parameter]:
        params: list[click.Parameter] = super().get_params(ctx)  # type: ignore[misc]
        if RuntimeParam is not None:
            for param in params:
                _install(param)
        return params
