"""Atomic outputs: nothing partial, nothing left behind, not even by an interruption or a kill."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from infra import output
from infra.output import OutputError, remove_stale_temporaries, temporary_prefix, write_atomic

ROOT = Path(__file__).resolve().parents[2]


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.mark.parametrize("interruption", [KeyboardInterrupt, OSError])
def test_an_interrupted_write_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, interruption
) -> None:
    target = tmp_path / "out.png"
    target.write_bytes(b"old")

    def broken(fd: int) -> None:
        raise interruption

    monkeypatch.setattr(output.os, "fsync", broken)
    with pytest.raises(OutputError if interruption is OSError else KeyboardInterrupt):
        write_atomic(target, b"new" * 1000)
    assert _leftovers(tmp_path) == [] and target.read_bytes() == b"old"


def test_a_killed_writers_temporary_is_removed_by_the_next_write(tmp_path: Path) -> None:
    target = tmp_path / "out.png"
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    stale = tmp_path / f".out.png.{int(dead.stdout)}.abcd1234.tmp"
    stale.write_bytes(b"x" * 100)
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        running = tmp_path / f".out.png.{alive.pid}.efgh5678.tmp"
        running.write_bytes(b"y")
        other = tmp_path / f".other.png.{int(dead.stdout)}.ijkl.tmp"  # another output's: not ours
        other.write_bytes(b"z")
        write_atomic(target, b"new")
        assert target.read_bytes() == b"new"
        assert _leftovers(tmp_path) == sorted([running.name, other.name])
    finally:
        alive.kill()
        alive.wait()
    assert remove_stale_temporaries(target) == [running]


def test_the_temporary_names_the_process(tmp_path: Path) -> None:
    assert temporary_prefix(tmp_path / "a.json") == f".a.json.{os.getpid()}."


def test_sigterm_ends_a_command_with_143_one_line_and_no_temporary(tmp_path: Path) -> None:
    out = tmp_path / "k.json"
    code = (
        "import os, signal, sys, time\n"
        "import cli, infra.output as o\n"
        "real = o.os.fsync\n"
        "def slow(fd):\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    time.sleep(10)\n"
        "o.os.fsync = slow\n"
        f"sys.argv = ['ahfd', 'detect', {str(ROOT / 'samples/pair/image1.png')!r}, '-o', {str(out)!r}]\n"
        "cli.main()\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 143, done.stderr
    assert done.stderr.strip() == "ahfd: error: terminated"
    assert _leftovers(tmp_path) == [] and not out.exists()
    assert signal.getsignal(signal.SIGTERM) is not None


def test_a_name_near_the_file_systems_limit_is_written(tmp_path: Path) -> None:
    # The temporary ".NAME.PID.XXXXXXXX.tmp" passed 255 bytes: "cannot be written (File name too long)"
    path = tmp_path / ("x" * 250 + ".json")
    write_atomic(path, b"{}")
    assert path.read_bytes() == b"{}" and [p.name for p in tmp_path.iterdir()] == [path.name]
