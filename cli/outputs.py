"""The commands' outputs: checked before any work, written atomically, ``-`` for standard output.

Every JSON document a command writes starts with ``ahfd_version`` and ``schema_version``
(:func:`stamp`). The ``--rerun`` observer is opened here too (:func:`observing`): a
recording is an output like the others.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2

from cli import prestart
from cli.console import take_stdout, warn
from infra.output import NAME_MAX, OutputError, json_text, stamp, write_json
from infra.rerun_observer import RerunSink, adopt_process, open_observer

__all__ = [
    "FILE",
    "IMAGE",
    "JSON",
    "NPY",
    "RRD",
    "STDOUT",
    "check_outputs",
    "observing",
    "shown",
    "stamp",
    "to_stdout",
    "write_document",
]

#: Output kinds: JSON (any name, or ``-``), NumPy ``.npy``, images (any suffix OpenCV can encode),
#: rerun recordings (``.rrd``, enforced by :func:`infra.rerun_observer.parse_rerun_spec`) and other
#: files whose writer checks the suffix itself (Hugin projects, point files, exported transforms).
JSON, NPY, IMAGE, RRD, FILE = "json", "npy", "image", "rrd", "file"
#: The output path that means standard output (JSON documents only).
STDOUT = "-"


def to_stdout(path: Path | str | None) -> bool:
    """Whether ``path`` is ``-``, standard output."""
    return path is not None and str(path) == STDOUT


def _same_file(a: Path, b: Path) -> bool:
    """Whether two paths name the same file (also through links)."""
    return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))


#: Suffixes of other tools' formats that a JSON output must not be given (another tool would
#: then fail on it, or read it as what it is not): ITK and OpenCV transforms, tables, Hugin projects.
OTHER_FORMATS = frozenset({".tfm", ".txt", ".yml", ".yaml", ".xml", ".mat", ".h5", ".hdf5", ".csv", ".pto"})


def check_outputs(
    outputs: Sequence[tuple[Path | str | None, str]], inputs: Sequence[Path], force: bool
) -> None:
    """Refuse unusable output paths before any work is done.

    Parameters
    ----------
    outputs : sequence of (path or None, kind)
        Requested outputs (None = not requested); kind is :data:`JSON`, :data:`NPY`,
        :data:`IMAGE` or :data:`RRD`. A JSON output may be ``-`` (standard output; the
        summary then goes to stderr).
    inputs : sequence of Path
        Files the command reads; never overwritten, even with ``force``.
    force : bool
        Whether existing files may be replaced.

    Raises
    ------
    OutputError
        Naming the path: ``-`` for a non-JSON output or for two outputs, an input, a
        folder, a path under a file, an existing file without ``force``, a path given
        twice, or a suffix the kind cannot be written as.
    """
    given = [(Path(path), kind) for path, kind in outputs if path is not None]
    piped = [kind for path, kind in given if to_stdout(path)]
    if any(kind != JSON for kind in piped):
        raise OutputError("-: only JSON outputs can go to standard output; give a file name")
    if len(piped) > 1:
        raise OutputError("-: given for two outputs; send one JSON document to standard output")
    if piped:
        take_stdout()
    files = [(path, kind) for path, kind in given if not to_stdout(path)]
    for n, (path, kind) in enumerate(files):
        _check_one(path, kind, [other for other, _ in files[:n]], inputs, force)


def _check_one(path: Path, kind: str, earlier: Sequence[Path], inputs: Sequence[Path], force: bool) -> None:
    long = next((part for part in path.parts if len(part.encode()) > NAME_MAX), None)
    if long is not None:
        raise OutputError(
            f"{path}: a name of {len(long.encode())} bytes; file systems take at most {NAME_MAX}: shorten it"
        )
    if any(_same_file(path, other) for other in earlier):
        raise OutputError(f"{path}: given for two outputs; give each output its own file")
    if any(_same_file(path, i) for i in inputs):
        raise OutputError(f"{path}: is an input of this command; write the output elsewhere")
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; give a file name")
    under = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if under is not None:  # found before the work, not when the file is written after it
        raise OutputError(f"{path}: {under} is a file, not a folder; write the output elsewhere")
    if path.exists() and not force:
        raise OutputError(f"{path}: already exists; pass --force to overwrite it or choose another path")
    if path.exists() and not path.is_file():  # written by replacing it: a device would be replaced
        raise OutputError(f"{path}: is not a regular file (a device or a pipe); give a file name")
    if kind == IMAGE and not cv2.haveImageWriter(str(path)):
        raise OutputError(f"{path}: OpenCV cannot write {path.suffix or 'files without a suffix'}; use .png")
    if kind == JSON and path.suffix and cv2.haveImageWriter(str(path)):
        raise OutputError(f"{path}: this output is a JSON document, not an image; give a .json name")
    if kind == JSON and path.suffix.lower() in OTHER_FORMATS:
        raise OutputError(
            f"{path}: this output is a JSON document, not a {path.suffix} file; give a .json name "
            "(ahfd transform export writes a transform for ITK or OpenCV)"
        )
    if kind == NPY and path.suffix != ".npy":
        raise OutputError(f"{path}: descriptors are saved as NumPy arrays; use a .npy file name")


def write_document(path: Path | str, payload: Mapping[str, Any]) -> None:
    """Write a JSON document atomically, or to standard output when ``path`` is ``-``.

    Standard output gets the same text :func:`infra.output.write_json` writes to a file.
    """
    if not to_stdout(path):
        write_json(Path(path), payload)
        return
    sys.stdout.write(json_text(payload))
    sys.stdout.flush()


def written(paths: Sequence[Path | str | None]) -> list[str]:
    """``wrote PATH`` lines of the outputs written to files (not ``-``)."""
    return [f"wrote {p}" for p in paths if p and not to_stdout(p)]


def shown(path: Path) -> Path:
    """``path`` relative to the working folder when it lies inside it, for messages."""
    try:
        return path.relative_to(Path.cwd())
    except ValueError:
        return path


def observing(
    rerun: RerunSink | None,
    images: Sequence[str],
    pairs: Sequence[str] = (),
    blueprint: Callable[[], Any] | None = None,
) -> Any:
    """The ``--rerun`` observer (a context manager), laid out for ``detect/<image>``, ``match/<pair>``
    (or by ``blueprint``, a callable returning a rerun blueprint, called only when logging is on).

    Logs through the process :func:`cli.main` started before the imports, when there is one.
    """
    adopt_process(prestart.take())
    return open_observer(rerun, images=images, pairs=pairs, blueprint=blueprint, warn=warn)
