"""Compile AHFD's kernels ahead of time into one extension module (numba's ``pycc``).

:mod:`.compiled` passes each signature of its table as one export: a function
``<name>_<i>`` of the module. The module is written beside its final path and renamed into
place, so a process never loads a half-written file, and processes that build
at the same time each leave a whole one.

``ahfd._kernels.compiled.prepare()`` compiles it now rather than in the first
process that needs a kernel.
"""

from __future__ import annotations

import importlib
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterable
from pathlib import Path

__all__ = ["build"]


def build(path: Path, module: str, exports: Iterable[tuple[str, str, str]]) -> Path:
    """Compile the extension module ``module`` at ``path``.

    Parameters
    ----------
    path : Path
        Where the module goes (its name ends with an extension suffix).
    module : str
        The module's name, for its ``PyInit_`` function.
    exports : iterable of (str, str, str)
        (symbol, kernel, signature): the numba kernel ``kernel`` of this package
        (``"corners.harris_response"``) compiled for ``signature`` (numba's
        notation, ``"void(u1[:, ::1], f8, f4[:, ::1])"``) as function ``symbol``.

    Raises whatever numba or the C compiler raises when it cannot (the caller
    then runs the kernels just in time).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc is pending deprecation, with no replacement yet
        import numba.pycc.compiler as pycc_compiler
        from numba.pycc import CC

    class _GilFreeFlags(pycc_compiler.Flags):
        # The wrappers release the GIL as ``nogil=True`` makes numba's own do: the pool's
        # threads run the kernels side by side.
        def __init__(self, *args: object, **kwargs: object) -> None:
            super().__init__(*args, **kwargs)
            self.release_gil = True  # type: ignore[assignment]

    path.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=".kernels-", dir=path.parent))
    saved = pycc_compiler.Flags
    try:
        cc = CC(module)
        cc.output_dir = str(work)
        cc.output_file = path.name
        cc.target_cpu = "host"  # vectorised for this CPU, whose features are in the path's hash
        for symbol, kernel, signature in exports:
            where, name = kernel.rsplit(".", 1)
            cc.export(symbol, signature)(
                getattr(importlib.import_module(f"{__package__}.{where}"), name).py_func
            )
        pycc_compiler.Flags = _GilFreeFlags  # type: ignore[misc]
        cc.compile()
        os.replace(work / path.name, path)
        # Earlier builds for this interpreter (another Python's are left to it).
        suffix = path.name.split(".", 1)[-1]
        earlier = [*path.parent.glob(f"kernels-*.{suffix}"), *path.parent.glob(f"kernels-*.{suffix}.failed")]
        for old in earlier:
            if old.name != path.name:
                old.unlink(missing_ok=True)
    finally:
        pycc_compiler.Flags = saved  # type: ignore[misc]
        shutil.rmtree(work, ignore_errors=True)
    return path
