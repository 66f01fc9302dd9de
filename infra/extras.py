"""Optional dependencies: one check, one message naming the ``pip install`` to run."""

from __future__ import annotations

import importlib.util

from .errors import MissingExtraError

__all__ = ["EXTRAS", "require"]

#: Extra -> the modules it brings (what :func:`require` looks for).
EXTRAS = {
    "rerun": ("rerun",),
    "batch": ("distributed",),
    "bench": ("matplotlib",),
    "tiff": ("imagecodecs",),
    "geo": ("rasterio",),
}


def require(extra: str, feature: str) -> None:
    """Raise :class:`MissingExtraError` unless every module of ``extra`` can be imported.

    Looks the modules up without importing them (cheap, no side effects).

    Parameters
    ----------
    extra : str
        A key of :data:`EXTRAS`.
    feature : str
        What the user asked for, as typed (``"--rerun"``, ``"--workers 2"``, ``"ahfd bench"``).
    """
    missing = [m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None]
    if missing:
        raise MissingExtraError(
            f"{feature} needs {', '.join(missing)}, which is not installed: pip install 'ahfd[{extra}]'"
        )
