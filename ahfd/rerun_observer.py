"""The rerun viewer as an :class:`ahfd.observe.Observer`.

``make_observer("spawn" | "save:PATH.rrd" | "connect:URL" | "off")`` opens a
:class:`RerunObserver` (or returns :data:`ahfd.observe.NULL_OBSERVER` for
``"off"`` and for a viewer that cannot be reached). rerun is imported only when
an observer is opened, so importing this module costs nothing.

Sinks:

- ``spawn``: start a rerun viewer (the ``rerun`` executable of this Python
  environment, else the one on PATH) and stream to it. Without a display, or
  without the executable, a warning is given and nothing is logged.
- ``save:PATH.rrd``: write a recording, atomically: it is streamed into a
  temporary file beside PATH and renamed into place by :meth:`RerunObserver.close`
  (discarded when the work failed). Open it with ``rerun PATH.rrd``.
- ``connect:URL``: stream to a running viewer or server, e.g.
  ``connect:rerun+http://127.0.0.1:9876/proxy`` (``connect:HOST:PORT`` and plain
  ``connect`` = that default also work). An unreachable URL gives a warning and
  nothing is logged.

Every recording carries a default blueprint (:func:`default_blueprint`, or the
command's own). Opening returns a :class:`QueuedObserver`: a background thread
imports rerun, opens the recording and makes the logging calls, so the pipeline
does not wait for them (``background=False``: a :class:`RerunObserver` that logs in
the caller's thread). Entity paths are documented in ``docs/rerun.md``.
"""

from __future__ import annotations

import contextlib
import functools
import os
import queue
import shutil
import socket
import sys
import tempfile
import threading
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType, TracebackType
from typing import Any, Literal
from urllib.parse import urlsplit

import cv2
import numpy as np

from .errors import InvalidParameterError
from .observe import NULL_OBSERVER, Observer

__all__ = [
    "APPLICATION_ID",
    "QueuedObserver",
    "RerunObserver",
    "RerunSink",
    "RerunUnavailableWarning",
    "default_blueprint",
    "detection_view",
    "make_observer",
    "open_observer",
    "parse_rerun_spec",
    "recording_contents",
    "recording_rows",
]

#: Application id of every recording (the viewer groups recordings and blueprints by it).
APPLICATION_ID = "ahfd"
#: Where ``connect`` streams by default, and the port ``spawn`` starts the viewer on (also the
#: port of ``connect:HOST``).
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
SPAWN_PORT = 9876
#: How long to wait for a viewer's TCP port before giving up, in seconds.
PROBE_TIMEOUT = 1.0
#: Longest wait for the last data to reach a viewer when closing, in seconds.
FLUSH_TIMEOUT = 5.0
#: Batching of the recording stream: data is encoded and sent in the background every 20 ms
#: (or per 256 KiB) while the pipeline runs, instead of rerun's default 200 ms, which left
#: most of a short command's data to encode while closing.
FLUSH_TICK = 0.02
FLUSH_BYTES = 256 * 1024
#: Series of at most this many values are logged row by row (batched with the other rows),
#: longer ones as one chunk (``rerun.send_columns``).
SHORT_SERIES = 8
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


def _reachable(host: str, port: int, timeout: float = PROBE_TIMEOUT) -> str | None:
    """None when a TCP connection to ``host:port`` opens, else the reason it does not."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return None
    except OSError as exc:
        return exc.strerror or str(exc) or type(exc).__name__


def viewer_executable() -> str | None:
    """The ``rerun`` viewer of this Python environment, else the one on PATH, else None."""
    name = "rerun.exe" if sys.platform == "win32" else "rerun"
    beside = Path(sys.executable).parent / name
    return str(beside) if beside.is_file() and os.access(beside, os.X_OK) else shutil.which("rerun")


def has_display() -> bool:
    """Whether a viewer window can open (on Linux: an X11 or Wayland display is set)."""
    if not sys.platform.startswith("linux"):
        return True
    return any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def _import_rerun() -> ModuleType:
    import rerun

    return rerun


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
    rerun.blueprint.Blueprint
    """
    import rerun.blueprint as rrb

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
    rerun.blueprint.Tabs
    """
    import rerun.blueprint as rrb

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
# The observer.
# --------------------------------------------------------------------------------------


class RerunObserver(Observer):
    """An :class:`~ahfd.observe.Observer` that logs to a rerun recording stream.

    Geometry is shifted by +0.5 px from OpenCV's convention (pixel centres at
    integers) to rerun's (pixel centres at half-integers), so that points land on
    the pixels they name.

    Parameters
    ----------
    recording : rerun.RecordingStream
        Already connected to its sink.
    rr : module
        The ``rerun`` module.
    path, temporary : Path, optional
        For a ``save`` sink: the final recording file and the temporary file it
        is streamed into; :meth:`close` renames one to the other.
    warn : callable, optional
        Receives a message when the last data cannot be delivered.
    """

    enabled = True

    def __init__(
        self,
        recording: Any,
        rr: ModuleType,
        path: Path | None = None,
        temporary: Path | None = None,
        warn: Callable[[str], None] | None = None,
    ) -> None:
        self._rec = recording
        self._rr = rr
        self._path = path
        self._temporary = temporary
        self._warn = warn or _warn
        self._closed = False
        self._scaled: set[str] = set()  # entities that got a pixel-size transform
        self._times: dict[str, int] = {}  # the time step() set, per timeline

    @property
    def recording(self) -> Any:
        """The ``rerun.RecordingStream`` (for logging what the verbs do not cover)."""
        return self._rec

    def step(self, timeline: str, value: int) -> None:
        self._times[timeline] = int(value)
        self._rec.set_time(timeline, sequence=int(value))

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
        model = "L" if image.ndim == 2 else {1: "L", 3: "BGR", 4: "BGRA"}[image.shape[2]]
        rr = self._rr
        if pixel_size != 1 or path in self._scaled:  # rerun pixel (i, j) spans [i, i + 1] before the scale
            self._scaled.add(path)
            self._rec.log(path, rr.Transform3D(scale=[pixel_size, pixel_size, 1.0]))
        if jpeg_quality is not None and model != "BGRA":
            ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
            if ok:  # OpenCV encodes BGR as the JPEG's RGB
                encoded = rr.EncodedImage(
                    contents=jpeg.tobytes(), media_type="image/jpeg", opacity=opacity, draw_order=draw_order
                )
                self._rec.log(path, encoded)
                return
        h, w = image.shape[:2]
        raw = rr.Image(  # from bytes: a third of the time of rerun's checks of an array
            bytes=np.ascontiguousarray(image, np.uint8).tobytes(),
            width=w,
            height=h,
            color_model=model,
            datatype="u8",
            opacity=opacity,
            draw_order=draw_order,
        )
        self._rec.log(path, raw)

    def points(
        self,
        path: str,
        xy: np.ndarray,
        *,
        radii: np.ndarray | float | None = None,
        colors: Any = None,
        class_ids: np.ndarray | None = None,
        labels: Sequence[str] | None = None,
    ) -> None:
        positions = np.asarray(xy, np.float32).reshape(-1, 2) + np.float32(0.5)
        points = self._rr.Points2D(positions, radii=radii, colors=colors, class_ids=class_ids, labels=labels)
        self._rec.log(path, points)

    def lines(
        self,
        path: str,
        strips: np.ndarray | Sequence[np.ndarray],
        *,
        colors: Any = None,
        radii: float | None = None,
        labels: Sequence[str] | None = None,
    ) -> None:
        if isinstance(strips, np.ndarray):
            shifted: Any = strips.astype(np.float32) + np.float32(0.5)
        else:
            shifted = [np.asarray(s, np.float32) + np.float32(0.5) for s in strips]
        self._rec.log(path, self._rr.LineStrips2D(shifted, colors=colors, radii=radii, labels=labels))

    def boxes(
        self,
        path: str,
        mins: np.ndarray,
        sizes: np.ndarray,
        *,
        colors: Any = None,
        radii: float | None = None,
    ) -> None:
        corner = np.asarray(mins, np.float32).reshape(-1, 2) + np.float32(0.5)
        extent = np.asarray(sizes, np.float32).reshape(-1, 2)
        self._rec.log(path, self._rr.Boxes2D(mins=corner, sizes=extent, colors=colors, radii=radii))

    def scalar(self, path: str, value: float) -> None:
        self._rec.log(path, self._rr.Scalars(float(value)))

    def series(self, path: str, timeline: str, steps: Sequence[int], values: Sequence[float]) -> None:
        rr = self._rr
        if len(steps) > SHORT_SERIES:  # one chunk
            index = rr.TimeColumn(timeline, sequence=np.asarray(steps, np.int64))
            column = rr.Scalars.columns(scalars=np.asarray(values, np.float64))
            rr.send_columns(path, indexes=[index], columns=column, recording=self._rec)
            return
        for step, value in zip(steps, values, strict=True):  # batched rows: 4x faster than a chunk each
            self._rec.set_time(timeline, sequence=int(step))
            self._rec.log(path, rr.Scalars(float(value)))
        if timeline in self._times:  # back to the time of step()
            self._rec.set_time(timeline, sequence=self._times[timeline])
        else:
            self._rec.disable_timeline(timeline)

    def bars(self, path: str, values: Sequence[float]) -> None:
        self._rec.log(path, self._rr.BarChart(np.asarray(values, np.float64)))

    def text(self, path: str, text: str, *, markdown: bool = True) -> None:
        media = self._rr.MediaType.MARKDOWN if markdown else self._rr.MediaType.TEXT
        self._rec.log(path, self._rr.TextDocument(text, media_type=media))

    def flush(self) -> None:
        try:
            self._rec.flush(timeout_sec=FLUSH_TIMEOUT)
        except RuntimeError as exc:  # a viewer that went away
            self._warn(f"rerun: data did not reach the viewer ({exc})")

    def close(self, keep: bool = True) -> None:
        """Flush and disconnect; for a ``save`` sink, move the recording into place.

        Parameters
        ----------
        keep : bool
            False discards a ``save`` recording (the work it records failed).
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._rec.flush(timeout_sec=FLUSH_TIMEOUT)
        except RuntimeError as exc:  # a viewer that went away
            self._warn(f"rerun: the last data did not reach the viewer ({exc})")
        self._rec.disconnect()
        if self._temporary is None or self._path is None:
            return
        if keep:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self._temporary, 0o666 & ~umask)  # mkstemp makes 0600
            os.replace(self._temporary, self._path)
        else:
            with contextlib.suppress(OSError):
                self._temporary.unlink()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close(keep=exc_type is None)

    def __repr__(self) -> str:
        return f"RerunObserver({self._path or 'live'})"


def _warn(message: str) -> None:
    warnings.warn(message, RerunUnavailableWarning, stacklevel=3)


class QueuedObserver(Observer):
    """An observer that hands every verb call to a background thread, which logs it to rerun.

    The thread first opens the recording (importing rerun, encoding the blueprint,
    connecting or creating the file) with ``opener``, then makes the calls in order on
    the :class:`RerunObserver` it got, so that the pipeline does not wait for rerun:
    importing it (about 0.4 s), building archetypes and encoding overlap the
    pipeline's work. Arrays are copied when a verb is called, so the caller may reuse
    them. :meth:`close` waits for the queue to drain, then closes the recording.

    Parameters
    ----------
    opener : callable
        Returns the :class:`RerunObserver` to log to, or a disabled observer when the
        viewer cannot be used (after warning); called once, in the thread.
    warn : callable
        Receives a message when logging fails in the thread (the rest is then dropped).
    """

    enabled = True

    def __init__(self, opener: Callable[[], Observer], warn: Callable[[str], None]) -> None:
        self._opener = opener
        self._warn = warn
        self._queue: queue.SimpleQueue[tuple[str, tuple[Any, ...], dict[str, Any]] | None] = (
            queue.SimpleQueue()
        )
        self._inner: Observer = NULL_OBSERVER
        self._opened = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="rerun-observer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self._inner = self._opener()
        except Exception as exc:  # e.g. rerun failing to start: the command goes on
            self._warn(f"rerun: cannot open the recording ({exc}); continuing without logging")
        finally:
            self._opened.set()
        failed = not self._inner.enabled
        while (call := self._queue.get()) is not None:
            verb, args, kw = call
            if verb == "_flushed":  # flush(): everything before it is logged
                if not failed:
                    self._inner.flush()
                args[0].set()
                continue
            if failed:
                continue
            try:
                getattr(self._inner, verb)(*args, **kw)
            except Exception as exc:  # a bad call must not stop the pipeline; report it once
                self._warn(f"rerun: logging failed ({type(exc).__name__}: {exc}); the rest is not logged")
                failed = True

    def _put(self, verb: str, *args: Any, **kw: Any) -> None:
        if not self._closed:
            self._queue.put((verb, tuple(_owned(a) for a in args), {k: _owned(v) for k, v in kw.items()}))

    @property
    def recording(self) -> Any:
        """The ``rerun.RecordingStream`` once open (None if it could not be), for logging what the
        verbs do not cover; such calls are not ordered with the queued ones."""
        self._opened.wait()
        return getattr(self._inner, "recording", None)

    def step(self, timeline: str, value: int) -> None:
        self._put("step", timeline, value)

    def image(self, path: str, image: np.ndarray, **kw: Any) -> None:
        self._put("image", path, image, **kw)

    def points(self, path: str, xy: np.ndarray, **kw: Any) -> None:
        self._put("points", path, xy, **kw)

    def lines(self, path: str, strips: np.ndarray | Sequence[np.ndarray], **kw: Any) -> None:
        self._put("lines", path, strips, **kw)

    def boxes(self, path: str, mins: np.ndarray, sizes: np.ndarray, **kw: Any) -> None:
        self._put("boxes", path, mins, sizes, **kw)

    def scalar(self, path: str, value: float) -> None:
        self._put("scalar", path, value)

    def series(self, path: str, timeline: str, steps: Sequence[int], values: Sequence[float]) -> None:
        self._put("series", path, timeline, steps, values)

    def bars(self, path: str, values: Sequence[float]) -> None:
        self._put("bars", path, values)

    def text(self, path: str, text: str, **kw: Any) -> None:
        self._put("text", path, text, **kw)

    def flush(self) -> None:
        """Wait for the calls queued so far, then flush the recording."""
        if self._closed:
            return
        done = threading.Event()
        self._queue.put(("_flushed", (done,), {}))
        done.wait()

    def close(self, keep: bool = True) -> None:
        """Wait for the queued calls, then close the recording (see :meth:`RerunObserver.close`)."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        self._thread.join()
        inner = self._inner
        if isinstance(inner, RerunObserver):
            inner.close(keep=keep)
        else:
            inner.close()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close(keep=exc_type is None)

    def __repr__(self) -> str:
        return f"QueuedObserver({self._inner!r})"


def _owned(value: Any) -> Any:
    """``value`` with its arrays copied (a list or tuple of arrays too), so the caller may reuse them."""
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, (list, tuple)) and value and isinstance(value[0], np.ndarray):
        return [np.array(v) for v in value]
    return value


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
    blueprint : rerun.blueprint.Blueprint or callable, optional
        Instead of the default layout; a callable (e.g. ``lambda: stitch_blueprint(names)``)
        is called only when a recording is opened, so that rerun is imported only then.
    warn : callable, optional
        Receives a one-line message when the viewer cannot be started or reached
        (default: a :class:`RerunUnavailableWarning`).
    background : bool
        True (default): a :class:`QueuedObserver`, which imports rerun, opens the
        recording and logs in a background thread; False: a :class:`RerunObserver`
        that does all of it in the caller's thread.

    Returns
    -------
    Observer
        Use it as a context manager, or call ``close()`` when done.

    Raises
    ------
    InvalidParameterError
        When a ``save`` file cannot be created.
    """
    if sink is None:
        return NULL_OBSERVER
    warn = warn or _warn
    if sink.kind == "connect":
        reason = _reachable(*_endpoint(sink.target))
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
    opener = functools.partial(_open_recording, sink, temporary, images, pairs, blueprint, warn)
    return QueuedObserver(opener, warn) if background else opener()


def _open_recording(
    sink: RerunSink,
    temporary: Path | None,
    images: Sequence[str],
    pairs: Sequence[str],
    blueprint: Any,
    warn: Callable[[str], None],
) -> Observer:
    """Import rerun, open the recording stream on ``sink`` with its layout: the work of :func:`open_observer`
    that needs rerun (run in the :class:`QueuedObserver`'s thread by default)."""
    try:
        rr = _import_rerun()
        if blueprint is None:
            layout = default_blueprint(images, pairs)
        else:
            layout = blueprint() if callable(blueprint) else blueprint
        batching = rr.ChunkBatcherConfig(flush_tick=FLUSH_TICK, flush_num_bytes=FLUSH_BYTES)
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(), batcher_config=batching)
        if sink.kind == "save" and temporary is not None:
            rec.save(str(temporary), default_blueprint=layout)
            return RerunObserver(rec, rr, Path(sink.target), temporary, warn)
    except BaseException:
        if temporary is not None:
            with contextlib.suppress(OSError):
                temporary.unlink()
        raise
    if sink.kind == "spawn":
        if _reachable("127.0.0.1", SPAWN_PORT) is not None:  # no viewer there yet
            try:
                rr.spawn(port=SPAWN_PORT, connect=False, executable_path=viewer_executable(), recording=rec)
            except RuntimeError as exc:
                first = str(exc).strip().splitlines()[0]
                warn(f"rerun: cannot spawn a viewer: {first}; continuing without logging")
                return NULL_OBSERVER
            reason = _reachable("127.0.0.1", SPAWN_PORT)
            if reason is not None:
                warn(f"rerun: the spawned viewer does not listen ({reason}); continuing without logging")
                return NULL_OBSERVER
        rec.connect_grpc(f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy", default_blueprint=layout)
    else:
        rec.connect_grpc(sink.target, default_blueprint=layout)
    return RerunObserver(rec, rr, warn=warn)


def _spawn_problem() -> str | None:
    """Why ``spawn`` cannot work here, or None."""
    if _reachable("127.0.0.1", SPAWN_PORT, timeout=0.2) is None:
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
        (after a warning); a :class:`RerunObserver` otherwise.

    Raises
    ------
    InvalidParameterError
        For a spec of another form (the message names the accepted ones).

    Examples
    --------
    >>> import ahfd, numpy as np
    >>> from ahfd.rerun_observer import make_observer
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
