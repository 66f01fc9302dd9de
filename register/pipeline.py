"""Registration of a moving image onto a fixed one: :func:`register`, a list of stages.

Stages: prepare (grey levels at matching resolution, content masks; :mod:`register.prepare`)
-> search (AHFD on each representation, hypotheses, guided refinement of each, the choice of
the one the most independent matches agree with; :mod:`register.search`) -> refinement
(mutual information where features are thin, the final model by GRIC, ECC;
:mod:`register.refine`) -> evaluation (NCC and MI before and after, status;
:mod:`register.evaluate`) -> the local model (:func:`register.local_stage.refine_local`).
``docs/register.md`` gives the reasons and the measured numbers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np

from ahfd.observe import NULL_OBSERVER, Observer
from ahfd.parallel import single_threaded_blas
from infra.timing import Timer

from .config import RegisterConfig
from .evaluate import Inliers, Verdict, after_local, evaluate, full_resolution, overlaps
from .local import LocalFit
from .local_stage import fit_local, local_stage, second_surface
from .metrics import tre_mapped
from .observe import log_registration
from .prepare import Prepared, View, check_pair, check_points, prepare
from .refine import Estimate, estimate, polish_ecc
from .represent import BY_MODALITY
from .search import Candidate, search_views
from .types import Overlap, Registration

__all__ = ["register"]


def register(
    fixed: np.ndarray,
    moving: np.ndarray,
    config: RegisterConfig | None = None,
    *,
    fixed_mask: np.ndarray | None = None,
    moving_mask: np.ndarray | None = None,
    points: tuple[np.ndarray, np.ndarray] | None = None,
    observer: Observer = NULL_OBSERVER,
) -> Registration:
    """Align ``moving`` onto ``fixed``.

    Parameters
    ----------
    fixed, moving : ndarray
        Grey, BGR or BGRA; uint8, uint16, float32 or float64; sizes may differ.
    config : RegisterConfig, optional
    fixed_mask, moving_mask : (H, W) array, optional
        Non-zero where the image may be matched.
    points : ((N, 2), (N, 2)), optional
        Corresponding (fixed, moving) points, full-resolution pixels: the result
        then carries their target registration error.
    observer : Observer, optional
        Shown the inputs, the inliers and the warped result (``docs/rerun.md``).

    Returns
    -------
    Registration
        ``matrix`` maps moving to fixed pixels. A ``failed`` status carries the
        identity and the reasons; ``low_confidence`` a transform with its doubts.

    Raises
    ------
    RegisterError, ahfd.InvalidImageError
        For inputs that are not images, masks that cover nothing, a bad channel.
    """
    config = config or RegisterConfig()
    fixed, moving = check_pair(fixed, moving)
    points = None if points is None else check_points(points)
    # The matrices here are small (thin-plate systems of a few hundred centres, 3x3 fits):
    # OpenBLAS's threads only spin and steal the cores (measured: a 400-centre solve 0.16 s
    # on two threads under load, 9 ms on one; the local gate of the 512 x 512 sample
    # 1.7-6.9 s against 0.04-0.3 s).
    with single_threaded_blas():
        result = _stages(fixed, moving, config, (fixed_mask, moving_mask), points)
    if observer.enabled:
        log_registration(observer, fixed, moving, result)
    return result


def _stages(
    fixed: np.ndarray,
    moving: np.ndarray,
    config: RegisterConfig,
    masks: tuple[np.ndarray | None, np.ndarray | None],
    points: tuple[np.ndarray, np.ndarray] | None,
) -> Registration:
    """The stages of :func:`register` on checked inputs."""
    fixed_mask, moving_mask = masks
    timer = Timer()
    cv2.setRNGSeed(config.seed)
    with timer("prepare"):
        pf = prepare(fixed, fixed_mask, config, "fixed")
        pm = prepare(moving, moving_mask, config, "moving")
    views, found = search_views(pf, pm, config, timer)
    current = estimate(views, pf, pm, found, config, timer)
    with timer("evaluate"):
        before, after = overlaps(pf, pm, current.matrix)
    current, after = polish_ecc(pf, pm, current, after, config, timer)
    upright = any(v.upright for v in views)
    verdict = evaluate(
        pf,
        pm,
        current.best,
        (current.runner_up, *current.leftovers),
        current.matrix,
        after,
        before,
        config,
        upright,
        current.doubts,
    )
    inliers = full_resolution(pf, pm, current.best, current.matrix, verdict.status)
    local, verdict = _local(pf, pm, views, current.best, inliers, verdict, config, timer)
    if local is not None:  # the similarity through the local model is the local stage's cost
        with timer("local"):
            after = after_local(pf, pm, local, after)
    evidence = (verdict.status, verdict.reasons, _modality(config, current))
    result = _result(pf, pm, views, current, inliers, evidence, (before, after), local, timer)
    if found.views is not None:
        result = dataclasses.replace(result, views=found.views)
    if points is not None:
        result = dataclasses.replace(result, tre=tre_mapped(result.map_points(points[1]), points[0], pf.size))
    return result


def _local(
    pf: Prepared,
    pm: Prepared,
    views: Sequence[View],
    best: Candidate | None,
    inliers: Inliers,
    verdict: Verdict,
    config: RegisterConfig,
    timer: Timer,
) -> tuple[LocalFit | None, Verdict]:
    """The local stage, and the verdict after it: rivals that the local model follows as the
    scene's second surfaces (:func:`register.local_stage.second_surface`; every one of them)
    are no longer a reason for doubt."""
    if best is None or not verdict.only_rivals or not config.wants_local:
        return local_stage(pf, pm, best, inliers, verdict.status, config, timer), verdict
    # Whether the rivals are a doubt is what the local model tells: fitted without the gate,
    # since the winner's inliers lie on one surface and cannot ask for it.
    local = fit_local(pf, pm, best, inliers, config, timer, gated=False)
    with timer("local"):
        followed = second_surface(views, best, verdict.rivals, local, pf, pm, config)
    if local.warp is not None and all(f.both(config.min_inliers) for f in followed):
        note = (
            f"; it maps {followed[0].winner_mapped} of the {followed[0].winner} matches that agree "
            f"with this transform and, of those that agree with a rival alone, "
            + ", ".join(
                f"{f.own_mapped} of {f.own} ({o.name})" for f, o in zip(followed, verdict.rivals, strict=True)
            )
            + ": second surfaces of the scene, not rivals"
        )
        return dataclasses.replace(local, reason=local.reason + note), Verdict("ok", ())
    if config.local == "on":
        return local, verdict
    why = local.reason
    if local.warp is not None:
        f, o = min(
            zip(followed, verdict.rivals, strict=True), key=lambda fo: fo[0].own_mapped / max(1, fo[0].own)
        )
        why = f"it maps {f.own_mapped} of the {f.own} matches that agree with {o.name} alone"
    doubt = f"the global result is {verdict.status}, and a local model does not follow its rivals ({why})"
    return dataclasses.replace(local, warp=None, reason=doubt, correspondences=0), verdict


def _modality(config: RegisterConfig, current: Estimate) -> str:
    """The modality that produced the transform: ``same`` when the grey levels located it."""
    if config.modality != "auto":
        return config.modality
    best = current.best
    return "same" if best is None or best.representation in BY_MODALITY["same"] else "multi"


def _result(
    pf: Prepared,
    pm: Prepared,
    views: Sequence[View],
    current: Estimate,
    inliers: Inliers,
    evidence: tuple[str, tuple[str, ...], str],
    similarity: tuple[Overlap, Overlap],
    local: LocalFit | None,
    timer: Timer,
) -> Registration:
    """The :class:`Registration` of the stages' results: ``evidence`` is (status, reasons, modality);
    a failed one keeps the similarity before."""
    status, reasons, modality = evidence
    failed = status == "failed"
    before, after = similarity
    return Registration(
        matrix=inliers.matrix,
        model="none" if failed else current.model,
        status=status,
        reasons=reasons,
        modality=modality,
        hypothesis="none" if current.best is None else current.best.name,
        fixed_size=pf.size,
        moving_size=pm.size,
        scale=pf.scale,
        matches=int(sum(len(v.matches.query) for v in views)),
        inliers=len(inliers.moving_xy),
        inlier_rmse=inliers.rmse,
        before=before,
        after=before if failed else after,
        fixed_xy=inliers.fixed_xy,
        moving_xy=inliers.moving_xy,
        timings_s=timer.total(),
        local=local,
    )
