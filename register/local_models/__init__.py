"""The local models, one module each: the table :data:`LOCAL_MODELS` is what this package holds.

A local model (:class:`register.warp.LocalWarp`) adds a displacement field on top of the
global model. Every module of this package defines one and names it ``MODEL``; the table
is built from the modules found here, so a new local model is one new module (and its
tests): ``RegisterConfig.local_model``, ``--local-model`` and ``transform.json``'s
``local.kind`` read the table.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Iterable

from ..warp import LocalWarp

__all__ = ["LOCAL_MODELS", "discover"]


def discover(package: str, paths: Iterable[str]) -> dict[str, type[LocalWarp]]:
    """``{kind: class}`` of the ``MODEL`` of each module of ``package`` (at ``paths``), by module name.

    A module without ``MODEL`` is a helper and is skipped; two models of one ``kind``
    are an error, not a silent choice.
    """
    found: dict[str, type[LocalWarp]] = {}
    for info in sorted(pkgutil.iter_modules(list(paths)), key=lambda m: m.name):
        model = getattr(importlib.import_module(f"{package}.{info.name}"), "MODEL", None)
        if model is None:
            continue
        if model.kind in found:
            raise ImportError(f"{package}.{info.name}: a local model of kind {model.kind!r} exists already")
        found[model.kind] = model
    return found


#: The local models by ``kind``; the default is ``RegisterConfig.local_model``.
LOCAL_MODELS: dict[str, type[LocalWarp]] = discover(__name__, __path__)
