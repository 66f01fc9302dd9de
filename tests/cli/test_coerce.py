"""The commands' flags convert without pydantic exactly as typer's pydantic adapters convert them."""

from __future__ import annotations

from pathlib import Path
from typing import Any, get_args, get_origin

import pytest
from typer._adapters import try_build_adapter
from typer.testing import CliRunner

import cli
from cli.app import COMMANDS, load
from cli.coerce import converter

#: Values a user may type, by annotation kind.
TYPED: dict[Any, tuple[str, ...]] = {
    int: ("5", " 7 ", "-3", "+4", "5.0", "5.5", "1_000", "x", "", "1e3", "0x10", "nan"),
    float: ("0.5", "1e-3", " -2 ", "x", "", "inf", "nan", "1_0", "3"),
    str: ("abc", "", "save:x.rrd", "-"),
    bool: ("true", "0", "yes", "maybe", "TRUE", "on", "", " t "),
    Path: ("a/b.png", "-", "", "~/x"),
}


def _outcome(convert: Any, value: Any) -> tuple[str, Any]:
    try:
        return "ok", convert(value)
    except Exception as exc:  # what each side says
        return "error", str(exc).splitlines()[1].strip().split(" [type=")[0] if "\n" in str(exc) else str(exc)


def _cases() -> list[tuple[str, str, Any, Any]]:
    cases = []
    for name in COMMANDS:
        for param in load(name).params:
            annotation, info = param.type_descriptor.annotation, param.type_descriptor.parameter_info
            leaf = get_args(annotation)[0] if get_origin(annotation) is list else annotation
            values = TYPED.get(leaf) or (*get_args(leaf), "bogus", str(get_args(leaf)[0]).upper())
            cases += [(name, param.name, annotation, info, v) for v in values]
    return cases


@pytest.mark.parametrize(("command", "flag", "annotation", "info", "value"), _cases())
def test_the_conversion_matches_typers_own(
    command: str, flag: str, annotation: Any, info: Any, value: str
) -> None:
    convert = converter(annotation, info)
    assert convert is not None, f"{command} --{flag} would import pydantic"
    adapter = try_build_adapter(annotation, info)
    typed = [value] if get_origin(annotation) is list else value
    ours = _outcome(lambda v: convert(v, None), typed)
    theirs = _outcome(adapter.validate_python, typed)
    assert ours[0] == theirs[0], (ours, theirs)
    if ours[0] == "ok":
        assert ours[1] == theirs[1] or (ours[1] != ours[1] and theirs[1] != theirs[1])  # nan
    elif "Input should" in theirs[1]:
        assert ours[1] == theirs[1]


def test_a_command_runs_without_importing_pydantic(tmp_path: Path) -> None:
    import subprocess
    import sys

    code = (
        "import sys, cli\n"
        "code = cli.app(['detect', sys.argv[1], '--max-keypoints', '300', '--threads', '2', '-q',"
        " '--corners', 'harris', '--sigma', '0.8', '-o', sys.argv[2]], standalone_mode=False)\n"
        "print(code, 'pydantic' in sys.modules)\n"
    )
    image = Path(cli.__file__).resolve().parents[1] / "samples" / "pair" / "image1.png"
    done = subprocess.run(
        [sys.executable, "-c", code, str(image), str(tmp_path / "k.json")], capture_output=True, text=True
    )
    assert done.stdout.split() == ["0", "False"], done.stderr
    assert CliRunner().invoke(cli.app, ["detect", str(image), "--threads", "0"]).exit_code == 2
