"""The rerun logging process, started before the command's imports when ``--rerun`` asks for logging.

:func:`start` runs first in :func:`cli.main`, so that the logging process's own import of
rerun (0.6 s) runs on the other core beside the command's imports instead of after them;
the command's observer adopts it (:func:`take`, :func:`infra.rerun_observer.adopt_process`).
This module imports nothing of the project: finding the worker script must not cost the
imports it is meant to overlap.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from collections.abc import Sequence

__all__ = ["PRESTARTED", "launch_rerun", "start", "take"]

#: Set once a command has started its logging process, for the processes it starts in turn.
PRESTARTED = "AHFD_RERUN_PRESTARTED"

_process: subprocess.Popen[bytes] | None = None


def launch_rerun(argv: Sequence[str]) -> subprocess.Popen[bytes] | None:
    """The rerun logging process (``infra/rerun_worker.py``), started now if ``argv`` asks for logging.

    Parameters
    ----------
    argv : sequence of str
        The command's arguments (without the program name).

    Returns
    -------
    subprocess.Popen or None
        The process, started as :func:`infra.rerun_worker.launch` starts it; None when
        ``--rerun`` is absent or ``off``, when a parent command started one already (a Dask
        worker re-running the command starts none), or when the script is not found.
    """
    values = [
        arg.partition("=")[2] if arg.startswith("--rerun=") else (argv[i + 1] if i + 1 < len(argv) else "")
        for i, arg in enumerate(argv)
        if arg == "--rerun" or arg.startswith("--rerun=")
    ]
    if not values or values[-1].strip().lower() in ("", "off", "none") or os.environ.get(PRESTARTED):
        return None
    os.environ[PRESTARTED] = "1"
    spec = importlib.util.find_spec("infra")
    folders = list(spec.submodule_search_locations or []) if spec is not None else []
    script = os.path.join(folders[0], "rerun_worker.py") if folders else ""
    if not os.path.isfile(script):
        return None
    return subprocess.Popen([sys.executable, script], stdin=subprocess.PIPE, stdout=subprocess.PIPE)


def start(argv: Sequence[str]) -> None:
    """Start the logging process for this run if ``argv`` asks for one (see :func:`launch_rerun`)."""
    global _process
    _process = launch_rerun(argv)


def take() -> subprocess.Popen[bytes] | None:
    """The process :func:`start` started, once (None when there is none or it was taken)."""
    global _process
    process, _process = _process, None
    return process
