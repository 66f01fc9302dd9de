"""The flags of ``ahfd stitch`` and ``ahfd register`` are the libraries' own tables of options."""

from __future__ import annotations

import dataclasses
import re

from typer.testing import CliRunner

import cli
import register.config
import stitch.config
from cli.commands.register import REGISTER_OPTIONS
from cli.commands.stitch import STITCH_OPTIONS


def _help(command: str) -> str:
    result = CliRunner().invoke(cli.app, [command, "--help"])
    assert result.exit_code == 0, result.output
    return re.sub(r"\s+", " ", re.sub(r"[│╭╮╰╯─]", " ", result.output))


def test_the_stitch_flags_are_the_stitchers_table_with_its_defaults() -> None:
    assert dict(STITCH_OPTIONS.types) == stitch.config.OPTIONS
    defaults = stitch.config.StitchConfig()
    assert STITCH_OPTIONS.defaults == {k: getattr(defaults, k) for k in stitch.config.OPTIONS}
    text = _help("stitch")
    for name in stitch.config.OPTIONS:
        assert "--" + name.replace("_", "-") in text, name


def test_the_register_flags_are_the_registrations_table_with_its_defaults() -> None:
    assert dict(REGISTER_OPTIONS.types) == register.config.OPTIONS
    defaults = {f.name: f.default for f in dataclasses.fields(register.config.RegisterConfig)}
    assert REGISTER_OPTIONS.defaults == {k: defaults[k] for k in register.config.OPTIONS}
    for command in ("register", "register-batch"):
        text = _help(command)
        assert all("--" + name.replace("_", "-") in text for name in register.config.OPTIONS), command
