"""The logging process of this interpreter, as seen from the pipeline's side.

:class:`Worker` starts :mod:`infra.rerun_worker` as a separate process (one per
process id, kept for later recordings), writes the pickled messages of every
:class:`infra.rerun_observer.ProcessObserver` to it from a thread and reads its
answers and warnings from another. A forked child forgets its parent's process.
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
import threading
import time
from typing import Any

from . import rerun_worker

__all__ = ["ANSWER_TIMEOUT", "Worker"]

#: still be importing rerun, then encoding a backlog, then waiting for a viewer).
ANSWER_TIMEOUT = 120.0


class Worker:
    """The logging process of this interpreter (one per process id), with its writer and reader threads."""

    _current: Worker | None = None
    _lock = threading.Lock()

    @classmethod
    def get(cls, process: subprocess.Popen[bytes] | None = None) -> Worker:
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
    worker, Worker._current = Worker._current, None
    Worker._lock = threading.Lock()
    if worker is not None:
        worker.forget()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_after_fork)
