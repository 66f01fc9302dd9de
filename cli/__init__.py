"""``ahfd``: the command line of the AHFD image-stitching and registration project.

Commands (``ahfd COMMAND --help`` for each)::

    ahfd demo                                   # the main job on the embedded samples
    ahfd detect IMAGE -o keypoints.json --draw keypoints.png
    ahfd match IMAGE1 IMAGE2 -o match.json --draw matches.png
    ahfd stitch IMAGES_OR_FOLDER... -o panorama.png [--mode scans] --report report.json
    ahfd register FIXED MOVING -o warped.png --transform t.json --report r.json
    ahfd register-batch MANIFEST --out DIR
    ahfd bench --out out/bench

The package: :mod:`cli.app` (the typer app and the table of commands, loaded on
dispatch), :mod:`cli.options` (flags generated from the config dataclasses, and the
``command`` decorator), :mod:`cli.console` (errors, warnings, summaries, progress, exit
codes), :mod:`cli.outputs` (checked, atomic outputs and ``-`` for standard output),
:mod:`cli.prestart` (the rerun logging process, started first) and one module per
command in :mod:`cli.commands`. What the commands do lives in the library (``pair``,
``stitch``, ``register``, ``bench``); the command bodies only read flags and write files.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import sys
from types import FrameType
from typing import NoReturn

from cli.app import app
from cli.console import Terminated
from cli.prestart import start

__all__ = ["app", "main"]


def main() -> NoReturn:
    """Entry point of the ``ahfd`` console script (and of ``python -m ahfd``)."""
    start(sys.argv[1:])  # the rerun logging process first, beside the command's imports
    signal.signal(signal.SIGTERM, _terminate)
    try:
        app(prog_name="ahfd")
    except SystemExit as done:
        _exit(done.code)
    _exit(0)


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise Terminated


def _exit(code: object) -> NoReturn:
    """End the process with ``code`` once the exit handlers have run, without the interpreter's teardown.

    The teardown unloads what the command loaded, and numba's compiled code alone takes
    about 0.45 s to unload (an ``ahfd stitch`` of three small images took 2.2 s, 1.75 s with
    this). Exit handlers still run (files, logging, the rerun process, Dask), and both
    streams are flushed; every output was already written and closed atomically.
    """
    if code is not None and not isinstance(code, int):
        sys.stderr.write(f"{code}\n")
        code = 1
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed pipe: nothing more can be said
            stream.flush()
    os._exit(code or 0)
