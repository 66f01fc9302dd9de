"""Property-based checks over every command's options, files and outputs (issue 15, item 6).

Each example runs one ``ahfd`` command in-process (typer's CliRunner) in a fresh folder of
tiny inputs, with one thing wrong: a number that is no number a user means (NaN, an
infinity, negative, zero, huge, text), a choice outside its table, an input file missing,
empty, a folder or garbage, an output that is an input, exists, is a folder or cannot be a
file. Every answer must be the documented one: exit 2 (cli.console.EXIT_USAGE) with exactly
one ``ahfd: error:`` line naming the option or the file as typed, no traceback, no file left
but the declared outputs, the inputs untouched. Valid values in unusual forms (any number a
flag takes, paths with spaces, non-ASCII or a leading '-') must work.

Bounded for ``make test``: inputs of 48 x 48 px, a few dozen examples per property, a fixed
seed (``derandomize``), so the file takes about half a minute on two cores.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import cli
from cli.console import EXIT_USAGE
from cli.options import MAX_THREADS

BOUNDED = settings(
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def bounded(examples: int) -> settings:
    """:data:`BOUNDED` with this many examples."""
    return settings(BOUNDED, max_examples=examples)


SIDE = 48
CAMERA = cv2.resize(skimage.data.camera(), (SIDE, SIDE), interpolation=cv2.INTER_AREA)
SHIFTED = np.roll(CAMERA, (2, 3), (0, 1))
PNG = cv2.imencode(".png", CAMERA)[1].tobytes()
TRANSFORM = json.dumps(
    {
        "model": "translation",
        "matrix": [[1.0, 0.0, 2.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]],
        "fixed_size": [SIDE, SIDE],
        "moving_size": [SIDE, SIDE],
    }
)
INPUTS = {
    "a.png": PNG,
    "b.png": cv2.imencode(".png", SHIFTED)[1].tobytes(),
    "t.json": TRANSFORM.encode(),
    "p.csv": b"x,y\n10,10\n30,12\n20,35\n8,30\n",
    "m.json": b'[{"name": "p1", "fixed": "a.png", "moving": "b.png"}]',
}
TRACEBACK = re.compile(r"Traceback|^\s*File \".*\", line \d+|╭─", re.M)


@dataclass(frozen=True)
class Flag:
    """A numeric flag and the values it refuses beyond NaN, infinities, text and negatives."""

    name: str
    integer: bool
    zero_refused: bool = True
    huge_refused: bool = False


@dataclass(frozen=True)
class Command:
    """A command line that works on :data:`INPUTS`, with its flags, input and output slots."""

    args: tuple[str, ...]
    numbers: tuple[Flag, ...] = ()
    choices: tuple[str, ...] = ()
    #: ``(flag or None for a positional index, typed name)`` of each input file.
    inputs: tuple[tuple[str | int, str], ...] = ()
    #: ``(flag, name, kind)`` of each output it can write; kind json, image or file.
    outputs: tuple[tuple[str, str, str], ...] = field(default=())


AHFD_NUMBERS = (
    Flag("--max-keypoints", True),
    Flag("--sigma", False, zero_refused=False, huge_refused=True),
    Flag("--entropy-threshold", False, zero_refused=False, huge_refused=True),
    Flag("--block-size", True),
    Flag("--fast-threshold", True, huge_refused=True),
    Flag("--hessian-threshold", False, zero_refused=False, huge_refused=True),
    Flag("--octaves", True, huge_refused=True),
    Flag("--threads", True, huge_refused=True),
)
AHFD_CHOICES = ("--corners", "--descriptor", "--contrast")
REGISTER_NUMBERS = (
    Flag("--channel", True, zero_refused=False, huge_refused=True),
    Flag("--match-megapix", False),
    Flag("--ransac-threshold", False, huge_refused=True),
    Flag("--min-inliers", True),
    Flag("--confident-inliers", True),
    Flag("--seed", True, zero_refused=False, huge_refused=True),
    Flag("--threads", True, huge_refused=True),
)
REGISTER_CHOICES = ("--model", "--modality", "--refine", "--local")
COMMANDS = {
    "detect": Command(
        ("detect", "a.png"),
        AHFD_NUMBERS,
        AHFD_CHOICES,
        inputs=((1, "a.png"),),
        outputs=(("-o", "k.json", "json"), ("--draw", "k.png", "image"), ("--descriptors", "k.npy", "file")),
    ),
    "match": Command(
        ("match", "a.png", "b.png"),
        (
            *AHFD_NUMBERS[:2],
            Flag("--ratio", False, huge_refused=True),
            Flag("--max-ratio", False, huge_refused=True),
            Flag("--min-matches", True, zero_refused=False),
            Flag("--reproj-threshold", False),
            Flag("--min-inliers", True, zero_refused=False),
        ),
        (*AHFD_CHOICES, "--estimator"),
        inputs=((1, "a.png"), (2, "b.png")),
        outputs=(("-o", "m.json", "json"), ("--draw", "m.png", "image")),
    ),
    "stitch": Command(
        ("stitch", "a.png", "b.png", "-o", "p.png"),
        (
            Flag("--work-megapix", False),
            Flag("--compose-megapix", False),
            Flag("--range-width", True),
            Flag("--blend-strength", False, zero_refused=False, huge_refused=True),
            Flag("--threads", True, huge_refused=True),
        ),
        ("--mode", "--warper", "--exposure", "--seam-finder", "--blender", "--tiled"),
        inputs=((1, "a.png"), (2, "b.png")),
        outputs=(("-o", "p.png", "image"), ("--report", "r.json", "json"), ("--pto", "p.pto", "file")),
    ),
    "register": Command(
        ("register", "a.png", "b.png"),
        (*REGISTER_NUMBERS, Flag("--level", True, zero_refused=False)),
        (*REGISTER_CHOICES, "--tiled"),
        inputs=((1, "a.png"), (2, "b.png"), ("--fixed-mask", "a.png"), ("--points-fixed", "p.csv")),
        outputs=(
            ("-o", "w.png", "image"),
            ("--transform", "t2.json", "json"),
            ("--report", "r.json", "json"),
            ("--preview", "v.png", "image"),
        ),
    ),
    "register-batch": Command(
        ("register-batch", "m.json", "-o", "out"),
        (*REGISTER_NUMBERS, Flag("--workers", True)),
        REGISTER_CHOICES,
        inputs=((1, "m.json"),),
    ),
    "transform apply": Command(
        ("transform", "apply", "t.json", "a.png", "-o", "w.png"),
        (Flag("--level", True, zero_refused=False),),
        inputs=((2, "t.json"), (3, "a.png"), ("--like", "b.png")),
        outputs=(("-o", "w.png", "image"),),
    ),
    "transform points": Command(
        ("transform", "points", "t.json", "p.csv", "-o", "q.csv"),
        inputs=((2, "t.json"), (3, "p.csv")),
        outputs=(("-o", "q.csv", "file"),),
    ),
    "transform export": Command(
        ("transform", "export", "t.json", "-o", "e.tfm"),
        (Flag("--field-step", True),),
        inputs=((2, "t.json"),),
        outputs=(("-o", "e.tfm", "file"),),
    ),
    "bench": Command(("bench", "--quick", "--methods", "orb", "-o", "bb"), (Flag("--workers", True),)),
}
NUMERIC = [(name, flag) for name, c in COMMANDS.items() for flag in c.numbers]
CHOOSING = [(name, flag) for name, c in COMMANDS.items() for flag in c.choices]
READING = [(name, slot) for name, c in COMMANDS.items() for slot in c.inputs]
WRITING = [(name, slot) for name, c in COMMANDS.items() for slot in c.outputs]


# ---------------------------------------------------------------------------- running


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.blake2b(p.read_bytes(), digest_size=8).hexdigest()
        if p.is_file()
        else "dir"
        for p in folder.rglob("*")
    }


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """The working folder of the examples: names are typed relative to it."""
    monkeypatch.chdir(tmp_path)
    yield tmp_path


_runs = iter(range(10**9))


def fresh(root: Path) -> Path:
    """A new folder under ``root`` holding :data:`INPUTS`, made the working folder."""
    folder = root / f"run{next(_runs)}"
    folder.mkdir()
    for name, data in INPUTS.items():
        (folder / name).write_bytes(data)
    os.chdir(folder)  # the fixture's monkeypatch restores the working folder
    return folder


@dataclass
class Ran:
    code: int
    stdout: str
    stderr: str
    errors: list[str]
    new: list[str]
    changed: list[str]


def run(folder: Path, args: Sequence[str]) -> Ran:
    """``ahfd ARGS`` in ``folder``: what it printed, the files it added and the inputs it changed."""
    before = _digest(folder)
    done = CliRunner().invoke(cli.app, list(args))
    after = _digest(folder)
    assert done.exception is None or isinstance(done.exception, SystemExit), (args, repr(done.exception))
    stdout, stderr = done.stdout, done.stderr
    return Ran(
        done.exit_code,
        stdout,
        stderr,
        [line for line in stderr.splitlines() if line.startswith("ahfd: error:")],
        sorted(k for k in after if k not in before),
        sorted(k for k, v in before.items() if after.get(k) != v),
    )


def names_typed(line: str, typed: str) -> bool:
    """Whether an error line names ``typed`` as typed (not only inside a longer, resolved path)."""
    return re.search(rf"(?:^|[\s'\"(=]){re.escape(typed)}(?=$|[\s:'\",;)])", line) is not None


def assert_refused(ran: Ran, args: Sequence[str], named: str) -> None:
    """Exit 2, one error line naming ``named`` as typed, no traceback, nothing written or changed."""
    shown = f"ahfd {' '.join(args)}\n{ran.stdout}{ran.stderr}"
    assert ran.code == EXIT_USAGE, shown
    assert not TRACEBACK.search(ran.stdout + ran.stderr), shown
    assert len(ran.errors) == 1, shown
    assert names_typed(ran.errors[0].removeprefix("ahfd: error:"), named), shown
    assert not ran.new and not ran.changed, (shown, ran.new, ran.changed)


def assert_documented(ran: Ran, args: Sequence[str], declared: Sequence[str]) -> None:
    """A documented exit code, one error line exactly when it fails, no traceback, only declared files."""
    shown = f"ahfd {' '.join(args)}\n{ran.stdout}{ran.stderr}"
    assert ran.code in (0, 1, 2), shown
    assert not TRACEBACK.search(ran.stdout + ran.stderr), shown
    assert len(ran.errors) == (0 if ran.code == 0 else 1), shown
    allowed = declared if ran.code != 2 else ()
    stray = [n for n in ran.new if not any(n == d or n.startswith(d + "/") for d in allowed)]
    assert not stray and not ran.changed, (shown, stray, ran.changed)


def _declared(command: Command) -> list[str]:
    return [name for _, name, _ in command.outputs] + (["out"] if command.args[0] == "register-batch" else [])


def with_option(args: Sequence[str], flag: str, value: str, joined: bool) -> list[str]:
    return [*args, f"{flag}={value}"] if joined else [*args, flag, value]


# ---------------------------------------------------------------------------- values


def _not_a_number(text: str) -> bool:
    try:
        return not math.isfinite(float(text))
    except ValueError:
        return True


TEXT = st.one_of(
    st.sampled_from(["nan", "NaN", "-nan", "inf", "-inf", "+Infinity", "abc", "", " ", "1,5", "0x10", "--"]),
    st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=6).filter(_not_a_number),
)


@st.composite
def refused_number(draw: st.DrawFn, flag: Flag) -> str:
    """A value ``flag`` refuses."""
    kinds = ["text", "negative"] + ["zero"] * flag.zero_refused + ["huge"] * flag.huge_refused
    kinds += ["fraction"] * flag.integer
    kind = draw(st.sampled_from(kinds))
    if kind == "text":
        return draw(TEXT)
    if kind == "negative":
        number = draw(st.integers(max_value=-1)) if flag.integer else draw(st.floats(max_value=-1e-6))
        return str(number)
    if kind == "zero":
        return draw(st.sampled_from(["0", "0.0", "-0", "0e0"] if not flag.integer else ["0", "0.0", "-0"]))
    if kind == "fraction":
        return draw(st.sampled_from(["0.5", "2.5", "1e3", "3.000001"]))
    return draw(st.sampled_from(["1e308", "1.7e308", "1e300"] if not flag.integer else [str(10**30)]))


ANY_NUMBER = st.one_of(
    st.integers(-5, 5).map(str),
    st.integers(-(10**20), 10**20).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(0, 100).map(lambda x: f"{x:.3g}"),
    TEXT,
)


# ---------------------------------------------------------------------------- properties


@bounded(70)
@given(
    st.sampled_from(NUMERIC).flatmap(lambda nf: st.tuples(st.just(nf), refused_number(nf[1]))), st.booleans()
)
def test_a_number_no_user_means_is_refused_naming_the_flag(
    workdir: Path, case: tuple[tuple[str, Flag], str], joined: bool
) -> None:
    (name, flag), value = case
    args = with_option(COMMANDS[name].args, flag.name, value, joined)
    assert_refused(run(fresh(workdir), args), args, flag.name)


@bounded(35)
@given(
    st.sampled_from(CHOOSING),
    st.one_of(st.sampled_from(["bogus", "", "NONE", "Multiband", " plane"]), st.text(max_size=5)),
    st.booleans(),
)
def test_a_choice_outside_its_table_is_refused_naming_the_flag(
    workdir: Path, case: tuple[str, str], value: str, joined: bool
) -> None:
    name, flag = case
    from cli.app import load

    command = load(name.split()[0])
    params = [p for p in getattr(command, "params", []) if flag in getattr(p, "opts", ())]
    choices = getattr(getattr(params[0], "type", None), "choices", None) if params else None
    if choices is not None and value in choices:  # a valid choice: not this property
        return
    args = with_option(COMMANDS[name].args, flag, value, joined)
    ran = run(fresh(workdir), args)
    if ran.code != EXIT_USAGE:  # the choice was taken: it must be a documented choice
        pytest.fail(f"{args}: a value outside the table was taken\n{ran.stdout}{ran.stderr}")
    assert_refused(ran, args, flag)


@bounded(30)
@given(st.sampled_from([(n, f) for n, f in NUMERIC if n != "bench"]), ANY_NUMBER)
def test_any_value_of_a_flag_gets_a_documented_answer(
    workdir: Path, case: tuple[str, Flag], value: str
) -> None:
    name, flag = case
    command = COMMANDS[name]
    args = with_option(command.args, flag.name, value, joined=True)
    assert_documented(run(fresh(workdir), args), args, _declared(command))


BAD_FILES = {
    "missing": None,
    "empty": b"",
    "folder": "folder",
    "garbage": bytes(range(256)) * 3,
    "truncated": PNG[: len(PNG) // 3],
    "text": b"x,y\nnot an image or a transform\n",
}


@bounded(45)
@given(st.sampled_from(READING), st.sampled_from(list(BAD_FILES)), st.sampled_from(["bad", "bad file é"]))
def test_an_unusable_input_is_refused_naming_the_file(
    workdir: Path, case: tuple[str, tuple[str | int, str]], kind: str, stem: str
) -> None:
    name, (slot, good) = case
    command = COMMANDS[name]
    folder = fresh(workdir)
    typed = f"{stem}{Path(good).suffix}"
    content = BAD_FILES[kind]
    if content == "folder":
        (folder / typed).mkdir()
    elif isinstance(content, bytes):
        (folder / typed).write_bytes(content)
    if isinstance(slot, int):
        args = list(command.args)
        args[slot] = typed
    else:
        args = [*command.args, slot, typed]
        if slot == "--points-fixed":
            args += ["--points-moving", "p.csv"]
    # (a folder given to stitch is a folder of images: this one has none)
    assert_refused(run(folder, args), args, typed)


def _output_targets(command: Command, flag: str, kind: str) -> list[tuple[str, str]]:
    """``(how, typed path)`` of outputs that cannot be written as given."""
    inputs = [name for _, name in command.inputs]
    targets = [("an input", name) for name in inputs if not name.endswith(".json") or kind == "json"]
    targets += [("existing", "old" + (".json" if kind == "json" else ".png" if kind == "image" else ".csv"))]
    targets += [("a folder", "folder"), ("under a file", "a.png/x" + ("/y" if kind != "image" else ".png"))]
    if kind != "json":
        targets.append(("standard output", "-"))
    return targets


@st.composite
def unusable_output(draw: st.DrawFn) -> tuple[str, str, str, str]:
    name, (flag, _, kind) = draw(st.sampled_from(WRITING))
    how, typed = draw(st.sampled_from(_output_targets(COMMANDS[name], flag, kind)))
    return name, flag, how, typed


@bounded(40)
@given(unusable_output())
def test_an_output_that_cannot_be_written_is_refused_before_any_work(
    workdir: Path, case: tuple[str, str, str, str]
) -> None:
    name, flag, how, typed = case
    folder = fresh(workdir)
    command = COMMANDS[name]
    if how == "existing":
        (folder / typed).write_bytes(b"keep me")
    elif how == "a folder":
        (folder / typed).mkdir()
    args = [a for a in command.args]
    if flag in args:  # replace the command's own output by the unusable one
        args[args.index(flag) + 1] = typed
    else:
        args += [flag, typed]
    if how == "an input":
        args.append("--force")  # not even --force writes over an input
    ran = run(folder, args)
    assert_refused(ran, args, typed)


@bounded(8)
@given(st.sampled_from(["dir", "bench"]))
def test_a_folder_output_that_is_a_file_is_refused(workdir: Path, which: str) -> None:
    folder = fresh(workdir)
    args = (
        ["register-batch", "m.json", "-o", "a.png"] if which == "dir" else ["bench", "--quick", "-o", "a.png"]
    )
    assert_refused(run(folder, args), args, "a.png")


ODD = st.sampled_from(
    ["with space", "ünïcödé", "日本", "-dash", "--flag-like", "a=b", "semi;colon", "quo'te"]
)


@bounded(16)
@given(ODD, st.sampled_from(["detect", "match", "register", "transform apply", "transform points"]))
def test_odd_names_work_for_inputs_outputs_and_missing_folders(workdir: Path, stem: str, name: str) -> None:
    folder = fresh(workdir)
    command = COMMANDS[name]
    prefix = "./" if stem.startswith("-") else ""  # any parser reads a leading '-' as an option
    args = list(command.args)
    slot, good = [(k, n) for k, n in command.inputs if isinstance(k, int) and not n.endswith(".json")][-1]
    odd = f"{prefix}{stem}{Path(good).suffix}"
    (folder / odd).write_bytes((folder / good).read_bytes())
    args[slot] = odd
    out_flag, out_name, _ = command.outputs[0]
    out = f"{prefix}new folder {stem}/{stem} out{Path(out_name).suffix}"
    if out_flag in args:
        args[args.index(out_flag) + 1] = out
    else:
        args += [out_flag, out]
    ran = run(folder, args)
    assert ran.code in (0, 1), f"{args}\n{ran.stdout}{ran.stderr}"
    assert (folder / out).is_file() and not ran.changed
    assert {n.split("/")[0] for n in ran.new} == {f"new folder {stem}"}


def test_the_bounds_of_threads_are_the_documented_ones(workdir: Path) -> None:
    folder = fresh(workdir)
    args = ["detect", "a.png", "--threads", str(MAX_THREADS + 1)]
    ran = run(folder, args)
    assert_refused(ran, args, "--threads")
    assert str(MAX_THREADS) in ran.errors[0]
