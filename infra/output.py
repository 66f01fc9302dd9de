"""Outputs written atomically: a temporary file beside the target, then a rename.

Readers never see a partial file and a failed write leaves nothing behind. Used by
the command line and by batch jobs that write from worker processes.
"""

from __future__ import annotations

import contextlib
import glob
import io
import json
import math
import os
import re
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import ahfd

from .errors import OutputError

__all__ = [
    "FLOAT_SUFFIXES",
    "SCHEMA_VERSION",
    "SIXTEEN_BIT_SUFFIXES",
    "OutputError",
    "json_text",
    "jsonable",
    "remove_stale_temporaries",
    "stamp",
    "temporary_prefix",
    "versions",
    "write_atomic",
    "write_image",
    "write_json",
    "write_npy",
]

#: Image suffixes OpenCV writes with 16 bits per channel, and those it writes as float.
SIXTEEN_BIT_SUFFIXES = (".png", ".tif", ".tiff", ".pgm", ".ppm", ".pnm", ".jp2")
FLOAT_SUFFIXES = (".tif", ".tiff")
#: Version of the layout of the project's JSON documents (reports, transforms, features), raised
#: when a field changes meaning or goes away; every document records it beside ``ahfd_version``.
SCHEMA_VERSION = 1
_NUMBER_LIST = re.compile(r"\[\s+(-?[0-9][-+.0-9eE]*(?:,\s+-?[0-9][-+.0-9eE]*)*)\s+\]")


def versions(schema: int = SCHEMA_VERSION) -> dict[str, Any]:
    """``{"ahfd_version": ..., "schema_version": schema}``, the first fields of every document."""
    return {"ahfd_version": ahfd.__version__, "schema_version": schema}


def stamp(payload: Mapping[str, Any], schema: int = SCHEMA_VERSION) -> dict[str, Any]:
    """``payload`` after :func:`versions` (its own values win if it has them)."""
    return {**versions(schema), **payload}


#: The longest file name (bytes) most file systems take.
NAME_MAX = 255


def temporary_prefix(path: Path) -> str:
    """The name start of :func:`write_atomic`'s temporary files for ``path`` in this process:
    ``.NAME.PID.`` (the process id tells a later run whether the writer is gone)."""
    # A file system's names hold at most NAME_MAX bytes: a name near it keeps a shorter start
    # (the stale-temporary glob below matches the full name only, so those are not swept).
    room = NAME_MAX - len(f"..{os.getpid()}.XXXXXXXX.tmp")
    name = path.name if len(path.name.encode()) <= room else path.name.encode()[:room].decode(errors="ignore")
    return f".{name}.{os.getpid()}."


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Remove the temporary files of earlier writes of ``path`` whose process is gone (a SIGKILL).

    Returns
    -------
    list of Path
        What was removed.
    """
    removed = []
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        pid = tmp.name[len(path.name) + 2 :].split(".", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            with contextlib.suppress(OSError):
                tmp.unlink()
                removed.append(tmp)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it into place.

    Readers never see a partial file, and a failure or an interruption (Ctrl-C, SIGTERM)
    leaves no temporary file behind; those of earlier runs killed outright are removed
    (:func:`remove_stale_temporaries`).

    Raises
    ------
    OutputError
        When the folder cannot be created or the file cannot be written.
    """
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(path)
        fd, tmp = tempfile.mkstemp(prefix=temporary_prefix(path), suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException as exc:  # an interruption too: no temporary file is left
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
        raise


def jsonable(value: Any) -> Any:
    """``value`` with tuples as lists, NumPy scalars as Python numbers and NaN as None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def json_text(payload: Mapping[str, Any]) -> str:
    """``payload`` as indented JSON, each list of numbers on one line, ending in a newline."""
    text = json.dumps(jsonable(payload), indent=1, allow_nan=False)
    text = _NUMBER_LIST.sub(lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text)
    return text + "\n"


def write_json(path: Path, payload: Mapping[str, Any]) -> None:
    """Write ``payload`` atomically as :func:`json_text`."""
    write_atomic(path, json_text(payload).encode("utf-8"))


def write_npy(path: Path, array: np.ndarray) -> None:
    """Write ``array`` atomically in NumPy's ``.npy`` format."""
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    write_atomic(path, buf.getvalue())


def write_image(path: Path, image: np.ndarray) -> None:
    """Encode ``image`` by the suffix of ``path`` and write it atomically."""
    ok, encoded = cv2.imencode(path.suffix, image)
    if not ok:
        raise OutputError(f"{path}: OpenCV could not encode the drawing as {path.suffix}")
    write_atomic(path, encoded.tobytes())
