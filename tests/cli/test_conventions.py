"""The conventions every command shares, checked through the command line itself.

One error style (``ahfd: error: ...`` naming flags as typed, for click's and typer's own
errors too), the same exit codes, ``-`` for standard output, ``--force``, ``-q``, ``-v``,
``--threads``, progress only on a terminal, versions in every document, and a start that
imports only what the command needs.
"""

from __future__ import annotations

import inspect
import io
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

import ahfd
import cli
from cli import console
from cli.app import COMMANDS, load
from cli.commands.demo import SAMPLES

ROOT = Path(__file__).resolve().parents[2]
IMAGE1, IMAGE2 = SAMPLES / "pair" / "image1.png", SAMPLES / "pair" / "image2.png"
PANORAMA = SAMPLES / "panorama"
runner = CliRunner()


def invoke(*args: Any) -> Any:
    return runner.invoke(cli.app, [str(a) for a in args])


def one_error_line(result: Any) -> str:
    """The single stderr line of a failed command, checked for the shared style."""
    assert result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.startswith("ahfd: error: "), result.stderr
    for noise in ("╭", "│", "Value error", "Traceback", "Usage:"):
        assert noise not in result.output, result.output
    return result.stderr


# ---------------------------------------------------------------------------- usage errors


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (("detect", IMAGE1, "--corners", "sift"), "invalid value for --corners: 'sift' is not one of"),
        (("detect", IMAGE1, "--max-keypoints", "many"), "invalid value for --max-keypoints"),
        (("detect", IMAGE1, "--bogus"), "no such option: --bogus"),
        (("detect",), "missing argument"),
        (("register-batch", "m.csv", "-o", "out", "--workers", "0"), "invalid value for --workers"),
        (("bench", "--threads", "0"), "invalid value for --threads"),
        (("stitch", PANORAMA, "-o", "p.png", "--mode", "sphere"), "invalid value for --mode"),
        (("detct", IMAGE1), "no such command 'detct'; did you mean detect?"),
    ],
)
def test_usage_errors_are_one_line_naming_the_flag_as_typed(args: tuple, says: str) -> None:
    result = invoke(*args)
    assert result.exit_code == console.EXIT_USAGE
    line = one_error_line(result)
    assert says in line and "--help" in line


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (("detect", IMAGE1, "-o", "{tmp}/d.png"), "d.png: this output is a JSON document, not an image"),
        (("match", IMAGE1, IMAGE1, "-o", "{tmp}/m.jpg"), "m.jpg: this output is a JSON document"),
        (
            ("register", IMAGE1, IMAGE1, "--transform", "{tmp}/t.tfm"),
            "t.tfm: this output is a JSON document, not a .tfm file; give a .json name (ahfd transform",
        ),
        (("register", IMAGE1, IMAGE1, "--report", "{tmp}/r.YML"), "r.YML: this output is a JSON document"),
        (("detect", IMAGE1, "--sigma", "nan"), "--sigma nan is invalid: give a finite number"),
        (("detect", IMAGE1, "--hessian-threshold", "inf"), "--hessian-threshold inf is invalid: give a"),
        (("stitch", IMAGE1, IMAGE1, "-o", "{tmp}/p.png"), "image1.png: given twice; give each image once"),
    ],
)
def test_bad_values_say_what_is_wrong_and_touch_nothing(tmp_path: Path, args: tuple, says: str) -> None:
    result = invoke(*(str(a).replace("{tmp}", str(tmp_path)) for a in args))
    assert result.exit_code == console.EXIT_USAGE
    assert says in one_error_line(result)
    assert list(tmp_path.iterdir()) == []


def test_an_image_too_small_is_named_by_its_file(tmp_path: Path) -> None:
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((8, 8), np.uint8))
    for args in (("match", tiny, IMAGE1), ("detect", tiny)):
        result = invoke(*map(str, args))
        assert result.exit_code == console.EXIT_USAGE
        assert f"{tiny}: 8x8 px is smaller" in one_error_line(result)


def test_a_short_flag_is_named_as_typed() -> None:
    result = invoke("detect", IMAGE1, "-o")
    assert result.exit_code == console.EXIT_USAGE
    assert one_error_line(result) == "ahfd: error: option -o requires an argument\n"


@pytest.mark.parametrize(
    ("args", "flag", "field"),
    [
        (
            ("stitch", PANORAMA, "-o", "{tmp}/p.png", "--work-megapix", "0"),
            "--work-megapix 0.0",
            "work_megapix",
        ),
        (("detect", IMAGE1, "--sigma", "-1"), "--sigma -1.0", "sigma="),
        (("match", IMAGE1, IMAGE2, "--reproj-threshold", "0"), "--reproj-threshold 0.0", "reproj_threshold"),
        (("register", IMAGE1, IMAGE2, "--match-megapix", "-1"), "--match-megapix", "match_megapix"),
        (("detect", IMAGE1, "--rerun", "bogus"), "--rerun 'bogus' is invalid", "rerun="),
    ],
)
def test_config_errors_name_flags_not_fields(tmp_path: Path, args: tuple, flag: str, field: str) -> None:
    result = invoke(*(str(a).format(tmp=tmp_path) for a in args))
    assert result.exit_code == console.EXIT_USAGE
    line = one_error_line(result)
    assert flag in line and field not in line
    assert list(tmp_path.iterdir()) == []


def test_name_flags_turns_fields_into_flags_and_leaves_words() -> None:
    flags = {"work_megapix": "--work-megapix", "mode": "--mode", "workers": "--workers"}
    assert console.name_flags("work_megapix=0.0 is invalid", flags) == "--work-megapix 0.0 is invalid"
    assert console.name_flags("BenchConfig.workers=0 is invalid", flags) == "--workers 0 is invalid"
    assert console.name_flags("BenchConfig.workers must be >= 1", flags) == "--workers must be >= 1"
    assert console.name_flags("use work_megapix > 0", flags) == "use --work-megapix > 0"
    assert console.name_flags("the mode's warper", flags) == "the mode's warper"
    assert console.name_flags("mode='x' is invalid", flags) == "--mode 'x' is invalid"


# ---------------------------------------------------------------------------- exit codes


def test_exit_codes_are_documented_in_the_help_of_the_app_and_of_every_command() -> None:
    text = " ".join(invoke("--help").output.split())
    for code in console.EXIT_CODES:
        assert f"{code} " in text
    assert "Exit codes: 0 success; 1 finished with a warning status" in text
    docs = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    for command in COMMANDS:
        assert "Exit codes:" in " ".join(invoke(command, "--help").output.split()), command
        assert f"`ahfd {command}" in docs, command
    assert all(f"`{code}`" in docs for code in console.EXIT_CODES)


def test_ctrl_c_exits_130(monkeypatch: pytest.MonkeyPatch) -> None:
    def interrupted(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(ahfd, "extract", interrupted)
    result = invoke("detect", IMAGE1)
    assert result.exit_code == console.EXIT_INTERRUPTED == 130
    assert one_error_line(result) == "ahfd: error: interrupted\n"


def test_ctrl_c_inside_a_compiled_call_exits_130(monkeypatch: pytest.MonkeyPatch) -> None:
    def interrupted(*args: Any, **kwargs: Any) -> None:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:  # what a C function returning with the interrupt set raises
            raise SystemError("<built-in function integral> returned a result with an exception set") from exc

    monkeypatch.setattr(ahfd, "extract", interrupted)
    result = invoke("detect", IMAGE1)
    assert result.exit_code == 130 and one_error_line(result) == "ahfd: error: interrupted\n"


@pytest.mark.parametrize(
    ("signal", "code", "said"),
    [(KeyboardInterrupt, 130, "interrupted"), (console.Terminated, 143, "terminated")],
)
def test_an_interruption_before_the_command_runs_is_one_line(
    monkeypatch: pytest.MonkeyPatch, signal: type, code: int, said: str
) -> None:
    # While the command's module is imported or its flags converted: typer ended it with exit
    # 130 and no word, SIGTERM's too
    def loading(name: str) -> None:
        raise signal

    monkeypatch.setattr(sys.modules["cli.app"], "load", loading)
    result = invoke("detect", IMAGE1)
    assert result.exit_code == code and one_error_line(result) == f"ahfd: error: {said}\n"


def test_a_file_named_like_an_option_is_named_as_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "-scan.png").write_bytes(IMAGE1.read_bytes())
    result = invoke("detect", "-scan.png")  # was "no such option: -s"
    assert result.exit_code == 2
    assert one_error_line(result).startswith(
        "ahfd: error: -scan.png: a name starting with '-' reads as an option"
    )
    assert invoke("detect", "./-scan.png").exit_code == 0


def test_a_warning_status_exits_1_and_still_writes(tmp_path: Path) -> None:
    report = tmp_path / "r.json"
    result = invoke("match", PANORAMA / "panorama_1.png", PANORAMA / "panorama_3.png", "-o", report)
    assert result.exit_code == console.EXIT_WARNING and report.is_file()
    assert one_error_line(result).startswith("ahfd: error: no verified homography")


def test_the_docs_say_what_line_a_warning_status_ends_with() -> None:
    """Exit 1 ends with one ``ahfd: error:`` line (``console.fail``), as docs/cli.md says."""
    docs = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    row = next(line for line in docs.splitlines() if line.strip().startswith("| `1` |"))
    assert "ends with one `ahfd: error:` line that names the status" in row
    assert "Every exit other than 0 ends with exactly one such line, exit 1 included" in " ".join(
        docs.split()
    )


# ---------------------------------------------------------------------------- - is standard output


def test_dash_writes_the_json_to_stdout_and_the_summary_to_stderr(tmp_path: Path) -> None:
    result = invoke("detect", IMAGE1, "-o", "-", "--max-keypoints", 300)
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["count"] == 300 == len(doc["keypoints"]["xy"])
    assert "keypoints" in result.stderr and "wrote" not in result.stderr
    assert not Path("-").exists()


def test_dash_for_the_match_and_stitch_documents(tmp_path: Path) -> None:
    result = invoke("match", IMAGE1, IMAGE2, "-o", "-", "--draw", tmp_path / "m.png")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["verified"] is True and f"wrote {tmp_path / 'm.png'}" in result.stderr
    result = invoke("stitch", PANORAMA, "-o", tmp_path / "p.png", "--report", "-")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["status"] == "ok" and "ok: 3 images" in result.stderr


def test_dash_for_one_output_only_and_json_only(tmp_path: Path) -> None:
    fixed = tmp_path / "f.png"
    cv2.imwrite(str(fixed), cv2.imread(str(IMAGE1)))
    result = invoke("register", fixed, IMAGE2, "--transform", "-", "--report", "-")
    assert result.exit_code == 2 and "given for two outputs" in one_error_line(result)
    result = invoke("stitch", PANORAMA, "-o", "-")
    assert result.exit_code == 2 and "only JSON outputs" in one_error_line(result)


# ---------------------------------------------------------------------------- versions


def test_every_document_records_the_versions(tmp_path: Path, camera_and_moved: tuple[Path, Path]) -> None:
    fixed, moving = camera_and_moved
    written = {
        "detect": (("detect", IMAGE1, "-o", tmp_path / "d.json"), ["d.json"]),
        "match": (("match", IMAGE1, IMAGE2, "-o", tmp_path / "m.json"), ["m.json"]),
        "stitch": (
            ("stitch", PANORAMA, "-o", tmp_path / "p.png", "--report", tmp_path / "s.json"),
            ["s.json"],
        ),
        "register": (
            ("register", fixed, moving, "--transform", tmp_path / "t.json", "--report", tmp_path / "r.json"),
            ["t.json", "r.json"],
        ),
    }
    for command, (args, names) in written.items():
        result = invoke(*args)
        assert result.exit_code == 0, (command, result.output)
        for name in names:
            doc = json.loads((tmp_path / name).read_text())
            assert doc["ahfd_version"] == ahfd.__version__ and doc["schema_version"] == 1, name
    assert json.loads((tmp_path / "t.json").read_text())["direction"] == "moving_to_fixed"


@pytest.fixture
def camera_and_moved(tmp_path: Path) -> tuple[Path, Path]:
    from skimage import data

    fixed = data.camera()
    known = np.array([[0.97, -0.1, 20.0], [0.09, 0.99, -10.0], [0.0, 0.0, 1.0]])
    moving = cv2.warpPerspective(
        fixed, known, fixed.shape[::-1], flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    )
    paths = tmp_path / "fixed.png", tmp_path / "moving.png"
    cv2.imwrite(str(paths[0]), fixed)
    cv2.imwrite(str(paths[1]), moving)
    return paths


# ---------------------------------------------------------------------------- -q, -v, --threads


def test_quiet_prints_nothing_and_verbose_prints_the_settings_on_stderr(tmp_path: Path) -> None:
    quiet = invoke("detect", IMAGE1, "-o", tmp_path / "k.json", "-q")
    assert quiet.exit_code == 0 and quiet.output == "" and (tmp_path / "k.json").is_file()
    loud = invoke("detect", IMAGE1, "--verbose", "--upright", "--max-keypoints", 500)
    assert loud.exit_code == 0
    assert "AHFD detector: --max-keypoints 500 " in loud.stderr and " --upright " in loud.stderr
    assert "--sigma auto" in loud.stderr and "keypoints" in loud.stdout and "AHFD detector" not in loud.stdout
    stitched = invoke("stitch", PANORAMA, "-o", tmp_path / "p.png", "-v")
    assert stitched.exit_code == 0 and "stage times: " in stitched.stderr


def test_threads_sets_opencv_and_the_pool_for_the_command(monkeypatch: pytest.MonkeyPatch) -> None:
    from ahfd import parallel

    seen: list[tuple[int, int]] = []
    real = ahfd.extract

    def extract(*args: Any, **kwargs: Any) -> Any:
        seen.append((cv2.getNumThreads(), parallel.threads()))
        return real(*args, **kwargs)

    before = cv2.getNumThreads()
    monkeypatch.setattr(ahfd, "extract", extract)
    assert invoke("detect", IMAGE1, "--threads", 1).exit_code == 0
    assert seen == [(1, 1)] and cv2.getNumThreads() == before


# ---------------------------------------------------------------------------- --force


def test_force_replaces_and_without_it_nothing_is_touched(tmp_path: Path) -> None:
    for args in (
        ("detect", IMAGE1, "-o"),
        ("stitch", PANORAMA, "--report", tmp_path / "r.json", "-o"),
    ):
        out = tmp_path / ("x.json" if args[0] == "detect" else "x.png")
        out.write_bytes(b"keep")
        result = invoke(*args, out)
        assert result.exit_code == 2 and "--force" in one_error_line(result) and out.read_bytes() == b"keep"
        assert invoke(*args, out, "-f").exit_code == 0 and out.read_bytes() != b"keep"
        (tmp_path / "r.json").unlink(missing_ok=True)


# ---------------------------------------------------------------------------- progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_goes_to_stderr_on_a_terminal_and_nowhere_else(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    with console.counter("pairs") as update:
        update(1, 2)
    assert capsys.readouterr() == ("", "")  # not a terminal: nothing at all
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    with console.counter("pairs") as update, console.session():
        update(1, 2)
    assert "pairs" in terminal.getvalue() and capsys.readouterr().out == ""
    with console.session(quiet=True), console.steps(2) as step:
        step("quiet")
    assert "quiet" not in terminal.getvalue()


def test_steps_show_a_count_within_a_step(monkeypatch: pytest.MonkeyPatch) -> None:
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    with console.session(), console.steps(3) as step:
        step("features")
        step("blend")
        step.count(7, 40)
        assert step._progress.tasks[0].description == "blend: 7/40"
        assert step._progress.tasks[0].completed == 1


def test_a_command_in_a_pipe_writes_no_bar(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "ahfd", "stitch", str(PANORAMA), "-o", str(tmp_path / "p.png")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == "" and done.stdout.startswith("ok: 3 images")


# ---------------------------------------------------------------------------- start-up


def _modules_after(*args: str) -> set[str]:
    """The modules loaded by ``ahfd ARGS``, as the exit handlers see them (:func:`cli.main` runs them)."""
    code = (
        "import atexit, sys, cli\n"
        "atexit.register(lambda: sys.stderr.write(' '.join(sorted(sys.modules))))\n"
        f"sys.argv = ['ahfd', *{list(args)!r}]\n"
        "cli.main()\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    return set(done.stderr.split())


def test_the_help_imports_no_domain_code_and_no_heavy_dependency() -> None:
    loaded = _modules_after("--help")
    tops = {m.split(".")[0] for m in loaded}
    heavy = {"numpy", "cv2", "scipy", "numba", "dask", "distributed", "rerun", "matplotlib", "skimage"}
    project = {"ahfd", "infra", "pair", "stitch", "register", "bench"}
    assert not tops & (heavy | project), sorted(tops & (heavy | project))
    assert "rich.progress" not in loaded and not any(m.startswith("cli.commands.") for m in loaded)


def test_a_command_imports_its_own_module_only() -> None:
    loaded = _modules_after("stitch", "--help")
    assert "cli.commands.stitch" in loaded and "stitch" in loaded
    assert not {"cli.commands.register", "cli.commands.bench", "register", "bench.run"} & loaded


def test_the_table_of_commands_matches_the_commands() -> None:
    for name, entry in COMMANDS.items():
        target = getattr(__import__(entry.module, fromlist=["_"]), entry.function)
        command = load(name)
        assert command.name == name
        if isinstance(target, dict):  # a command with subcommands: each is a command of its own
            assert command.help == entry.help and set(command.commands) == set(target), name
            for sub, function in target.items():
                first = inspect.getdoc(function).splitlines()[0]
                assert command.commands[sub].help.splitlines()[0] == first, (name, sub)
                assert "Exit codes:" in " ".join(invoke(name, sub, "--help").output.split()), (name, sub)
        else:
            assert inspect.getdoc(target).splitlines()[0] == entry.help, name


def test_a_subcommand_usage_error_is_one_line_naming_the_group() -> None:
    done = invoke("transform", "aply")
    assert done.exit_code == 2 and done.output.count("\n") == 1, done.output
    assert "ahfd: error:" in done.output and "apply" in done.output
    done = invoke("transform")
    assert done.exit_code == 2 and "apply" in done.output and "points" in done.output


def test_python_dash_m_ahfd_runs_the_cli() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "ahfd", "--version"], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert done.returncode == 0 and done.stdout.strip() == f"ahfd {ahfd.__version__}"
