"""The local refinement's choices: the local models, cross-validation, consistency.

Scenes that are not planar (terrain and buildings seen from two viewpoints, curved
tissue) leave a smooth residual field that no 3x3 model removes. A local model
(:class:`register.warp.LocalWarp`) adds a displacement field on top of the global
model; :data:`register.local_models.LOCAL_MODELS` lists them, one module each. The
pure functions here choose it by cross-validation (:func:`cross_validate`,
:func:`local_wins`) and filter correspondences by their neighbours
(:func:`consistent`); the pipeline stage that re-matches densely around the global
model is :func:`register.local_stage.refine_local`. ``docs/register.md`` gives the reasons
and the measured numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ahfd.parallel import pmap, single_threaded_blas

from .errors import RegisterError
from .local_models import LOCAL_MODELS
from .warp import LocalWarp

__all__ = [
    "LOCAL_MODELS",
    "LocalFit",
    "best_smoothing",
    "consistent",
    "cross_validate",
    "local_from_dict",
    "local_wins",
]


def local_from_dict(payload: Mapping[str, Any], matrix: np.ndarray) -> LocalWarp:
    """The local model of a ``transform.json``'s ``local`` entry, on top of its ``matrix``.

    Raises
    ------
    RegisterError
        When ``kind`` names no entry of :data:`LOCAL_MODELS`.
    """
    kind = payload.get("kind")
    if kind not in LOCAL_MODELS:
        raise RegisterError(f"local model kind={kind!r} is unknown; give one of {', '.join(LOCAL_MODELS)}")
    return LOCAL_MODELS[kind].from_dict(payload, matrix)


def cross_validate(
    q: np.ndarray,
    r: np.ndarray,
    smoothings: Sequence[float],
    folds: int,
    scale: float,
    cell: float | None,
    model: str,
    seed: int = 0,
) -> tuple[float, dict[float, float]]:
    """Held-out median residual of the global model alone and of the local model per smoothing.

    The correspondences are split into ``folds`` random folds (seeded); each fold is
    predicted by the local model ``model`` (a kind of :data:`LOCAL_MODELS`) fitted to the others.

    Parameters
    ----------
    q, r : (N, 2)
        Fixed-frame points and their residual displacements under the global model (pixels).

    Returns
    -------
    global_px : float
        Median |r| (what the global model leaves).
    local_px : dict
        Smoothing -> median held-out |r - f(q)|.
    """
    cls = LOCAL_MODELS[model]
    q, r = np.asarray(q, np.float64), np.asarray(r, np.float64)
    global_px = float(np.median(np.linalg.norm(r, axis=1))) if len(r) else float("nan")
    fold = np.random.default_rng(seed).permutation(len(q)) % folds
    held = {float(s): np.zeros(len(q)) for s in smoothings}

    def predict(f: int) -> list[np.ndarray]:
        train, test = fold != f, fold == f
        return _fit_predict(cls, q[train], r[train], q[test], tuple(held), scale, cell)

    # The folds are independent (numpy releases the GIL in the solves): over the shared pool.
    with single_threaded_blas():  # small dense solves: BLAS threads only spin (register.pipeline)
        predicted = pmap(predict, range(folds))
    for f, fold_predicted in enumerate(predicted):
        test = fold == f
        for s, p in zip(held, fold_predicted, strict=True):
            held[s][test] = np.linalg.norm(r[test] - p, axis=1)
    return global_px, {s: float(np.median(v)) for s, v in held.items()}


def _fit_predict(
    cls: type[LocalWarp],
    q: np.ndarray,
    r: np.ndarray,
    at: np.ndarray,
    smoothings: tuple[float, ...],
    scale: float,
    cell: float | None,
) -> list[np.ndarray]:
    """The displacement at ``at`` of the model fitted to ``(q, r)`` with each smoothing; through
    the model's own ``fit_predict`` when it shares work between smoothings (the spline does)."""
    shared = getattr(cls, "fit_predict", None)
    if shared is not None:
        return list(shared(q, r, at, smoothings, scale, cell))
    return [cls.fit(np.eye(3), q, r, s, scale, cell).displacement(at) for s in smoothings]


def best_smoothing(held_out: dict[float, float]) -> float:
    """The smoothing of the smallest finite held-out error (the first one when none is finite)."""
    return min(held_out, key=lambda s: held_out[s] if math.isfinite(held_out[s]) else math.inf)


def local_wins(global_px: float, local_px: dict[float, float], relative: float, absolute: float) -> bool:
    """Whether the best held-out local-model error beats the global model's by both margins."""
    values = [v for v in local_px.values() if math.isfinite(v)]
    if not values or not math.isfinite(global_px):
        return False
    best = min(values)
    return best <= (1.0 - relative) * global_px and global_px - best >= absolute


def consistent(
    src: np.ndarray, vectors: np.ndarray, neighbours: int, tolerance: float, rounds: int = 2
) -> np.ndarray:
    """Correspondences whose residual vector agrees with their neighbours'.

    A match is kept when its vector is within ``tolerance`` of the median vector of its
    ``neighbours`` nearest kept matches (by position ``src``), in ``rounds`` passes: a smooth
    field has locally similar vectors; a wrong match stands out from its neighbours.

    Parameters
    ----------
    src : (N, 2)
    vectors : (N, 2)
    neighbours : int
    tolerance : float
        Same unit as ``vectors``.

    Returns
    -------
    (N,) bool
    """
    keep = np.ones(len(src), bool)
    for _ in range(rounds):
        idx = np.flatnonzero(keep)
        if len(idx) <= neighbours:
            return keep
        _, nn = cKDTree(src[idx]).query(src, k=neighbours + 1)
        near = idx[nn]
        own = near == np.arange(len(src))[:, None]
        keep = np.linalg.norm(vectors - _median_of_others(vectors[near], own), axis=1) < tolerance
    return keep


def _median_of_others(v: np.ndarray, own: np.ndarray) -> np.ndarray:
    """Per row, the median of ``v`` (N, K, 2) over the K neighbours that are not the point itself
    (``own``, (N, K) bool, at most one per row), as ``np.nanmedian`` with those set to NaN gives
    it (the mean of the two middle values for an even count), by one sort of all rows."""
    v = np.where(own[..., None], np.nan, v)
    ordered = np.sort(v, axis=1)  # NaN last
    n = v.shape[1] - np.count_nonzero(own, axis=1)
    rows = np.arange(len(v))
    low, high = ordered[rows, (n - 1) // 2], ordered[rows, n // 2]
    return np.where((n % 2 == 1)[:, None], low, (low + high) / 2)


@dataclass(frozen=True, eq=False)
class LocalFit:
    """What the local stage decided, for the report.

    Attributes
    ----------
    warp : LocalWarp or None
        The local model (:class:`register.warp.LocalWarp`), or None when the global model stays.
    reason : str
        Why (e.g. ``"held-out 1.86 -> 1.51 px"``, ``"global model explains the inliers"``).
    global_px, local_px : float
        Held-out median residual of the inliers under the global model and the best
        local model (NaN when not measured).
    correspondences : int
        Dense correspondences the local model was fitted to (0 when none).
    """

    warp: LocalWarp | None
    reason: str
    global_px: float = float("nan")
    local_px: float = float("nan")
    correspondences: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "used": self.warp is not None,
            "reason": self.reason,
            "heldout_global_px": self.global_px,
            "heldout_local_px": self.local_px,
            "correspondences": self.correspondences,
            "smoothing": None if self.warp is None else self.warp.smoothing,
        }
