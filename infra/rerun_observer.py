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
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import itertools
import os
import pickle
import queue
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal
from urllib.parse import urlsplit

import cv2
import numpy as np

from ahfd.errors import InvalidParameterError
from ahfd.observe import NULL_OBSERVER, Observer

from . import rerun_worker
from .extras import require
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

#: Where ``connect`` streams by default (also the viewer ``spawn`` starts).
DEFAULT_URL = f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy"
#: Longest wait for the logging process to finish a flush or a close, in seconds (it may
#: still be importing rerun, then encoding a backlog, then waiting for a viewer).
ANSWER_TIMEOUT = 120.0
#: The accepted forms, for error messages.
SPEC_FORMS = "off, spawn, save:PATH.rrd or connect:URL (e.g. connect:rerun+http://127.0.0.1:9876/proxy)"
_SCHEMES = {"rerun": 443, "rerun+http": 80, "rerun+https": 443}


class RerunUnavailableWarning(UserWarning):
    """The viewer cannot be reached or started; the work goes on without logging."""


@dataclass(frozen=True)
class RerunSink:
    """Where a :class:`RerunObserver` sends its data, as parsed from a spec.

    Attributes
    ----------
    kind : {"spawn", "save", "connect"}
    target : str
        The ``.rrd`` path for ``save``, the gRPC URL for ``connect``, ``""`` for ``spawn``.
    """

    kind: Literal["spawn", "save", "connect"]
    target: str = ""

    @property
    def path(self) -> Path | None:
        """The recording file of a ``save`` sink, else None."""
        return Path(self.target) if self.kind == "save" else None

    def __str__(self) -> str:
        return f"{self.kind}:{self.target}" if self.target else self.kind


def parse_rerun_spec(spec: str | None) -> RerunSink | None:
    """Parse ``off``, ``spawn``, ``save:PATH.rrd`` or ``connect[:URL]``.

    Parameters
    ----------
    spec : str or None
        None, ``""`` and ``"off"`` mean no logging.

    Returns
    -------
    RerunSink or None

    Raises
    ------
    InvalidParameterError
        Naming the accepted forms, for anything else.
    """
    text = (spec or "").strip()
    kind, sep, target = text.partition(":")
    kind = kind.lower()
    if kind in ("", "off", "none") and not sep:
        return None
    if kind == "spawn" and not target:
        return RerunSink("spawn")
    if kind == "save":
        path = Path(target).expanduser()
        if not target or path.suffix != ".rrd":
            raise InvalidParameterError(
                f"rerun={spec!r} is invalid: save needs a .rrd file name, e.g. save:out/run.rrd"
            )
        return RerunSink("save", str(path))
    if kind == "connect":
        return RerunSink("connect", _grpc_url(spec or "", target))
    raise InvalidParameterError(f"rerun={spec!r} is invalid: use {SPEC_FORMS}")


def _grpc_url(spec: str, target: str) -> str:
    """The full gRPC URL of ``connect:target``."""
    if not target:
        return DEFAULT_URL
    bare = "://" not in target
    parts = urlsplit(f"rerun+http://{target}" if bare else target)
    try:
        port = parts.port
    except ValueError:
        port = -1
    valid = parts.scheme in _SCHEMES and parts.hostname and port != -1
    if not valid or parts.path not in ("", "/", "/proxy"):
        raise InvalidParameterError(
            f"rerun={spec!r} is invalid: connect needs a viewer URL rerun+http://HOST:PORT/proxy "
            f"(also rerun:// or rerun+https://), or HOST[:PORT]"
        )
    netloc = f"{parts.netloc}:{SPAWN_PORT}" if bare and port is None else parts.netloc
    return f"{parts.scheme}://{netloc}/proxy"


def _endpoint(url: str) -> tuple[str, int]:
    parts = urlsplit(url)
    return parts.hostname or "127.0.0.1", parts.port or _SCHEMES.get(parts.scheme, 80)


def has_display() -> bool:
    """Whether a viewer window can open (on Linux: an X11 or Wayland display is set)."""
    if not sys.platform.startswith("linux"):
        return True
    return any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


# --------------------------------------------------------------------------------------
# The default layout.
# --------------------------------------------------------------------------------------


def default_blueprint(images: Sequence[str] = ("image1", "image2"), pairs: Sequence[str] = ("pair",)) -> Any:
    """The default viewer layout: matched pairs on top, each image's detection below.

    Each image ``detect/<image>`` gets tabs *keypoints* (both branches over the
    preprocessed image), *entropy* (heat image and selected blocks over the
    preprocessed image) and *input*; each pair ``match/<pair>`` one view of the
    side-by-side images with the match lines and the warped outline. A side
    column holds the adaptive choices and matching summaries as text (tabs) and a
    plot of the scalars. About 35 blueprint entities for a pair: 5 ms to encode,
    once per recording.

    Parameters
    ----------
    images : sequence of str
        Names under ``detect/``.
    pairs : sequence of str
        Names under ``match/``.

    Returns
    -------
    dict
        A layout description (:data:`rrb`), built into a ``rerun.blueprint.Blueprint`` where
        rerun is imported.
    """
    detection = detection_view
    texts = [
        *(rrb.TextDocumentView(name=f"{p}: matching", origin=f"match/{p}/summary") for p in pairs),
        *(rrb.TextDocumentView(name=f"{n}: adaptive", origin=f"detect/{n}/adaptive") for n in images),
    ]
    plot = rrb.TimeSeriesView(
        name="scalars",
        origin="/",
        contents=[
            *(f"detect/{n}/adaptive/**" for n in images),
            *(f"match/{p}/summary/**" for p in pairs),
        ],
        interaction=rrb.PlotInteraction(points_display="Always"),
    )
    side = rrb.Vertical(rrb.Tabs(*texts, name="text"), plot, row_shares=[2, 1])
    rows = []
    if pairs:
        rows.append(rrb.Horizontal(*(rrb.Spatial2DView(name=p, origin=f"match/{p}") for p in pairs)))
    if images:
        rows.append(rrb.Horizontal(*(detection(n) for n in images)))
    if not rows:
        return rrb.Blueprint(auto_views=True)
    main = rrb.Vertical(*rows, row_shares=[1] * len(rows)) if len(rows) > 1 else rows[0]
    return rrb.Blueprint(rrb.Horizontal(main, side, column_shares=[3, 1]), collapse_panels=False)


def detection_view(name: str) -> Any:
    """The tabs of one image's detection, ``detect/<name>``: keypoints, entropy and input.

    Parameters
    ----------
    name : str

    Returns
    -------
    dict
        A layout description of ``rerun.blueprint.Tabs`` (:data:`rrb`).
    """
    origin = f"detect/{name}"
    return rrb.Tabs(
        rrb.Spatial2DView(
            name=f"{name}: keypoints",
            origin=origin,
            contents=["$origin/preprocessed", "$origin/keypoints/**"],
        ),
        rrb.Spatial2DView(
            name=f"{name}: entropy",
            origin=origin,
            contents=["$origin/preprocessed", "$origin/entropy/**"],
        ),
        rrb.Spatial2DView(name=f"{name}: input", origin=origin, contents=["$origin/input"]),
        name=name,
    )


# --------------------------------------------------------------------------------------
# The observers.
# --------------------------------------------------------------------------------------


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


class _Worker:
    """The logging process of this interpreter (one per process id), with its writer and reader threads."""

    _current: _Worker | None = None
    _lock = threading.Lock()

    @classmethod
    def get(cls, process: subprocess.Popen[bytes] | None = None) -> _Worker:
        """The running worker; when there is none (or it died, or this is a forked child), one on
        ``process`` or on a newly started process."""
        with cls._lock:
            worker = cls._current
            if worker is None or not worker.alive:
                worker = cls._current = cls(process)
                atexit.register(worker.stop)
            return worker

    def __init__(self, process: subprocess.Popen[bytes] | None = None) -> None:
        self._pid = os.getpid()
        self._process = process or rerun_worker.launch()
        self._outbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._answers: dict[int, threading.Event] = {}
        self._answered: set[int] = set()  # tokens the process answered (not merely woken by its end)
        self._warnings: dict[int, list[str]] = collections.defaultdict(list)
        self._ids = itertools.count(1)
        self._alive = True
        self._writer = threading.Thread(target=self._write, name="rerun-writer", daemon=True)
        self._writer.start()
        threading.Thread(target=self._read, name="rerun-reader", daemon=True).start()

    @property
    def alive(self) -> bool:
        return self._alive and self._pid == os.getpid()

    @property
    def running(self) -> bool:
        """Whether the process has not ended (it may still finish what it was sent)."""
        return self._process.poll() is None

    def problem(self) -> str:
        code = self._process.poll()
        if code is None:
            return f"still busy after {ANSWER_TIMEOUT:.0f} s"
        return f"it ended with exit code {code}"

    def forget(self) -> None:
        """In a forked child: close this process's copies of the pipes (the parent keeps its own)."""
        self._alive = False
        for pipe in (self._process.stdin, self._process.stdout):
            if pipe is not None:
                with contextlib.suppress(OSError, ValueError):
                    os.close(pipe.fileno())

    def open(self, kind: str, target: str, temporary: str | None, layout: Any) -> int:
        handle = next(self._ids)
        self.send(("open", handle, kind, target, temporary, layout))
        return handle

    def send(self, message: tuple[Any, ...]) -> None:
        if self.alive:
            self._outbox.put(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))

    def ask(self, op: str, handle: int, *args: Any) -> bool:
        """Send ``(op, handle, *args, token)`` and wait for its answer; False when none came."""
        token = next(self._ids)
        answered = threading.Event()
        with self._lock:
            if not self.alive:
                return False
            self._answers[token] = answered
        self.send((op, handle, *args, token))
        deadline = time.monotonic() + ANSWER_TIMEOUT
        while not answered.wait(1.0):  # a busy process is waited for; an ended one is not
            if not self.running or time.monotonic() > deadline:
                with self._lock:
                    self._answers.pop(token, None)
                return False
        with self._lock:
            if token in self._answered:
                self._answered.discard(token)
                return True
            return False

    def warnings(self, handle: int) -> list[str]:
        with self._lock:
            return self._warnings.pop(handle, [])

    def _write(self) -> None:
        pipe = self._process.stdin
        if pipe is None:  # never: Popen(stdin=PIPE)
            return
        try:
            while (data := self._outbox.get()) is not None:
                pipe.write(data)
                if self._outbox.empty():
                    pipe.flush()
            pipe.close()
        except (OSError, ValueError):  # the process went away
            self._ended()

    def _read(self) -> None:
        pipe = self._process.stdout
        if pipe is None:  # never: Popen(stdout=PIPE)
            return
        try:
            while True:
                kind, key, *rest = pickle.load(pipe)
                with self._lock:
                    if kind == "warn":
                        self._warnings[key].append(rest[0])
                    elif kind == "done" and key in self._answers:
                        self._answered.add(key)
                        self._answers.pop(key).set()
        except (EOFError, OSError, pickle.UnpicklingError, ValueError):
            pass
        self._ended()

    def _ended(self) -> None:
        with self._lock:
            self._alive = False
            waiting, self._answers = list(self._answers.values()), {}
        for answered in waiting:
            answered.set()

    def stop(self) -> None:
        """End the process once it has carried out what was sent (at exit)."""
        if self._pid != os.getpid():
            return
        self._outbox.put(None)
        self._writer.join(ANSWER_TIMEOUT)
        try:
            self._process.wait(ANSWER_TIMEOUT)
        except subprocess.TimeoutExpired:
            self._process.kill()


def _forget_after_fork() -> None:
    """A forked child neither uses nor keeps open its parent's logging process (a new one starts
    on the child's first recording)."""
    worker, _Worker._current = _Worker._current, None
    _Worker._lock = threading.Lock()
    if worker is not None:
        worker.forget()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_after_fork)


def open_observer(  # noqa: C901, PLR0912 (one branch per sink kind; to split with this module)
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
    if sink.kind == "connect":
        reason = reachable(*_endpoint(sink.target))
        if reason is not None:
            warn(
                f"rerun: no viewer at {sink.target} ({reason}); continuing without logging. "
                "Start one with `rerun`, or record with --rerun save:PATH.rrd"
            )
            return NULL_OBSERVER
    elif sink.kind == "spawn":
        reason = _spawn_problem()
        if reason is not None:
            warn(f"rerun: cannot spawn a viewer: {reason}; continuing without logging")
            return NULL_OBSERVER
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
    temporary = None
    if sink.kind == "save":
        path = Path(sink.target)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            os.close(fd)
        except OSError as exc:
            raise InvalidParameterError(f"{path}: cannot be written ({exc.strerror or exc})") from None
        temporary = Path(name)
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


# --------------------------------------------------------------------------------------
# Reading a recording back.
# --------------------------------------------------------------------------------------


#: The component whose length is the instance count of an archetype (others may be one splat value).
_PRIMARY = {
    "Points2D": "positions",
    "LineStrips2D": "strips",
    "Boxes2D": "half_sizes",
    "Image": "buffer",
    "EncodedImage": "blob",
    "TextDocument": "text",
    "Scalars": "scalars",
    "BarChart": "values",
}


def recording_contents(path: str | Path) -> dict[str, dict[str, int]]:
    """What a ``.rrd`` recording holds: instances per archetype per entity, at its last log.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        ``{entity path (no leading /): {archetype: instances}}``, e.g.
        ``{"detect/image1/keypoints/corner": {"Points2D": 998}}``. Instances are
        points, strips, boxes, images (1) or documents (1) of the entity's last
        row (0 for an empty batch). Rerun's own entities (``__properties``) are
        left out.
    """
    from rerun.chunk import RrdReader

    contents: dict[str, dict[str, int]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        entity = chunk.entity_path.strip("/")
        if entity.startswith("__") or chunk.num_rows == 0:
            continue
        batch = chunk.to_record_batch()
        found: dict[str, int] = {}
        for field, column in zip(batch.schema, batch.columns, strict=True):
            meta = field.metadata or {}
            if meta.get(b"rerun:kind") != b"data" or b"rerun:archetype" not in meta:
                continue
            archetype = meta[b"rerun:archetype"].decode().rpartition(".")[2]
            component = field.name.rpartition(":")[2]
            last = column[batch.num_rows - 1]
            count = len(last) if last.is_valid else 0
            if archetype in _PRIMARY:
                if component == _PRIMARY[archetype]:
                    found[archetype] = count
            else:  # the longest component
                found[archetype] = max(found.get(archetype, 0), count)
        contents.setdefault(entity, {}).update(found)
    return contents


def recording_rows(path: str | Path, timeline: str | None = None) -> dict[str, dict[str, int]]:
    """How many times each archetype was logged per entity of a ``.rrd`` recording.

    Parameters
    ----------
    path : str or Path
    timeline : str, optional
        Count only rows that have a time on this timeline (e.g. ``"pair"``).

    Returns
    -------
    dict
        ``{entity path (no leading /): {archetype: rows}}``, e.g.
        ``{"stitch/pairs/inliers": {"Scalars": 3}}`` for one scalar per pair
        (one row per :meth:`~ahfd.observe.Observer.scalar` call, one per step of
        :meth:`~ahfd.observe.Observer.series`). Rerun's own entities
        (``__properties``) are left out.
    """
    import pyarrow.compute as pc
    from rerun.chunk import RrdReader

    rows: dict[str, dict[str, int]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        entity = chunk.entity_path.strip("/")
        if entity.startswith("__") or chunk.num_rows == 0:
            continue
        batch = chunk.to_record_batch()
        if timeline is not None and timeline not in batch.schema.names:
            continue
        logged: dict[str, Any] = {}  # archetype -> rows where one of its components is present
        for field, column in zip(batch.schema, batch.columns, strict=True):
            meta = field.metadata or {}
            if meta.get(b"rerun:kind") != b"data" or b"rerun:archetype" not in meta:
                continue
            archetype = meta[b"rerun:archetype"].decode().rpartition(".")[2]
            present = column.is_valid()
            logged[archetype] = pc.or_(logged[archetype], present) if archetype in logged else present
        found = rows.setdefault(entity, {})
        for archetype, present in logged.items():
            if timeline is not None:
                present = pc.and_(present, batch.column(timeline).is_valid())
            found[archetype] = found.get(archetype, 0) + int(pc.sum(present).as_py() or 0)
    return {e: f for e, f in rows.items() if f}
