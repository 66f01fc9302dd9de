"""numba for AHFD's kernels, started once per process without its BLAS probe.

The first compilation or cache load in a process makes numba install its whole
library of implementations. One module of it (``numba.np.arraymath``) checks on
import that SciPy's BLAS is there by importing ``scipy.linalg``: measured here
0.15 s of the 0.32 s that the first kernel took to load, for a library none of
AHFD's kernels calls. :func:`start` lets numba start with ``scipy.linalg``
hidden from that one check (from this thread only: other threads import as
usual), then sets what the check would have found, so that numba's own linear
algebra still imports ``scipy.linalg`` when something compiles with it.

Kernel modules import :data:`njit` from here, so that importing one starts numba.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
from typing import Any

from numba import njit
from numba.core.compiler_lock import global_compiler_lock

__all__ = ["njit", "start"]


class _HideScipyLinalg:
    """Import finder: ``scipy.linalg`` is not found by the thread that created it."""

    def __init__(self) -> None:
        self.thread = threading.get_ident()

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> None:
        hidden = name == "scipy.linalg" or name.startswith("scipy.linalg.")
        if hidden and threading.get_ident() == self.thread:
            raise ModuleNotFoundError(f"{name} is not needed while numba starts", name=name)
        return None


def start() -> None:
    """Install numba's implementations now (once per process; later calls return at once)."""
    from numba.core.registry import cpu_target

    with global_compiler_lock:
        if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
            return  # numba has started, or the check costs nothing: let numba do as it does
        hide = _HideScipyLinalg()
        # New lists rather than an insertion and a removal: an import running in another
        # thread keeps iterating the list it started with.
        sys.meta_path = [hide, *sys.meta_path]
        try:
            cpu_target.target_context.refresh()
            started = True
        except Exception:  # a numba that needs scipy.linalg to start, or starts otherwise: its own way
            started = False
        finally:
            sys.meta_path = [f for f in sys.meta_path if f is not hide]
        if not started:
            cpu_target.target_context.refresh()
            return
        arraymath = sys.modules.get("numba.np.arraymath")
        if arraymath is not None and hasattr(arraymath, "_HAVE_BLAS"):
            # What the check finds when SciPy is installed, without importing scipy.linalg.
            setattr(arraymath, "_HAVE_BLAS", importlib.util.find_spec("scipy") is not None)  # noqa: B010


start()
