"""The rerun viewer as an :class:`ahfd.observe.Observer`.

``make_observer("spawn" | "save:PATH.rrd" | "connect:URL" | "off")`` opens an observer
that logs to rerun (or returns :data:`ahfd.observe.NULL_OBSERVER` for ``"off"`` and for
a viewer that cannot be reached). rerun is not imported by this module: by default
(:class:`ProcessObserver`) it is imported only in a separate logging process, which
builds the archetypes, encodes them and writes them while the pipeline goes on; the
pipeline's side of every call is one pickling of its arguments.

Sinks:

- ``spawn``: start a rerun viewer (the ``rerun`` executable of this Python
  environment, else the one on PATH) and stream to it. Without a display, or
  without the executable, a warning is given and nothing is logged.
- ``save:PATH.rrd``: write a recording, atomically: it is streamed into a
  temporary file beside PATH and renamed into place when the observer is closed
  (discarded when the work failed). Open it with ``rerun PATH.rrd``.
- ``connect:URL``: stream to a running viewer or server, e.g.
  ``connect:rerun+http://127.0.0.1:9876/proxy`` (``connect:HOST:PORT`` and plain
  ``connect`` = that default also work). An unreachable URL gives a warning and
  nothing is logged.

Every recording carries a default blueprint (:func:`default_blueprint`, or the
command's own), described with :data:`rrb`, a stand-in for ``rerun.blueprint`` that
needs no rerun import. Entity paths are documented in ``docs/rerun.md``.

The spec (:mod:`infra.rerun_spec`), the default layout (:mod:`infra.rerun_blueprint`),
the logging process (:mod:`infra.rerun_process`) and the readers of a recording
(:mod:`infra.rerun_recording`) live in their own modules; their public names are
re-exported here.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ahfd.errors import InvalidParameterError
from ahfd.observe import NULL_OBSERVER, Observer

from . import rerun_worker
from .extras import require
from .rerun_blueprint import default_blueprint as default_blueprint
from .rerun_blueprint import detection_view as detection_view
from .rerun_process import ANSWER_TIMEOUT as ANSWER_TIMEOUT
from .rerun_process import Worker as _Worker
from .rerun_recording import recording_contents as recording_contents
from .rerun_recording import recording_rows as recording_rows
from .rerun_spec import DEFAULT_URL as DEFAULT_URL
from .rerun_spec import SPEC_FORMS as SPEC_FORMS
from .rerun_spec import RerunSink as RerunSink
from .rerun_spec import endpoint
from .rerun_spec import parse_rerun_spec as parse_rerun_spec
from .rerun_worker import (
    APPLICATION_ID,
    SPAWN_PORT,
    RerunLogger,
    build_layout,
    reachable,
    rrb,
    viewer_executable,
)

__all__ = [
    "APPLICATION_ID",
    "ProcessObserver",
    "RerunObserver",
    "RerunSink",
    "RerunUnavailableWarning",
    "build_layout",
    "default_blueprint",
    "detection_view",
    "make_observer",
    "open_observer",
    "parse_rerun_spec",
    "recording_contents",
    "recording_rows",
    "rrb",
]


class RerunUnavailableWarning(UserWarning):
    """The viewer cannot be reached or started; the work goes on without logging."""


def has_display() -> bool:
    """Whether a viewer window can open (on Linux: an X11 or Wayland display is set)."""
    if not sys.platform.startswith("linux"):
        return True
    return any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def _warn(message: str) -> None:
    warnings.warn(message, RerunUnavailableWarning, stacklevel=3)


def _jpeg(image: np.ndarray, quality: int | None) -> bytes | None:
    """``image`` as JPEG bytes when a quality is asked for (not for BGRA), else None."""
    if quality is None or (image.ndim == 3 and image.shape[2] == 4):
        return None
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return jpeg.tobytes() if ok else None  # OpenCV encodes BGR as the JPEG's RGB


class _Forwarding(Observer):
    """The verbs as calls of :class:`infra.rerun_worker.RerunLogger` methods, made by ``_send``."""

    enabled = True

    def _send(self, verb: str, *args: Any, **kw: Any) -> None:
        raise NotImplementedError

    def step(self, timeline: str, value: int) -> None:
        self._send("step", timeline, int(value))

    def image(
        self,
        path: str,
        image: np.ndarray,
        *,
        pixel_size: float = 1,
        opacity: float | None = None,
        draw_order: float | None = None,
        jpeg_quality: int | None = None,
    ) -> None:
        style = {"pixel_size": pixel_size, "opacity": opacity, "draw_order": draw_order}
        jpeg = _jpeg(image, jpeg_quality)  # here, not in the logger: OpenCV is loaded here
        if jpeg is not None:
            self._send("encoded_image", path, jpeg, "image/jpeg", **style)
        else:
            self._send("image", path, image, **style)

    def points(self, path: str, xy: np.ndarray, **kw: Any) -> None:
        self._send("points", path, xy, **kw)

    def lines(self, path: str, strips: np.ndarray | Sequence[np.ndarray], **kw: Any) -> None:
        self._send("lines", path, strips, **kw)

    def boxes(self, path: str, mins: np.ndarray, sizes: np.ndarray, **kw: Any) -> None:
        self._send("boxes", path, mins, sizes, **kw)

    def scalar(self, path: str, value: float) -> None:
        self._send("scalar", path, float(value))

    def series(self, path: str, timeline: str, steps: Sequence[int], values: Sequence[float]) -> None:
        self._send("series", path, timeline, steps, values)

    def bars(self, path: str, values: Sequence[float]) -> None:
        self._send("bars", path, values)

    def text(self, path: str, text: str, **kw: Any) -> None:
        self._send("text", path, text, **kw)

    def close(self, keep: bool = True) -> None:
        raise NotImplementedError

    def __exit__(self, *exc: object) -> None:
        self.close(keep=exc[0] is None)  # a recording of failed work is discarded


class RerunObserver(_Forwarding):
    """An :class:`~ahfd.observe.Observer` that logs to a rerun recording stream in the caller's thread.

    What ``open_observer(..., background=False)`` returns: rerun is imported in this
    process and every call is encoded before it returns (for code that wants the
    :attr:`recording` itself).

    Parameters
    ----------
    logger : infra.rerun_worker.RerunLogger
        Logs to an open recording stream.
    """

    def __init__(self, logger: RerunLogger) -> None:
        self._logger = logger

    @property
    def recording(self) -> Any:
        """The ``rerun.RecordingStream`` (for logging what the verbs do not cover)."""
        return self._logger.recording

    def _send(self, verb: str, *args: Any, **kw: Any) -> None:
        getattr(self._logger, verb)(*args, **kw)

    def flush(self) -> None:
        self._logger.flush()

    def close(self, keep: bool = True) -> None:
        """Flush and disconnect; for a ``save`` sink, move the recording into place.

        Parameters
        ----------
        keep : bool
            False discards a ``save`` recording (the work it records failed).
        """
        self._logger.close(keep=keep)

    def __repr__(self) -> str:
        return f"RerunObserver({self._logger.recording})"


class ProcessObserver(_Forwarding):
    """An :class:`~ahfd.observe.Observer` whose calls are logged to rerun by a separate process.

    Each verb pickles its arguments (so the caller may reuse its arrays) and queues
    them; a thread writes them to the logging process of this interpreter
    (:mod:`infra.rerun_worker`, started on first use and kept for later recordings), which
    imports rerun, opens the recording and makes the calls in order. On two cores this
    keeps rerun's import and encoding (Python that holds the GIL) out of the pipeline's
    way. Warnings from the process (a viewer that cannot be spawned, a failed call: the
    rest of the recording is then dropped) reach ``warn`` at the next call, flush or close.

    Parameters
    ----------
    sink : RerunSink
    temporary : Path, optional
        For ``save``: the file the process streams into; :meth:`close` renames it to the sink's path.
    layout : description (:data:`rrb`)
        The recording's default blueprint.
    warn : callable
    """

    def __init__(
        self, sink: RerunSink, temporary: Path | None, layout: Any, warn: Callable[[str], None]
    ) -> None:
        self._sink = sink
        self._temporary = temporary
        self._warn = warn
        self._closed = False
        self._pid = os.getpid()  # a forked child's copy does nothing (the recording is the parent's)
        self._worker = _Worker.get()
        self._handle = self._worker.open(
            sink.kind, sink.target, None if temporary is None else str(temporary), layout
        )

    @property
    def _active(self) -> bool:
        return not self._closed and self._pid == os.getpid()

    def _send(self, verb: str, *args: Any, **kw: Any) -> None:
        if not self._active:
            return
        try:
            self._worker.send(("call", self._handle, verb, args, kw))
        except Exception as exc:  # an argument that cannot be pickled: say so once, drop the rest
            self._closed = True
            self._worker.ask("close", self._handle, True)
            self._warn(f"rerun: logging failed ({type(exc).__name__}: {exc}); the rest is not logged")
        self._report()

    def _report(self) -> None:
        for message in self._worker.warnings(self._handle):
            self._warn(message)

    def flush(self) -> None:
        """Wait until the process has logged the calls made so far and flushed the recording."""
        if self._active:
            self._worker.ask("flush", self._handle)
            self._report()

    def close(self, keep: bool = True) -> None:
        """Wait for the process to log every call, then close the recording (a ``save`` file is moved
        into place, or discarded when ``keep`` is False: the work it records failed)."""
        if not self._active:
            return
        self._closed = True
        answered = self._worker.ask("close", self._handle, keep)
        self._report()
        if not answered:
            problem = self._worker.problem()
            self._warn(f"rerun: the logging process did not finish the recording ({problem})")
            if self._temporary is not None and not self._worker.running:  # else it is still the process's
                self._temporary.unlink(missing_ok=True)

    def __repr__(self) -> str:
        return f"ProcessObserver({self._sink})"


def adopt_process(process: subprocess.Popen[bytes] | None) -> None:
    """Log through ``process``, a logging process started earlier with :func:`infra.rerun_worker.launch`
    (``cli.prestart`` starts one before its own imports when ``--rerun`` asks for logging, so that rerun's
    import overlaps them); None does nothing."""
    if process is None or _Worker.get(process)._process is process:
        return
    if process.stdin is not None:  # one is running already: this one ends at the end of its input
        process.stdin.close()
    process.wait()


def open_observer(
    sink: RerunSink | None,
    *,
    images: Sequence[str] = ("image1", "image2"),
    pairs: Sequence[str] = ("pair",),
    blueprint: Any = None,
    warn: Callable[[str], None] | None = None,
    background: bool = True,
) -> Observer:
    """Open an observer logging to ``sink``; :data:`NULL_OBSERVER` for None or an unusable viewer.

    Parameters
    ----------
    sink : RerunSink or None
    images, pairs : sequence of str
        The ``detect/<image>`` and ``match/<pair>`` names that :func:`default_blueprint` lays out.
    blueprint : layout or callable, optional
        Instead of the default layout: a description made with :data:`rrb` (e.g.
        ``stitch_blueprint(names)``), or a callable returning one, called only when logging
        is on. With ``background=False`` a real ``rerun.blueprint.Blueprint`` also works.
    warn : callable, optional
        Receives a one-line message when the viewer cannot be started or reached
        (default: a :class:`RerunUnavailableWarning`).
    background : bool
        True (default): a :class:`ProcessObserver`, whose calls a separate process logs;
        False: a :class:`RerunObserver`, which imports rerun and logs in the caller's thread.

    Returns
    -------
    Observer
        Use it as a context manager, or call ``close()`` when done.

    Raises
    ------
    InvalidParameterError
        When a ``save`` file cannot be created, or a background layout is not plain data.
    MissingExtraError
        When rerun-sdk is not installed (extra ``[rerun]``).
    """
    if sink is None:
        return NULL_OBSERVER
    require("rerun", f"--rerun {sink.kind}")
    warn = warn or _warn
    unusable = _unusable_viewer(sink)
    if unusable is not None:
        warn(unusable)
        return NULL_OBSERVER
    layout = _layout(blueprint, images, pairs, background)
    temporary = _temporary_file(sink)
    if background:
        try:
            return ProcessObserver(sink, temporary, layout, warn)
        except OSError as exc:  # no Python to start the logging process with
            if temporary is not None:
                temporary.unlink(missing_ok=True)
            warn(f"rerun: cannot start the logging process ({exc}); continuing without logging")
            return NULL_OBSERVER
    logger = rerun_worker.open_recording(
        sink.kind, sink.target, None if temporary is None else str(temporary), layout, warn
    )
    return NULL_OBSERVER if logger is None else RerunObserver(logger)


def _unusable_viewer(sink: RerunSink) -> str | None:
    """The warning when the viewer of a ``connect`` or ``spawn`` sink cannot be reached or started,
    else None."""
    if sink.kind == "connect":
        reason = reachable(*endpoint(sink.target))
        if reason is not None:
            return (
                f"rerun: no viewer at {sink.target} ({reason}); continuing without logging. "
                "Start one with `rerun`, or record with --rerun save:PATH.rrd"
            )
    elif sink.kind == "spawn":
        reason = _spawn_problem()
        if reason is not None:
            return f"rerun: cannot spawn a viewer: {reason}; continuing without logging"
    return None


def _layout(blueprint: Any, images: Sequence[str], pairs: Sequence[str], background: bool) -> Any:
    """The recording's layout: ``blueprint`` (called if callable), else :func:`default_blueprint`;
    for the logging process, checked to be plain data."""
    layout = blueprint() if callable(blueprint) else blueprint
    if layout is None:
        layout = default_blueprint(images, pairs)
    if background:
        try:
            pickle.dumps(layout)
        except Exception as exc:
            raise InvalidParameterError(
                f"blueprint={layout!r} cannot be sent to the logging process ({exc}): describe it with "
                "infra.rerun_observer.rrb in place of rerun.blueprint, or pass background=False"
            ) from None
    return layout


def _temporary_file(sink: RerunSink) -> Path | None:
    """For a ``save`` sink: a new empty file beside its path, streamed into and renamed at close."""
    if sink.kind != "save":
        return None
    path = Path(sink.target)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise InvalidParameterError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    return Path(name)


def _spawn_problem() -> str | None:
    """Why ``spawn`` cannot work here, or None."""
    if reachable("127.0.0.1", SPAWN_PORT, timeout=0.2) is None:
        return None  # a viewer already listens: rerun connects to it
    if viewer_executable() is None:
        return "no `rerun` executable beside this Python or on PATH (pip install rerun-sdk)"
    if not has_display():
        return "no display (DISPLAY and WAYLAND_DISPLAY are unset); record with save:PATH.rrd instead"
    return None


def make_observer(spec: str | None, **options: Any) -> Observer:
    """An observer for a ``--rerun`` spec: ``off``, ``spawn``, ``save:PATH.rrd`` or ``connect:URL``.

    Parameters
    ----------
    spec : str or None
    **options
        Passed to :func:`open_observer` (``images``, ``pairs``, ``blueprint``, ``warn``).

    Returns
    -------
    Observer
        :data:`NULL_OBSERVER` for ``off`` or when the viewer cannot be reached
        (after a warning); a :class:`ProcessObserver` otherwise.

    Raises
    ------
    InvalidParameterError
        For a spec of another form (the message names the accepted ones).

    Examples
    --------
    >>> import ahfd, numpy as np
    >>> from infra.rerun_observer import make_observer
    >>> with make_observer("off") as observer:
    ...     f = ahfd.extract(np.zeros((64, 64), np.uint8), observer=observer.scoped("detect/image"))
    """
    return open_observer(parse_rerun_spec(spec), **options)
