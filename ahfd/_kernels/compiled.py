"""AHFD's kernels compiled ahead of time, so that a process runs them without starting numba.

Starting numba costs every process about 0.45 s before the first kernel runs
(its import, the installation of its implementations, the cache loads of the
kernels): most of what ``ahfd stitch`` spends beyond a ``cv2.Stitcher`` script.
The same kernels compiled into one extension module load in about a millisecond
and need neither numba nor llvmlite at run time.

:func:`kernel` returns a kernel by name. The first process that needs one and
finds no extension module for this build of the kernels compiles it (numba's
``pycc``, then the C compiler; :mod:`.build`), which takes about as long as the
just-in-time compilation it replaces; later processes load it. Where that is
not possible (no C compiler, a numba without ``pycc``), or when the arguments of
a call are not those of :data:`KERNELS`, the kernel runs just in time as before,
with the same results. ``AHFD_KERNELS=jit`` asks for that everywhere.

The extension module lives beside numba's cache (``__pycache__`` of this
package, or ``$XDG_CACHE_HOME/ahfd`` when that is read-only), under a name that
hashes the kernels' sources, :data:`KERNELS` and the versions of Python, NumPy
and numba, so that a change to any of them compiles anew. It is compiled for a
this CPU, as numba compiles its own (the hash includes the CPU's model and
instruction sets, so a cache shared between machines never runs code one of them
lacks); without ``fastmath`` LLVM neither reorders nor fuses float operations, so
its results are those of the just-in-time kernels bit for bit
(``tests/ahfd/test_kernels.py``).

This module imports neither numba nor the kernel modules.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.machinery
import importlib.util
import logging
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

__all__ = ["KERNELS", "Kernel", "compiled_path", "kernel", "prepare"]

_LOG = logging.getLogger("ahfd")
_HERE = Path(__file__).resolve().parent
#: The extension module's name (its ``PyInit_`` function).
MODULE = "ahfd_kernels"

_C2 = "[:, ::1]"
_C1 = "[::1]"


@dataclass(frozen=True)
class Kernel:
    """A kernel of ``ahfd._kernels.<module>`` and the argument types it is compiled for.

    Attributes
    ----------
    module : str
        The module that holds its numba source (``corners``, ``hessian``, ...).
    returns : str
        numba type of the result (``"void"`` when it writes into an argument).
    signatures : tuple of tuple of str
        One tuple of argument types per compiled variant, in numba's notation:
        ``"f4[:, ::1]"`` a C-contiguous 2-D float32 array, ``"f8"`` a float,
        ``"UniTuple(f4[:, ::1], 17)"`` a tuple of 17 such arrays.
    """

    module: str
    returns: str
    signatures: tuple[tuple[str, ...], ...]


#: Every kernel with the argument types its callers pass (``ahfd/corners.py``, ``describe.py``,
#: ``detect.py``, ``hessian.py``, ``match.py``); the loader checks each call's arrays against them.
KERNELS: dict[str, Kernel] = {
    "harris_response": Kernel("corners", "void", (("u1" + _C2, "f8", "f4" + _C2),)),
    "integral_u32": Kernel(
        "hessian",
        "u4" + _C2,
        (("u1" + _C2, "u4" + _C2), ("u2" + _C2, "u4" + _C2)),
    ),
    "hessian_layer": Kernel(
        "hessian",
        "void",
        (("u4" + _C2, "i8", "f8", "b1", "f4" + _C2), ("f8" + _C2, "i8", "f8", "b1", "f4" + _C2)),
    ),
    "layer_extrema": Kernel(
        "hessian",
        f"Tuple((f4{_C1}, f4{_C1}, f4{_C1}, f4{_C1}))",
        (("f4" + _C2, "f4" + _C2, "f4" + _C2, "f4", "i8", "i8", "f8", "f8", "f8"),),
    ),
    "duplicate_losers": Kernel(
        "detect",
        "b1" + _C1,
        (("f4" + _C2, "f4" + _C1, "f4" + _C1, "f8", "f8", "i8" + _C1, "i8"),),
    ),
    "screened_two_nearest": Kernel(
        "match", f"Tuple((f4{_C2}, i8{_C2}))", (("f4" + _C2, "f4" + _C2, "f4" + _C2, "f4" + _C1),)
    ),
    "near_candidates": Kernel("match", "i8" + _C2, (("f8" + _C2, "f8" + _C2, "f8", "i8"),)),
    "best_candidate": Kernel("match", f"Tuple((i8{_C1}, f4{_C1}))", (("f4" + _C2, "f4" + _C2, "i8" + _C2),)),
    "describe_keypoints": Kernel(
        "describe",
        "void",
        (
            (
                f"UniTuple(f4{_C2}, 17)",
                *("f4" + _C1, "f4" + _C1, "f4" + _C2, "f4" + _C1, "i8" + _C1, "f4" + _C1),
                "b1",
                *("f4" + _C1, "i8" + _C2, "f4" + _C1, "f4" + _C1, "f4" + _C2, "i8" + _C2),
                *("f4" + _C2, "f4" + _C2),
            ),
        ),
    ),
}

_DTYPES = {
    "u1": np.uint8,
    "u2": np.uint16,
    "u4": np.uint32,
    "i8": np.int64,
    "f4": np.float32,
    "f8": np.float64,
}


def _array_check(spec: str) -> Callable[[Any], bool] | None:
    """A test that an argument is an array of ``spec`` (None for a scalar spec)."""
    if spec.startswith("UniTuple("):
        inner, count = spec[len("UniTuple(") : -1].rsplit(",", 1)
        item, n = _array_check(inner.strip()), int(count)
        if item is None:
            return None
        check = item
        return lambda v: isinstance(v, tuple) and len(v) == n and all(check(a) for a in v)
    if "[" not in spec:
        return None
    dtype, dims = np.dtype(_DTYPES[spec[:2]]), spec.count(",") + 1  # "f4[:, ::1]": 2-D

    def is_array(v: Any) -> bool:
        return isinstance(v, np.ndarray) and v.dtype == dtype and v.ndim == dims and v.flags.c_contiguous

    return is_array


def _key() -> str:
    """Hash of everything the extension module depends on."""
    import importlib.metadata
    import platform

    h = hashlib.sha256()
    for name in sorted({k.module for k in KERNELS.values()}):
        h.update((_HERE / f"{name}.py").read_bytes())
    h.update(repr(sorted(KERNELS.items())).encode())
    try:
        numba_version = importlib.metadata.version("numba")
    except importlib.metadata.PackageNotFoundError:
        numba_version = "none"
    h.update(f"{sys.version}|{np.__version__}|{numba_version}|{platform.machine()}".encode())
    h.update(_cpu().encode())
    return h.hexdigest()[:16]


def _cpu() -> str:
    """This CPU's model and instruction sets: the module is compiled for them."""
    import platform

    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            first = f.read(16384).split("\n\n", 1)[0]  # the first processor's block
        wanted = ("vendor_id", "model name", "flags", "features", "cpu implementer", "cpu part")
        return "\n".join(line for line in first.splitlines() if line.lower().startswith(wanted))
    except OSError:
        return f"{platform.processor()}|{platform.platform()}"


def _cache_dir() -> Path:
    own = _HERE / "__pycache__"
    try:
        own.mkdir(exist_ok=True)
        if os.access(own, os.W_OK):
            return own
    except OSError:
        pass
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ahfd"


def compiled_path() -> Path:
    """Where this build of the kernels is (or would be) compiled ahead of time."""
    return _cache_dir() / f"kernels-{_key()}{importlib.machinery.EXTENSION_SUFFIXES[0]}"


_lock = threading.Lock()
_module: list[ModuleType | None] = []  # [] before the first look, then [module or None]
_kernels: dict[str, Callable[..., Any]] = {}


def _load(path: Path) -> ModuleType | None:
    spec = importlib.util.spec_from_file_location(MODULE, path)
    if spec is None or spec.loader is None:
        return None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def prepare(retry: bool = False) -> Path | None:
    """The extension module's path, compiled now if it is not there yet (None where it cannot be).

    The first kernel a process needs calls this; call it beforehand to pay the
    compilation at a time of your choosing (an image build, an install script).
    A failure is remembered beside the module (``<path>.failed``, with the error), so that
    later processes do not try again; ``retry`` tries again all the same (``make`` asks
    for it: a build that failed for a passing reason, a full disk or a missing compiler
    since installed, is not left failed for good).
    """
    path = compiled_path()
    failed = path.with_name(path.name + ".failed")
    if path.exists():
        return path
    if failed.exists() and not retry:
        return None
    from .build import build  # imports numba, as the just-in-time kernels would

    # A warning, so that it shows without any logging set up (the first run pauses for it).
    _LOG.warning("ahfd: compiling AHFD's kernels for this machine, once (about 20 s) ...")
    try:
        return build(path, MODULE, _exports())
    except Exception as error:
        failed.write_text(f"{type(error).__name__}: {error}\n", encoding="utf-8")
        raise


def _compiled_module() -> ModuleType | None:
    """The extension module, compiled now if this is the first process to need it (None: jit)."""
    if _module:
        return _module[0]
    module = None
    if os.environ.get("AHFD_KERNELS", "").lower() != "jit":
        try:
            path = prepare()
            module = _load(path) if path is not None else None
        except Exception as error:  # a kernel that runs just in time gives the same results
            _LOG.info("ahfd: no kernels compiled ahead of time (%s); numba compiles them", error)
    _module.append(module)
    return module


def _exports() -> list[tuple[str, str, str]]:
    """(symbol, kernel, signature) of every compiled variant, for :func:`.build.build`."""
    return [
        (f"{name}_{i}", f"{k.module}.{name}", f"{k.returns}({', '.join(args)})")
        for name, k in KERNELS.items()
        for i, args in enumerate(k.signatures)
    ]


def _jit(name: str) -> Callable[..., Any]:
    return getattr(importlib.import_module(f"{__package__}.{KERNELS[name].module}"), name)


def kernel(name: str) -> Callable[..., Any]:
    """Kernel ``name`` of :data:`KERNELS`: compiled ahead of time where its arguments allow.

    The result takes the arguments of the numba kernel of the same name. A call
    whose arrays match none of the kernel's signatures runs the numba kernel.
    """
    with _lock:
        if name in _kernels:
            return _kernels[name]
        module = _compiled_module()
        spec = KERNELS[name]
        if module is None:
            _kernels[name] = _jit(name)
            return _kernels[name]
        variants = []
        for i, args in enumerate(spec.signatures):
            checks = [(j, c) for j, c in enumerate(_array_check(a) for a in args) if c is not None]
            variants.append((getattr(module, f"{name}_{i}"), checks))

        def run(*args: Any) -> Any:
            for compiled, checks in variants:
                if all(check(args[j]) for j, check in checks):
                    return compiled(*args)
            return _jit(name)(*args)

        run.__name__ = run.__qualname__ = name
        run.__doc__ = f"``ahfd._kernels.{spec.module}.{name}``, compiled ahead of time."
        _kernels[name] = run
        return run
