"""Refinement of the search's winner: the final model, mutual information where the features are
thin, and ECC on the grey levels (the local model on top of the global one:
:mod:`register.local_stage`).

Transforms map moving to fixed pixels, at matching resolution unless said otherwise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from infra.timing import Timer

from .config import RegisterConfig
from .evaluate import similarity
from .geometry import corner_distance, resize_matrix
from .intensity import MI_GAIN, MI_MODEL, flattened, refine_mi
from .metrics import overlap
from .models import GENERAL, MODELS, fit_lsq, residuals, select_model, select_model_gric
from .prepare import Prepared, View, made_once, pooled
from .regions import region_hypothesis
from .represent import SHARP
from .search import (
    Candidate,
    Found,
    Hypothesis,
    Method,
    Origin,
    agreeing,
    choose,
    distinct,
    refine_guided,
    working_model,
)
from .surfaces import leftovers
from .types import Overlap

__all__ = [
    "ECC_MIN_SIDE",
    "MI_KEEP_OVERLAP",
    "MI_STARTS",
    "Estimate",
    "ecc_scale",
    "estimate",
    "final_pool",
    "fit_model",
    "mi_overlap",
    "mi_wins",
    "polish_ecc",
    "polish_mi",
    "prefer_sharp",
    "refine_ecc",
    "same_place",
    "search_mi",
    "thin_twin",
    "without_evidence",
]

#: Share of the feature result's overlap that a mutual-information result must keep to replace it.
MI_KEEP_OVERLAP = 0.9
#: Most starting points of the mutual-information search.
MI_STARTS = 6
#: ECC runs on the images halved when every side keeps at least this many pixels (:func:`ecc_scale`).
#: Its cost is proportional to the pixels, and its start is already within a few pixels. Measured on
#: the 67 public pairs (``benchmarks/registration_pairs.py --against``): every status the same, every
#: TRE within 0.16 px (31 aerial pairs: per-pair time 0.87).
ECC_MIN_SIDE = 128


@dataclass(frozen=True, eq=False)
class Estimate:
    """The transform chosen so far and the evidence for it.

    Attributes
    ----------
    model : str
        A name of :data:`register.models.MODELS`.
    matrix : (3, 3) float64
        Moving -> fixed, matching resolution; the identity when nothing was found.
    best, runner_up : Candidate or None
        The winning candidate (its correspondences support ``matrix``) and the next best.
    doubts : tuple of str
        What the evidence says against ``model`` (:func:`fit_model`): reasons for
        :func:`register.evaluate.evaluate`.
    leftovers : tuple of Candidate
        Candidates fitted to the matches the winner leaves (:func:`register.surfaces.leftovers`):
        a second surface, or an alternative.
    """

    model: str
    matrix: np.ndarray
    best: Candidate | None
    runner_up: Candidate | None
    doubts: tuple[str, ...] = ()
    leftovers: tuple[Candidate, ...] = ()


def estimate(
    views: Sequence[View], pf: Prepared, pm: Prepared, found: Found, config: RegisterConfig, timer: Timer
) -> Estimate:
    """The search's winner made final, else refitted with the final model. When its feature
    evidence is thin (and the modality is not ``same``), :func:`without_evidence` decides first."""
    best, runner_up = found.best, found.runner_up
    if config.modality != "same" and (best is None or best.agreeing < config.min_inliers):
        thin = without_evidence(views, pf, pm, found, config, timer)
        if isinstance(thin, Estimate):
            return thin
        best, runner_up = thin
    if best is None:
        return Estimate(working_model(config), np.eye(3), None, None)
    with timer("model"):
        best, used = prefer_sharp(best, views, working_model(config), config)
        others = leftovers(used, best, working_model(config), config)  # support counted alike
        twin = runner_up if thin_twin(best, runner_up, pm.gray.shape, config) else None
        model, matrix, best, doubts = fit_model(best, used, config, twin)
    return Estimate(model, matrix, best, runner_up, doubts, others)


def without_evidence(
    views: Sequence[View], pf: Prepared, pm: Prepared, found: Found, config: RegisterConfig, timer: Timer
) -> Estimate | tuple[Candidate | None, Candidate | None]:
    """Thin feature evidence (stain change, sensors without shared texture): a mutual-information
    estimate, or the (best, runner-up) candidates to fit.

    The alignment of the images' regions, refined by guided matching, competes with the search's
    winner, and mutual information with both (:func:`mi_wins`). A winner whose evidence stays
    thin is refined by mutual information (:func:`polish_mi`); when that brings it where
    ``min_inliers`` ratio-test matches agree, guided matching refines it from there, as any
    hypothesis.
    """
    with timer("hypotheses"):
        best, runner_up = choose([found.best, found.runner_up, by_regions(views, pf, pm, config)])
    with timer("intensity"):
        by_mi, mi_runner_up = search_mi(views, pf, pm, found.hypotheses, config)
        if best is None or mi_wins(by_mi, best, pf, pm, config):
            return Estimate(MI_MODEL, by_mi.matrix, by_mi, mi_runner_up)
        polished = polish_mi(best, views, pf, pm, config) if best.agreeing < config.min_inliers else None
    if polished is None:
        return best, runner_up
    if polished.agreeing < config.min_inliers:
        return Estimate(MI_MODEL, polished.matrix, polished, by_mi)
    start = dataclasses.replace(polished.start, matrix=polished.matrix)
    return refine_guided(views, start, working_model(config), config) or best, runner_up


def polish_mi(
    best: Candidate, views: Sequence[View], pf: Prepared, pm: Prepared, config: RegisterConfig
) -> Candidate | None:
    """``best`` refined by mutual information (:func:`register.intensity.refine_mi`, an affine
    transform); None when that does not raise the overlap's MI, gives up overlap
    (:data:`MI_KEEP_OVERLAP`) or starts from a fold.

    For a transform that fewer than ``min_inliers`` ratio-test matches agree with (found from
    the regions, phase correlation, the mask moments or a representation's few matches): guided
    matching near it always finds pairs among dense keypoints, so its inliers are chiefly chance
    pairs that follow the start and cannot localise it. Mutual information, smooth in the
    images, can. Measured on ``histology/lesions`` (H&E against proSPC,
    ``benchmarks/registration_pairs.py --perturb noise,shift``): 6.09 px, and 10.76 px under
    +-1 grey level of noise, before; 5.72, 5.67 and 5.60 px (shifted by 0.25 px) refined so
    (6.09, 5.90 and 5.84 px since MI runs on flattened grey levels, ``docs/register.md``).
    """
    matrix, mi = refine_mi(pf.gray, pm.gray, pf.mask, pm.mask, best.matrix)
    if mi <= 0:
        return None
    before, after = mi_overlap(pf, pm, best.matrix), mi_overlap(pf, pm, matrix)
    if after.mi <= before.mi or after.fraction < MI_KEEP_OVERLAP * before.fraction:
        return None
    return _by_mi(best.start, matrix, views, config)


def mi_overlap(pf: Prepared, pm: Prepared, matrix: np.ndarray) -> Overlap:
    """The overlap's similarity on the flattened grey levels that mutual information is refined on
    (:func:`register.intensity.flattened`): how two of its results compare.

    Parameters
    ----------
    pf, pm : Prepared
        Fixed and moving images; the flattened pair is made once per pair (``pf.made``).
    matrix : (3, 3)
        Moving -> fixed, matching resolution.

    Returns
    -------
    Overlap
        NCC and MI of the flattened images where both have content, and the overlap's share.
    """
    fixed, moving = made_once(
        "flattened", pf, pm, lambda: (flattened(pf.gray, pf.mask), flattened(pm.gray, pm.mask))
    )
    return overlap(fixed, moving, pf.mask, pm.mask, matrix)


def _by_mi(start: Hypothesis, matrix: np.ndarray, views: Sequence[View], config: RegisterConfig) -> Candidate:
    """The candidate of a transform found by mutual information from ``start``: no correspondences,
    and the ratio-test matches that agree with it."""
    empty, none = np.zeros((0, 2), np.float32), np.zeros(0, bool)
    reach = agreeing(views, matrix, 2 * config.ransac_threshold)
    return Candidate(start, Method.MUTUAL_INFORMATION, matrix, empty, empty, none, reach)


def by_regions(views: Sequence[View], pf: Prepared, pm: Prepared, config: RegisterConfig) -> Candidate | None:
    """The regions' alignment (:func:`register.regions.region_hypothesis`) refined by guided
    matching on ``views``; None when there is none."""
    m = region_hypothesis(pf.gray, pm.gray, pf.mask, pm.mask)
    if m is None:
        return None
    return refine_guided(views, Hypothesis(Origin.REGIONS, m), working_model(config), config)


def prefer_sharp(
    best: Candidate, views: Sequence[View], model: str, config: RegisterConfig
) -> tuple[Candidate, list[View]]:
    """The winner refitted on one sharp representation alone, when it supports it on its own.

    The ridge map finds multi-modal transforms but localises less well (it is smoothed),
    and pooled correspondences are as good as their worst view. When ``confident_inliers``
    of a sharp view's own ratio-test matches (grey levels, or the inverted moving image)
    agree with the winning transform, and guided matching on it gives as many inliers,
    the final fit (and ECC, for grey levels) use that view only.

    Returns
    -------
    best : Candidate
    views : list of View
        The views the final fit may use.
    """
    radius = config.guided_radii[-1] if config.guided_radii else 2 * config.ransac_threshold
    reach = 2 * config.ransac_threshold
    # By view, not by name: upright views share their representation's name. Simulated views
    # are left out: matched through a resampled, tilted image, they localise worse (the camera
    # seen at a tilt of 4 in tests/register/test_register_synthesis.py: 2.1 px at the worst corner
    # refitted on its view alone, against 0.76 px pooled).
    sharp_views = [v for v in views if v.name in SHARP and not v.synthetic]
    support = [agreeing([v], best.matrix, reach) for v in sharp_views]
    for i in sorted(range(len(sharp_views)), key=lambda i: support[i], reverse=True):
        if support[i] < config.confident_inliers:
            break
        view = sharp_views[i]
        start = Hypothesis(Origin.FEATURES, best.matrix, view.name, view.upright, view.synthetic)
        sharp = refine_guided([view], start, model, config.replace(guided_radii=(radius,)))
        if sharp is not None and np.count_nonzero(sharp.inliers) >= config.confident_inliers:
            return sharp, [view]
    return best, list(views)


def fit_model(
    best: Candidate, views: Sequence[View], config: RegisterConfig, twin: Candidate | None = None
) -> tuple[str, np.ndarray, Candidate, tuple[str, ...]]:
    """The final model (``config.model`` or the GRIC choice) fitted to the winner's inliers, and
    the doubts about a model asked for.

    A last guided round with the most general model collects the correspondences, inliers and
    outliers alike, and GRIC (:func:`select_model_gric`) chooses among all models on them, so
    the choice is not biased by the working model's inliers. For ``auto`` that choice is the
    model; BIC on the winner's inliers is the fallback when that round fails. A model asked for
    is fitted to the winner's inliers, and is doubted when GRIC chooses a more general one: the
    correspondences then show a motion it cannot follow (measured: 9 of 31 aerial pairs `ok`
    5-14 px off under ``--model affine``, every one of them with GRIC choosing the homography).
    The round also collects around ``twin`` (:func:`thin_twin`), and the fit takes both rounds'
    correspondences (:func:`final_pool`).
    """
    src, dst = best.src[best.inliers], best.dst[best.inliers]
    general = final_pool(best, twin, views, config)
    pool = best if general is None else general
    model, m, inliers = select_model_gric(pool.src, pool.dst, config.ransac_threshold)
    if config.model != "auto":
        asked = fit_lsq(src, dst, config.model)
        doubts = _asked_doubts(config.model, model, inliers) or _unexplained(best, views, config)
        return config.model, (best.matrix if asked is None else asked), best, doubts
    if np.count_nonzero(inliers) < 4:
        model, m = select_model(src, dst)
        return model, m, best, ()
    return model, m, dataclasses.replace(best, matrix=m, src=pool.src, dst=pool.dst, inliers=inliers), ()


def thin_twin(
    best: Candidate, runner_up: Candidate | None, shape: tuple[int, int], config: RegisterConfig
) -> bool:
    """Whether ``runner_up`` is ``best``'s twin: the model is chosen (``auto``), ``best`` has fewer
    than ``confident_inliers`` agreeing ratio-test matches, and the two put the moving image
    (``shape``) in the same place (:func:`same_place`).

    On such thin evidence the two are one hypothesis whose matrix the matches determine poorly,
    and which of them wins flips with a change below the noise (``retina/65``: 14 agreeing
    matches each; ``retina/60``: 15 each): a fit to the winner's correspondences alone moved
    the result by more than 1 px. A winner with strong evidence is left alone, as a runner-up
    may follow a second surface of the scene (``remote_sensing/32``, 101 agreeing matches,
    became a wrong ``ok`` 12 px off with the two pooled).
    """
    return (
        runner_up is not None
        and config.model == "auto"
        and best.agreeing < config.confident_inliers
        and same_place(best.matrix, runner_up.matrix, shape, config)
    )


def final_pool(
    best: Candidate, twin: Candidate | None, views: Sequence[View], config: RegisterConfig
) -> Candidate | None:
    """The correspondences of a last guided round with the most general model around ``best``,
    and around ``twin`` too when there is one (each pair once, so that the fit does not depend on
    which of the two won); None when the round around ``best`` finds too few."""
    radius = config.guided_radii[-1] if config.guided_radii else 2 * config.ransac_threshold
    last = config.replace(guided_radii=(radius,))
    general = refine_guided(views, dataclasses.replace(best.start, matrix=best.matrix), GENERAL, last)
    if general is None or twin is None:
        return general
    other = refine_guided(views, dataclasses.replace(twin.start, matrix=twin.matrix), GENERAL, last)
    if other is None:
        return general
    pairs = np.unique(
        np.hstack([np.vstack([general.src, other.src]), np.vstack([general.dst, other.dst])]), axis=0
    )
    src, dst = pairs[:, :2].astype(general.src.dtype), pairs[:, 2:].astype(general.dst.dtype)
    return dataclasses.replace(general, src=src, dst=dst, inliers=np.ones(len(pairs), bool))


def _unexplained(best: Candidate, views: Sequence[View], config: RegisterConfig) -> tuple[str, ...]:
    """The doubt about the model asked for when the ratio-test matches follow a more general one
    (GRIC on all of them), more of them than agree with ``best``.

    The last guided round (:func:`fit_model`) collects around ``best``: when the model asked for
    cannot follow the motion, ``best`` may lie where the true correspondences are not, and that
    round's pairs are chance pairs among dense keypoints, which no model explains better than
    another. The ratio-test matches carry the motion wherever the transform is.
    """
    src, dst = pooled(views)
    cv2.setRNGSeed(config.seed)  # OpenCV's RNG is per thread: seed it where the fits run
    chosen, _, inliers = select_model_gric(src, dst, config.ransac_threshold)
    followed = int(np.count_nonzero(inliers))
    if MODELS[chosen].dof <= MODELS[config.model].dof or followed <= max(best.agreeing, config.min_inliers):
        return ()
    return (
        f"{followed} ratio-test matches follow the {chosen} model (GRIC), {best.agreeing} agree with this "
        f"{config.model} transform: the {config.model} model asked for cannot follow the motion; give "
        "--model auto, or a model with more freedom",
    )


def _asked_doubts(asked: str, chosen: str, inliers: np.ndarray) -> tuple[str, ...]:
    """The doubt about the model asked for when GRIC, on enough correspondences, chose a more
    general one."""
    if np.count_nonzero(inliers) < 4 or MODELS[chosen].dof <= MODELS[asked].dof:
        return ()
    return (
        f"the correspondences call for the {chosen} model (GRIC), which the {asked} model asked for "
        "cannot follow: it fits part of the image and may be off elsewhere; give --model auto, or a "
        "model with more freedom",
    )


def search_mi(
    views: Sequence[View],
    pf: Prepared,
    pm: Prepared,
    hyps: Sequence[Hypothesis],
    config: RegisterConfig,
) -> tuple[Candidate, Candidate | None]:
    """Mutual-information refinement (:func:`register.intensity.refine_mi`) from each hypothesis
    and the identity, feature-free ones first; the one with the highest MI wins."""
    order = sorted([*hyps, Hypothesis(Origin.IDENTITY, np.eye(3))], key=lambda h: h.origin is Origin.FEATURES)
    starts = distinct(order, pm.gray.shape, 0.5 * config.guided_radii[0] if config.guided_radii else 10.0)
    found = []
    for start in starts[:MI_STARTS]:
        matrix, mi = refine_mi(pf.gray, pm.gray, pf.mask, pm.mask, start.matrix)
        found.append((mi, _by_mi(start, matrix, views, config)))
    found.sort(key=lambda c: c[0], reverse=True)
    return found[0][1], (found[1][1] if len(found) > 1 else None)


def same_place(a: np.ndarray, b: np.ndarray, shape: tuple[int, int], config: RegisterConfig) -> bool:
    """Whether transforms ``a`` and ``b`` put every corner of an image of ``shape`` within the first
    guided radius of each other (``4 x ransac_threshold`` without guided rounds): the first guided
    round from either reaches the other."""
    reach = config.guided_radii[0] if config.guided_radii else 4 * config.ransac_threshold
    return corner_distance(a, b, shape) <= reach


def mi_wins(
    by_mi: Candidate, by_features: Candidate, pf: Prepared, pm: Prepared, config: RegisterConfig
) -> bool:
    """Whether the mutual-information result replaces a thinly supported feature result.

    Not when both put the moving image in the same place (features localise better),
    nor unless it raises the overlap's MI by :data:`register.intensity.MI_GAIN` over the
    feature result's while keeping :data:`MI_KEEP_OVERLAP` of its overlap.
    """
    if same_place(by_mi.matrix, by_features.matrix, pm.gray.shape, config):
        return False
    features = mi_overlap(pf, pm, by_features.matrix)
    mi = mi_overlap(pf, pm, by_mi.matrix)
    # MI grows as the overlap shrinks (fewer, less varied samples; Studholme et al. 1999):
    # a candidate that gives up overlap to gain MI is not trusted.
    return mi.mi > MI_GAIN * features.mi and mi.fraction >= MI_KEEP_OVERLAP * features.fraction


def refine_ecc(
    fixed: Prepared,
    moving: np.ndarray,
    matrix: np.ndarray,
    model: str,
    moving_mask: np.ndarray | None = None,
    scale: float = 1.0,
) -> np.ndarray | None:
    """ECC (Evangelidis & Psarakis 2008) started from ``matrix``; None if it fails.

    ``moving`` is the moving image in the representation that won (grey levels, or
    inverted: ECC maximises a positive correlation), ``moving_mask`` where it has content
    (everywhere when None). ECC maps template (fixed) coordinates to input (moving)
    coordinates, the inverse of ``matrix``, and compares the pixels valid in both masks. The
    motion is the model's ``ecc_motion`` (:data:`register.models.MODELS`); None for a model
    without one. ``scale`` < 1 runs it on copies of both images resized by it (the matrices
    stay those of the images given).
    """
    motion = MODELS[model].ecc_motion
    if motion is None:
        return None
    if moving_mask is None:
        moving_mask = np.full(moving.shape[:2], 255, np.uint8)
    fixed_gray, fixed_mask = fixed.gray, fixed.mask
    if scale != 1.0:
        to = resize_matrix(scale)
        matrix = to @ matrix @ np.linalg.inv(to)
        fixed_gray, moving = (
            cv2.resize(a, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            for a in (fixed_gray, moving)
        )
        fixed_mask, moving_mask = (
            cv2.resize(a, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST_EXACT)
            for a in (fixed_mask, moving_mask)
        )
    warp = np.linalg.inv(matrix)
    warp = warp / warp[2, 2]
    init = warp.astype(np.float32) if motion == cv2.MOTION_HOMOGRAPHY else warp[:2].astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-5)
    try:
        _, out = cv2.findTransformECCWithMask(
            fixed_gray.astype(np.float32),
            moving.astype(np.float32),
            fixed_mask,
            moving_mask,
            init,
            motion,
            criteria,
            5,
        )
    except cv2.error:
        return None
    w = out.astype(np.float64) if motion == cv2.MOTION_HOMOGRAPHY else np.vstack([out, [0.0, 0.0, 1.0]])
    m = np.linalg.inv(w)
    if scale != 1.0:
        m = np.linalg.inv(to) @ m @ to
    return m / m[2, 2] if np.all(np.isfinite(m)) else None


def ecc_scale(*shapes: tuple[int, int]) -> float:
    """The scale ECC runs at for images of these shapes: one pyramid level down (0.5) when every
    side keeps at least :data:`ECC_MIN_SIDE` pixels there, else 1."""
    return 0.5 if min(min(shape) for shape in shapes) >= 2 * ECC_MIN_SIDE else 1.0


def _wants_ecc(config: RegisterConfig, best: Candidate, model: str) -> bool:
    """ECC needs a motion for the model and intensities that correlate: the grey levels, or the
    inverted moving image (``refine="auto"``)."""
    if MODELS[model].ecc_motion is None:
        return False
    return config.refine == "ecc" or (config.refine == "auto" and best.representation in SHARP)


def polish_ecc(
    pf: Prepared, pm: Prepared, current: Estimate, after: Overlap, config: RegisterConfig, timer: Timer
) -> tuple[Estimate, Overlap]:
    """The estimate refined by ECC when wanted, kept only when it raises |NCC| and moves the
    inliers by less than ``2 x ransac_threshold``; with the similarity after."""
    best = current.best
    if best is None or not _wants_ecc(config, best, current.model):
        return current, after
    with timer("intensity"):
        # Inverted contrast: ECC on the inverted moving image, judged by |NCC|.
        sign = -1.0 if best.representation == "inverted" else 1.0
        moving = 255 - pm.gray if sign < 0 else pm.gray
        scale = ecc_scale(pf.gray.shape, pm.gray.shape)
        m = refine_ecc(pf, moving, current.matrix, current.model, pm.mask, scale)
        if m is None:
            return current, after
        src, dst = best.src[best.inliers], best.dst[best.inliers]
        # A mutual-information result (``refine="ecc"``) has no inliers to hold it.
        moved = (
            np.median(np.abs(residuals(m, src, dst) - residuals(current.matrix, src, dst)))
            if len(src)
            else 0.0
        )
        trial = similarity(pf, pm, m)
        if sign * trial.ncc > sign * after.ncc + 1e-3 and moved < 2 * config.ransac_threshold:
            return dataclasses.replace(current, matrix=m), trial
    return current, after
