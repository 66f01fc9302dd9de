"""The rerun side of the observers: logging calls made on a recording stream, and the process that makes them.

:class:`infra.rerun_observer.ProcessObserver` (what ``--rerun`` opens) hands its calls to
a separate Python process that runs this file, so that importing rerun (about 0.6 s of
Python, which holds the GIL) and encoding the data happen on the other core, beside the
pipeline instead of in its way. The file is run by its path, not as ``infra.rerun_worker``,
so that the process imports numpy and rerun only, not the ``ahfd`` package; it therefore
imports nothing from ``ahfd`` and imports rerun only inside functions (the parent
imports this module too).

Protocol: the parent writes pickled tuples on the process's stdin, in order:

- ``("open", handle, kind, target, temporary, layout)``: open a recording ``handle`` on
  the sink ``kind`` (``save``, ``spawn``, ``connect``), laid out by ``layout`` (a
  description made with :data:`rrb`);
- ``("call", handle, verb, args, kwargs)``: a :class:`RerunLogger` method;
- ``("flush", handle, token)``, ``("close", handle, keep, token)``: answered with
  ``("done", token)`` once done;

and reads pickled ``("warn", handle, message)`` and ``("done", token)`` on its stdout
(rerun's own prints are sent to stderr). At the end of its input (the parent ended) every
recording still open is closed and its temporary file removed: the work it recorded
did not finish.
"""

from __future__ import annotations

import os
import sys

if (
    __name__ == "__main__"
    and sys.path
    and os.path.realpath(sys.path[0]) == os.path.dirname(os.path.realpath(__file__))
):
    # Run by path: this folder is first on sys.path, where infra/io.py would shadow the
    # standard library's modules of those names.
    del sys.path[0]

import contextlib
import functools
import pickle
import shutil
import signal
import socket
import subprocess
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, BinaryIO

import numpy as np

#: Application id of every recording (the viewer groups recordings and blueprints by it).
APPLICATION_ID = "ahfd"
#: The port ``spawn`` starts the viewer on (also the default port of ``connect``).
SPAWN_PORT = 9876
#: How long to wait for a viewer's TCP port before giving up, in seconds.
PROBE_TIMEOUT = 1.0
#: Longest wait for the last data to reach a viewer when closing, in seconds.
FLUSH_TIMEOUT = 5.0
#: Batching of the recording stream: data is encoded and sent every 20 ms (or per 256 KiB)
#: instead of rerun's default 200 ms, which left most of a short command's data to encode
#: while closing.
FLUSH_TICK = 0.02
FLUSH_BYTES = 256 * 1024
#: Series of at most this many values are logged row by row (batched with the other rows),
#: longer ones as one chunk (``rerun.send_columns``).
SHORT_SERIES = 8


# --------------------------------------------------------------------------------------
# Layouts as data.
# --------------------------------------------------------------------------------------


class _Describer:
    """Stands in for ``rerun.blueprint``: ``rrb.Horizontal(a, b, column_shares=[3, 1])`` gives a
    plain description (dicts, lists, strings) that :func:`build_layout` turns into the real
    blueprint where rerun is imported, so that a layout costs no rerun import to describe and
    can be sent to the logging process."""

    def __getattr__(self, name: str) -> Callable[..., dict[str, Any]]:
        if name.startswith("_"):
            raise AttributeError(name)
        return functools.partial(_describe, name)

    def __repr__(self) -> str:
        return "rrb (describes rerun.blueprint calls)"


def _describe(call: str, /, *args: Any, **kwargs: Any) -> dict[str, Any]:
    return {"rrb": call, "args": list(args), "kwargs": kwargs}


#: Use as ``rerun.blueprint`` in layout functions (``from infra.rerun_observer import rrb``).
rrb = _Describer()


def build_layout(layout: Any, module: ModuleType | None = None) -> Any:
    """The rerun blueprint object a :data:`rrb` description stands for.

    Parameters
    ----------
    layout : description, or anything else (returned as it is, e.g. a real blueprint)
    module : module, optional
        ``rerun.blueprint`` (imported when not given).

    Returns
    -------
    rerun.blueprint.Blueprint (or whatever the description's outermost call makes)
    """
    if module is None:
        import rerun.blueprint as module
    if isinstance(layout, dict) and "rrb" in layout:
        args = [build_layout(a, module) for a in layout["args"]]
        kwargs = {k: build_layout(v, module) for k, v in layout["kwargs"].items()}
        return getattr(module, layout["rrb"])(*args, **kwargs)
    if isinstance(layout, (list, tuple)):
        return type(layout)(build_layout(v, module) for v in layout)
    return layout


# --------------------------------------------------------------------------------------
# Viewers.
# --------------------------------------------------------------------------------------


def reachable(host: str, port: int, timeout: float = PROBE_TIMEOUT) -> str | None:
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


# --------------------------------------------------------------------------------------
# Logging.
# --------------------------------------------------------------------------------------


class RerunLogger:
    """The observer verbs made on a rerun recording stream.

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
    warn : callable
        Receives a message when data cannot be delivered.
    """

    def __init__(
        self,
        recording: Any,
        rr: ModuleType,
        warn: Callable[[str], None],
        path: Path | None = None,
        temporary: Path | None = None,
    ) -> None:
        self.recording = recording
        self._rr = rr
        self._warn = warn
        self._path = path
        self._temporary = temporary
        self._closed = False
        self._scaled: set[str] = set()  # entities that got a pixel-size transform
        self._times: dict[str, int] = {}  # the time step() set, per timeline

    def step(self, timeline: str, value: int) -> None:
        self._times[timeline] = int(value)
        self.recording.set_time(timeline, sequence=int(value))

    def _scale(self, path: str, pixel_size: float) -> None:
        if pixel_size != 1 or path in self._scaled:  # rerun pixel (i, j) spans [i, i + 1] before the scale
            self._scaled.add(path)
            self.recording.log(path, self._rr.Transform3D(scale=[pixel_size, pixel_size, 1.0]))

    def image(
        self,
        path: str,
        image: np.ndarray,
        *,
        pixel_size: float = 1,
        opacity: float | None = None,
        draw_order: float | None = None,
    ) -> None:
        """A raw uint8 image: (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA."""
        model = "L" if image.ndim == 2 else {1: "L", 3: "BGR", 4: "BGRA"}[image.shape[2]]
        self._scale(path, pixel_size)
        h, w = image.shape[:2]
        raw = self._rr.Image(  # from bytes: a third of the time of rerun's checks of an array
            bytes=np.ascontiguousarray(image, np.uint8).tobytes(),
            width=w,
            height=h,
            color_model=model,
            datatype="u8",
            opacity=opacity,
            draw_order=draw_order,
        )
        self.recording.log(path, raw)

    def encoded_image(
        self,
        path: str,
        contents: bytes,
        media_type: str,
        *,
        pixel_size: float = 1,
        opacity: float | None = None,
        draw_order: float | None = None,
    ) -> None:
        """An encoded image (e.g. ``image/jpeg``) of ``contents``."""
        self._scale(path, pixel_size)
        encoded = self._rr.EncodedImage(
            contents=contents, media_type=media_type, opacity=opacity, draw_order=draw_order
        )
        self.recording.log(path, encoded)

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
        self.recording.log(path, points)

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
        self.recording.log(path, self._rr.LineStrips2D(shifted, colors=colors, radii=radii, labels=labels))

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
        self.recording.log(path, self._rr.Boxes2D(mins=corner, sizes=extent, colors=colors, radii=radii))

    def scalar(self, path: str, value: float) -> None:
        self.recording.log(path, self._rr.Scalars(float(value)))

    def series(self, path: str, timeline: str, steps: Sequence[int], values: Sequence[float]) -> None:
        rr = self._rr
        if len(steps) > SHORT_SERIES:  # one chunk
            index = rr.TimeColumn(timeline, sequence=np.asarray(steps, np.int64))
            column = rr.Scalars.columns(scalars=np.asarray(values, np.float64))
            rr.send_columns(path, indexes=[index], columns=column, recording=self.recording)
            return
        for step, value in zip(steps, values, strict=True):  # batched rows: 4x faster than a chunk each
            self.recording.set_time(timeline, sequence=int(step))
            self.recording.log(path, rr.Scalars(float(value)))
        if timeline in self._times:  # back to the time of step()
            self.recording.set_time(timeline, sequence=self._times[timeline])
        else:
            self.recording.disable_timeline(timeline)

    def bars(self, path: str, values: Sequence[float]) -> None:
        self.recording.log(path, self._rr.BarChart(np.asarray(values, np.float64)))

    def text(self, path: str, text: str, *, markdown: bool = True) -> None:
        media = self._rr.MediaType.MARKDOWN if markdown else self._rr.MediaType.TEXT
        self.recording.log(path, self._rr.TextDocument(text, media_type=media))

    def flush(self) -> None:
        try:
            self.recording.flush(timeout_sec=FLUSH_TIMEOUT)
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
            self.recording.flush(timeout_sec=FLUSH_TIMEOUT)
        except RuntimeError as exc:  # a viewer that went away
            self._warn(f"rerun: the last data did not reach the viewer ({exc})")
        self.recording.disconnect()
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


def open_recording(
    kind: str, target: str, temporary: str | None, layout: Any, warn: Callable[[str], None]
) -> RerunLogger | None:
    """Import rerun and open a recording stream on a sink, with its layout.

    Parameters
    ----------
    kind : {"save", "spawn", "connect"}
    target : str
        The ``.rrd`` path of ``save``, the gRPC URL of ``connect``.
    temporary : str, optional
        For ``save``: the file to stream into (renamed to ``target`` when closed); removed
        when the recording cannot be opened.
    layout : description (:data:`rrb`) or rerun blueprint
    warn : callable
        Receives a one-line message when the viewer cannot be started.

    Returns
    -------
    RerunLogger or None
        None (after a warning) when a viewer cannot be spawned.
    """
    try:
        import rerun as rr

        blueprint = build_layout(layout)
        batching = rr.ChunkBatcherConfig(flush_tick=FLUSH_TICK, flush_num_bytes=FLUSH_BYTES)
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(), batcher_config=batching)
        if kind == "save" and temporary is not None:
            rec.save(temporary, default_blueprint=blueprint)
            return RerunLogger(rec, rr, warn, Path(target), Path(temporary))
    except BaseException:
        if temporary is not None:
            with contextlib.suppress(OSError):
                os.unlink(temporary)
        raise
    if kind == "spawn":
        if reachable("127.0.0.1", SPAWN_PORT) is not None:  # no viewer there yet
            try:
                rr.spawn(port=SPAWN_PORT, connect=False, executable_path=viewer_executable(), recording=rec)
            except RuntimeError as exc:
                first = str(exc).strip().splitlines()[0]
                warn(f"rerun: cannot spawn a viewer: {first}; continuing without logging")
                return None
            reason = reachable("127.0.0.1", SPAWN_PORT)
            if reason is not None:
                warn(f"rerun: the spawned viewer does not listen ({reason}); continuing without logging")
                return None
        rec.connect_grpc(f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy", default_blueprint=blueprint)
    else:
        rec.connect_grpc(target, default_blueprint=blueprint)
    return RerunLogger(rec, rr, warn)


# --------------------------------------------------------------------------------------
# The process.
# --------------------------------------------------------------------------------------


def launch(path: str | None = None) -> subprocess.Popen[bytes]:
    """Start a logging process running this file (or ``path``, this file found without importing
    ``ahfd``), its stdin and stdout piped to the caller."""
    script = path or os.path.abspath(__file__)
    return subprocess.Popen([sys.executable, script], stdin=subprocess.PIPE, stdout=subprocess.PIPE)


def serve(inbox: BinaryIO, outbox: BinaryIO, unavailable: str | None = None) -> None:
    """Carry out the parent's messages (see the module's docstring) until its input ends.

    ``unavailable``: why rerun cannot be used here (its import failed); every recording is then
    refused with that reason, and flushes and closes are still answered.
    """

    def reply(*message: Any) -> None:
        with contextlib.suppress(OSError):  # the parent went away: nobody to tell
            pickle.dump(message, outbox, protocol=pickle.HIGHEST_PROTOCOL)
            outbox.flush()

    session = _Session(reply, unavailable)
    try:
        while True:
            try:
                message = pickle.load(inbox)
            except (EOFError, OSError, pickle.UnpicklingError):  # the parent ended (or was killed mid-write)
                break
            _carry_out(session, message)
    finally:
        for handle, logger in session.loggers.items():  # the parent ended without closing these
            if logger is not None:
                with contextlib.suppress(Exception):
                    logger.recording.disconnect()
            if handle in session.temporaries:
                with contextlib.suppress(OSError):
                    os.unlink(session.temporaries[handle])


class _Session:
    """What :func:`serve` keeps between messages: the open recordings, by handle."""

    def __init__(self, reply: Callable[..., None], unavailable: str | None) -> None:
        self.reply = reply
        self.unavailable = unavailable
        self.loggers: dict[int, RerunLogger | None] = {}  # None: could not open
        self.temporaries: dict[int, str] = {}
        self.failed: set[int] = set()  # a call failed: the rest are dropped, the recording is kept

    def warner(self, handle: int) -> Callable[[str], None]:
        return lambda message: self.reply("warn", handle, message)


def _carry_out(session: _Session, message: tuple[Any, ...]) -> None:
    """One message of :func:`serve`: ``(op, handle, *arguments)``, carried out by ``_OPS[op]``."""
    op, handle = message[0], message[1]
    carry_out = _OPS.get(op)
    if carry_out is None:
        return
    try:
        carry_out(session, handle, *message[2:])
    except Exception as exc:  # a bad call must not stop the pipeline; report it once
        session.failed.add(handle)
        session.reply(
            "warn", handle, f"rerun: logging failed ({type(exc).__name__}: {exc}); the rest is not logged"
        )
        if op in ("flush", "close"):
            session.reply("done", message[-1])


def _open(session: _Session, handle: int, kind: str, target: str, temporary: str | None, layout: Any) -> None:
    if temporary is not None:
        session.temporaries[handle] = temporary
    try:
        if session.unavailable is not None:
            raise RuntimeError(session.unavailable)
        session.loggers[handle] = open_recording(kind, target, temporary, layout, session.warner(handle))
    except Exception as exc:  # e.g. rerun failing to start: the command goes on
        session.loggers[handle] = None
        session.reply("warn", handle, f"rerun: cannot open the recording ({exc}); continuing without logging")


def _call(session: _Session, handle: int, verb: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> None:
    logger = session.loggers.get(handle)
    if logger is not None and handle not in session.failed:
        getattr(logger, verb)(*args, **kwargs)


def _flush(session: _Session, handle: int, token: int) -> None:
    logger = session.loggers.get(handle)
    if logger is not None:
        logger.flush()
    session.reply("done", token)


def _close(session: _Session, handle: int, keep: bool, token: int) -> None:
    logger = session.loggers.pop(handle, None)
    temporary = session.temporaries.pop(handle, None)
    session.failed.discard(handle)
    try:
        if logger is not None:
            logger.close(keep=keep)
        elif temporary is not None:  # never opened: nothing to keep
            with contextlib.suppress(FileNotFoundError):
                os.unlink(temporary)
    except OSError as exc:  # e.g. the target is a folder, or open elsewhere (Windows)
        if temporary is not None:
            with contextlib.suppress(OSError):
                os.unlink(temporary)
        session.reply("warn", handle, f"rerun: could not move the recording into place ({exc})")
    session.reply("done", token)


#: The messages of the parent, by op (see the module's docstring).
_OPS: dict[str, Callable[..., None]] = {"open": _open, "call": _call, "flush": _flush, "close": _close}


def main() -> None:
    # Replies go on a private copy of stdout; anything else printed (rerun's own messages) goes to stderr.
    outbox = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    if sys.stderr is not None:
        os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    # Ctrl-C is the parent's to handle: this process ends when the parent's input ends.
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    # rerun first, before the parent asks for anything: started early (cli.prestart), the import runs beside
    # the parent's own imports.
    unavailable = None
    try:
        import rerun.blueprint  # noqa: F401
    except Exception as exc:
        unavailable = f"rerun cannot be imported: {type(exc).__name__}: {exc}"
    serve(sys.stdin.buffer, outbox, unavailable)
    # Every recording is closed (or discarded) by now: skip rerun's shutdown (about 0.25 s), which
    # the parent would otherwise wait for as it exits.
    outbox.close()
    if sys.stderr is not None:
        sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
