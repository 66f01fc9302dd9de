"""The local stage: a local model on top of the global transform, where cross-validation of the
inliers asks for one, fitted to dense matches found around it (``docs/register.md``, step 10).

Transforms map moving to fixed pixels; the correspondences are full-resolution pixels.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

import ahfd
from ahfd.config import AHFDConfig
from ahfd.types import Features
from infra.timing import Timer

from .config import RegisterConfig
from .evaluate import Inliers
from .geometry import resize_matrix, transform_points
from .guided import pairs_near
from .local import LOCAL_MODELS, LocalFit, best_smoothing, consistent, cross_validate, local_wins
from .models import residuals
from .prepare import Prepared, View, represent
from .search import Candidate, Method

__all__ = [
    "SURFACE_SHARE",
    "Followed",
    "dense_config",
    "dense_matches",
    "fit_local",
    "local_stage",
    "refine_local",
    "second_surface",
]

#: Where the dense re-matching runs for a transform that no representation's features located
#: (phase correlation, mask moments): the polarity-free ridge map.
_DENSE_FALLBACK = "ridge"
#: Least share of the winner's matches, and of those that agree with its rival alone, that a
#: local model must map as well for the two to be surfaces of one scene (:func:`second_surface`).
#: Two surfaces give nearly all (a scene's relief: 140 of 140 and 84 of 85); of two
#: alternatives, such as a repeated pattern, a mapping that follows one maps few of the other's.
SURFACE_SHARE = 0.9


def local_stage(
    pf: Prepared,
    pm: Prepared,
    best: Candidate | None,
    inliers: Inliers,
    status: str,
    config: RegisterConfig,
    timer: Timer,
) -> LocalFit | None:
    """:func:`refine_local` when it applies: a local model is wanted
    (:attr:`~register.config.RegisterConfig.wants_local`) on a result that
    did not fail, found by features; under ``"auto"``, behind the gate. None when not tried; a
    LocalFit without a warp, and its reason, when ``"auto"`` leaves a ``low_confidence``
    result global.

    A local model is fitted to matches found around the global transform, so they cannot
    tell whether that transform is right: on one in doubt, the spline would only make it look
    better aligned where it may be wrong.
    """
    if (
        status == "failed"
        or best is None
        or best.method is Method.MUTUAL_INFORMATION
        or not config.wants_local
    ):
        return None
    if config.local == "auto" and status != "ok":
        return LocalFit(None, f"the global result is {status}: no local model on top of a transform in doubt")
    return fit_local(pf, pm, best, inliers, config, timer, gated=config.local == "auto")


def fit_local(
    pf: Prepared,
    pm: Prepared,
    best: Candidate,
    inliers: Inliers,
    config: RegisterConfig,
    timer: Timer,
    *,
    gated: bool,
) -> LocalFit:
    """:func:`refine_local` on ``best``'s inliers, re-matched on its representation (the ridge
    map for a transform that no representation's features located); ``gated``: behind the
    cross-validation gate."""
    representation = best.representation if best.representation is not None else _DENSE_FALLBACK
    with timer("local"):
        return refine_local(
            pf, pm, representation, inliers.matrix, inliers.moving_xy, inliers.fixed_xy, config, gated=gated
        )


@dataclass(frozen=True)
class Followed:
    """What a local model follows of the ratio-test matches of a winner and of its rival
    (:func:`second_surface`); a match agrees within 2 ``ransac_threshold``.

    Attributes
    ----------
    winner, winner_mapped : int
        The matches that agree with the winner, and how many of them the local model maps as well.
    own, own_mapped : int
        The matches that agree with the rival and not with the winner (the rival's own), and
        how many of them the local model maps.
    """

    winner: int
    winner_mapped: int
    own: int
    own_mapped: int

    def both(self, least: int) -> bool:
        """Whether the local model follows both transforms: :data:`SURFACE_SHARE` of each set,
        with at least ``least`` matches of the rival's own."""
        return (
            self.own >= least
            and self.own_mapped >= SURFACE_SHARE * self.own
            and self.winner_mapped >= SURFACE_SHARE * self.winner
        )


def second_surface(
    views: Sequence[View],
    best: Candidate,
    rivals: Sequence[Candidate],
    local: LocalFit,
    fixed: Prepared,
    moving: Prepared,
    config: RegisterConfig,
) -> tuple[Followed, ...]:
    """What the local model on top of ``best`` follows of the matches of ``best`` and of each rival.

    A scene with relief (a building above the ground, a canopy above the soil) gives two
    homographies that are each almost as well supported: the rival is then not an alternative
    to the winner but its second surface, which the local model on top of the winner follows
    too (``docs/register.md``, step 10). When it maps :data:`SURFACE_SHARE` of the winner's
    matches and of the rival's own (:meth:`Followed.both`), the rival is no reason for doubt.

    Parameters
    ----------
    views : sequence of View
        The search's representations; their matches are at matching resolution.
    best : Candidate
        The winner, moving -> fixed, matching resolution.
    rivals : sequence of Candidate
        Its rivals (:func:`register.evaluate.rivals`), likewise.
    local : LocalFit
        The local model on top of ``best`` (full resolution); without a warp, nothing is mapped.
    fixed, moving : Prepared

    Returns
    -------
    tuple of Followed
        One per rival, in their order.
    """
    radius = 2 * config.ransac_threshold
    to_moving = np.linalg.inv(resize_matrix(moving.scale))
    counts = np.zeros((len(rivals), 4), np.int64)  # winner, winner mapped, own, own mapped
    for view in views:
        src, dst = view.putative()
        winner = residuals(best.matrix, src, dst) <= radius
        mapped = np.zeros(len(src), bool)
        if local.warp is not None and len(src):
            q = transform_points(
                resize_matrix(fixed.scale), local.warp.map_points(transform_points(to_moving, src))
            )
            mapped = np.linalg.norm(q - dst, axis=1) <= radius
        for row, rival in zip(counts, rivals, strict=True):
            own = (residuals(rival.matrix, src, dst) <= radius) & ~winner
            row += [winner.sum(), (winner & mapped).sum(), own.sum(), (own & mapped).sum()]
    return tuple(Followed(*(int(c) for c in row)) for row in counts)


def refine_local(
    fixed: Prepared,
    moving: Prepared,
    representation: str,
    matrix: np.ndarray,
    src: np.ndarray,
    dst: np.ndarray,
    config: RegisterConfig,
    *,
    gated: bool,
) -> LocalFit:
    """The local model ``config.local_model`` on top of ``matrix``; ``gated``: only when
    cross-validation on the inliers asks for one.

    1. Gate (``gated``): K-fold cross-validation of the inliers' residuals under
       ``matrix``; the local model is used only when its held-out median beats the global
       model's by both margins of :class:`~register.config.LocalConfig` (planar scenes keep
       the global model).
    2. Dense re-matching (:func:`dense_matches`): the inliers cover the scene's texture, not
       all of it, and a local model is wrong far from its data.
    3. The final smoothing is chosen by cross-validation on the dense matches.

    Parameters
    ----------
    fixed, moving : Prepared
    representation : str
        Name in :data:`register.represent.REPRESENTATIONS` to re-detect on.
    matrix : (3, 3)
        The global model, moving -> fixed, full resolution.
    src, dst : (N, 2)
        Inlier correspondences (moving, fixed), full resolution.

    Returns
    -------
    LocalFit
    """
    opts = config.local_options
    kind = config.local_model.replace("_", " ")  # the model's name in the reasons
    if len(src) < 5 * opts.folds:
        return LocalFit(None, f"{len(src)} inliers, fewer than {5 * opts.folds} to cross-validate a {kind}")
    scale = math.hypot(*fixed.size) / 100.0
    cell = 100.0 / opts.cells
    q = transform_points(matrix, src)
    global_px, local_px = cross_validate(
        q, dst - q, opts.smoothings, opts.folds, scale, cell, config.local_model, config.seed
    )
    guide = best_smoothing(local_px)
    best_px = local_px[guide]
    if gated and not local_wins(global_px, local_px, opts.gate_relative, opts.gate_absolute):
        reason = (
            f"the global model explains the inliers (held-out {global_px:.2f} px, {kind} {best_px:.2f} px)"
        )
        return LocalFit(None, reason, global_px, best_px)
    d_src, d_dst = dense_matches(fixed, moving, representation, matrix, guide, config)
    if len(d_src) < 5 * opts.folds:
        return LocalFit(None, f"{len(d_src)} dense matches, too few for a {kind}", global_px, best_px)
    q = transform_points(matrix, d_src)
    _, dense_px = cross_validate(
        q, d_dst - q, opts.smoothings, opts.folds, scale, cell, config.local_model, config.seed
    )
    warp = LOCAL_MODELS[config.local_model].fit(matrix, q, d_dst - q, best_smoothing(dense_px), scale, cell)
    reason = (
        f"held-out residual of the inliers {global_px:.2f} -> {best_px:.2f} px with a {kind}; "
        f"fitted to {len(d_src)} dense matches"
    )
    return LocalFit(warp, reason, global_px, best_px, len(d_src))


def dense_config(config: RegisterConfig) -> AHFDConfig:
    """The detector's settings for the local stage: its larger keypoint budget."""
    opts = config.local_options
    entropy = dataclasses.replace(
        config.features.entropy,
        keypoints_per_block=opts.keypoints_per_block,
        max_keypoints=opts.max_keypoints,
    )
    return dataclasses.replace(config.features, entropy=entropy)


def _dense_features(
    fixed: Prepared, moving: Prepared, representation: str, config: RegisterConfig
) -> tuple[Features, Features]:
    """AHFD on ``representation`` (made as the search made it: :func:`register.prepare.represent`)
    with the local stage's larger keypoint budget (:func:`dense_config`): (fixed, moving)."""
    a, b = represent(representation, fixed, moving)
    dense = dense_config(config)
    return ahfd.extract(a, dense, fixed.mask), ahfd.extract(b, dense, moving.mask)


def dense_matches(
    fixed: Prepared,
    moving: Prepared,
    representation: str,
    matrix: np.ndarray,
    smoothing: float,
    config: RegisterConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Dense correspondences around the global model, for the local model.

    AHFD is run again on ``representation`` with a larger keypoint budget and matched around
    the current mapping (guided rounds of ``local_options.radii``, widest first), each round
    keeping the matches that agree with their neighbours (:func:`register.local.consistent`)
    and refitting the local model (with ``smoothing``) as the next round's mapping.

    Returns
    -------
    src, dst : (K, 2) float64
        Moving and fixed points, full resolution (empty when a round finds too few).
    """
    opts = config.local_options
    ff, fm = _dense_features(fixed, moving, representation, config)
    d_src = d_dst = np.zeros((0, 2))
    if not len(ff):
        return d_src, d_dst
    scale = math.hypot(*fixed.size) / 100.0
    cell = 100.0 / opts.cells
    to_fixed = np.linalg.inv(resize_matrix(fixed.scale))
    to_moving = np.linalg.inv(resize_matrix(moving.scale))
    keypoints = transform_points(to_moving, fm.xy)
    mapping: Callable[[np.ndarray], np.ndarray] = functools.partial(transform_points, matrix)
    fit = LOCAL_MODELS[config.local_model].fit
    for radius in opts.radii:
        predicted = transform_points(resize_matrix(fixed.scale), mapping(keypoints))
        s_m, s_f = pairs_near(fm, ff, predicted, radius)
        s_m, s_f = transform_points(to_moving, s_m), transform_points(to_fixed, s_f)
        if len(s_m) < 5 * opts.folds:
            break
        keep = consistent(s_m, s_f - mapping(s_m), opts.neighbours, opts.tolerance / fixed.scale)
        d_src, d_dst = s_m[keep], s_f[keep]
        q = transform_points(matrix, d_src)
        mapping = fit(matrix, q, d_dst - q, smoothing, scale, cell).map_points
    return d_src, d_dst
