"""The search: initial transforms (hypotheses), each refined by guided matching into a candidate,
and the choice of the candidate that the most independent matches agree with.

All transforms here map moving to fixed pixels at matching resolution.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ahfd.parallel import pmap
from infra.timing import Timer

from .config import RegisterConfig
from .geometry import corner_distance, corners, transform_points
from .guided import guided_pairs
from .models import GENERAL, WORKING, fit_robust, residuals
from .prepare import Prepared, View, available, find_views, made_once, pooled, represent
from .represent import BY_MODALITY, FROM_COLOUR
from .synthesis import ViewRetry, retry_views

__all__ = [
    "FOLLOW_SHARE",
    "HYPOTHESIS_MODELS",
    "UPRIGHT",
    "Candidate",
    "Found",
    "Hypothesis",
    "Method",
    "Origin",
    "Stage",
    "agreeing",
    "choose",
    "distinct",
    "hypotheses",
    "moment_hypotheses",
    "phase_hypothesis",
    "refine_guided",
    "search",
    "search_views",
    "stages",
    "working_model",
]

#: Models fitted robustly to each representation's ratio-test matches to seed the search.
HYPOTHESIS_MODELS = (GENERAL, WORKING)
#: Representations that ``auto`` tries again with upright descriptors when the rotation-invariant
#: ones leave the result weak (:func:`stages`): the multi-modal grey-level ones.
UPRIGHT = ("ridge", "inverted")
#: Hypotheses whose inliers reach this many, from the grey levels alone, end an ``auto`` search early.
_STRONG_SAME = 3
#: A hypothesis is refined past its first guided round when its transform agrees with at least
#: this share of the ratio-test matches that the leading hypothesis's does (:func:`_leading`). On
#: the 67 public registration pairs every winner, and every candidate within 0.8 of the winner
#: (the ambiguity test of :func:`register.evaluate.evaluate`), had at least 0.40 of the leader's
#: first-round agreement where the leader had 12 or more; the rest had almost none.
FOLLOW_SHARE = 0.1


class Origin(enum.Enum):
    """Where a hypothesis comes from; the value names it in the report (``hypothesis``)."""

    #: A robust fit to one representation's ratio-test matches, named by the representation.
    FEATURES = "features"
    #: Phase correlation of the ridge maps (a translation).
    PHASE = "phase"
    #: The content masks' centroids, principal axes and areas (similarities).
    MOMENTS = "moments"
    #: ECC alignment of the images' Otsu regions, an affine (:mod:`register.regions`).
    REGIONS = "regions"
    #: No motion: a start of the mutual-information search.
    IDENTITY = "identity"
    #: A robust fit to the ratio-test matches that the winner leaves (:mod:`register.surfaces`),
    #: named by the representation.
    LEFTOVERS = "leftovers"


class Method(enum.Enum):
    """What turned a hypothesis into a candidate; ``prefix`` is put before its name in the report."""

    #: Guided feature matching (:func:`refine_guided`).
    GUIDED = ""
    #: Mutual information of the grey levels (:func:`register.refine.search_mi`).
    MUTUAL_INFORMATION = "mi"

    @property
    def prefix(self) -> str:
        return f"{self.value}:" if self.value else ""


@dataclass(frozen=True, eq=False)
class Hypothesis:
    """An initial transform and where it comes from.

    Attributes
    ----------
    origin : Origin
    matrix : (3, 3) float64
    representation : str or None
        The representation (:data:`register.represent.REPRESENTATIONS`) whose matches gave it,
        for :attr:`Origin.FEATURES`.
    upright : bool
        Whether those matches were of upright descriptors (:class:`Stage`).
    synthetic : bool
        Whether they were matches of affine-simulated views (:mod:`register.synthesis`).
    """

    origin: Origin
    matrix: np.ndarray
    representation: str | None = None
    upright: bool = False
    synthetic: bool = False

    @property
    def name(self) -> str:
        """``gray``, ``inverted``, ``ridge`` (``ridge/upright`` for upright descriptors,
        ``gray/views`` for simulated views, ``leftovers:gray`` for a fit to what the winner
        leaves), ..., ``phase``, ``moments`` or ``identity``."""
        if self.representation is None:
            return self.origin.value
        kind = ("/upright" if self.upright else "") + ("/views" if self.synthetic else "")
        prefix = "leftovers:" if self.origin is Origin.LEFTOVERS else ""
        return prefix + self.representation + kind


@dataclass(frozen=True, eq=False)
class Candidate:
    """A refined hypothesis: its transform, its correspondences and how much agrees with it.

    Attributes
    ----------
    start : Hypothesis
    method : Method
    matrix : (3, 3) float64
    src, dst : (N, 2) float32
        Moving and fixed points of its correspondences.
    inliers : (N,) bool
    agreeing : int
        Ratio-test matches (every representation) that ``matrix`` maps near their fixed point.
    """

    start: Hypothesis
    method: Method
    matrix: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    inliers: np.ndarray
    agreeing: int

    @property
    def name(self) -> str:
        """The report's ``hypothesis``: the start's name, ``mi:<start>`` when mutual information decided."""
        return self.method.prefix + self.start.name

    @property
    def representation(self) -> str | None:
        """The representation whose feature matches located the transform, if one did."""
        return self.start.representation if self.method is Method.GUIDED else None

    @property
    def score(self) -> tuple[int, int]:
        return self.agreeing, int(np.count_nonzero(self.inliers))


@dataclass(frozen=True, eq=False)
class Found:
    """The search's result: the best candidate, the runner-up, the hypotheses tried, and what the
    view-synthesis retry did when it ran."""

    best: Candidate | None
    runner_up: Candidate | None
    hypotheses: list[Hypothesis]
    views: ViewRetry | None = None


def working_model(config: RegisterConfig) -> str:
    """The model the search refines with: the one asked for, or :data:`register.models.WORKING`."""
    return WORKING if config.model == "auto" else config.model


def phase_hypothesis(view_fixed: np.ndarray, view_moving: np.ndarray) -> np.ndarray:
    """A translation from phase correlation of two images (padded to a common size)."""
    h, w = max(view_fixed.shape[0], view_moving.shape[0]), max(view_fixed.shape[1], view_moving.shape[1])
    a = np.zeros((h, w), np.float32)
    b = np.zeros((h, w), np.float32)
    a[: view_fixed.shape[0], : view_fixed.shape[1]] = cv2.GaussianBlur(
        view_fixed.astype(np.float32), (0, 0), 2.0
    )
    b[: view_moving.shape[0], : view_moving.shape[1]] = cv2.GaussianBlur(
        view_moving.astype(np.float32), (0, 0), 2.0
    )
    (dx, dy), _ = cv2.phaseCorrelate(b, a, cv2.createHanningWindow((w, h), cv2.CV_32F))
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def _ridge_phase(fixed: Prepared, moving: Prepared) -> np.ndarray:
    """:func:`phase_hypothesis` of the two ridge maps."""
    return phase_hypothesis(*represent("ridge", fixed, moving))


def _axis(m: dict[str, float]) -> float:
    return 0.5 * math.atan2(2 * m["mu11"], m["mu20"] - m["mu02"])


def moment_hypotheses(fixed_mask: np.ndarray, moving_mask: np.ndarray) -> list[np.ndarray]:
    """Similarity transforms that align the content masks' centroids, principal axes and areas.

    Empty when either mask covers the whole image (no shape to align). The principal
    axis has a 180 degree ambiguity, so two transforms are returned.
    """
    if fixed_mask.all() or moving_mask.all():
        return []
    mf, mm = cv2.moments(fixed_mask, True), cv2.moments(moving_mask, True)
    if mf["m00"] < 10 or mm["m00"] < 10:
        return []
    cf = np.array([mf["m10"] / mf["m00"], mf["m01"] / mf["m00"]])
    cm = np.array([mm["m10"] / mm["m00"], mm["m01"] / mm["m00"]])
    s = math.sqrt(mf["m00"] / mm["m00"])
    out = []
    for flip in (0.0, math.pi):
        t = _axis(mf) - _axis(mm) + flip
        r = s * np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
        m = np.eye(3)
        m[:2, :2] = r
        m[:2, 2] = cf - r @ cm
        out.append(m)
    return out


def hypotheses(
    views: Sequence[View], fixed: Prepared, moving: Prepared, config: RegisterConfig
) -> list[Hypothesis]:
    """Initial transforms: robust fits to each view's matches, phase correlation, mask moments."""
    out: list[Hypothesis] = []
    for v in views:
        src, dst = v.putative()
        for model in HYPOTHESIS_MODELS:
            m, inl = fit_robust(src, dst, model, 2 * config.ransac_threshold)
            if m is not None and np.count_nonzero(inl) >= 4:
                out.append(Hypothesis(Origin.FEATURES, m, v.name, v.upright, v.synthetic))
    if any(v.name == "ridge" for v in views):
        phase = made_once("ridge phase correlation", fixed, moving, lambda: _ridge_phase(fixed, moving))
        out.append(Hypothesis(Origin.PHASE, phase))
    out += [Hypothesis(Origin.MOMENTS, m) for m in moment_hypotheses(fixed.mask, moving.mask)]
    tol = 0.5 * config.guided_radii[0] if config.guided_radii else config.ransac_threshold
    return distinct(out, moving.gray.shape, tol)


def distinct(hyps: Sequence[Hypothesis], shape: tuple[int, int], tol: float) -> list[Hypothesis]:
    """Hypotheses without near-copies: a later one whose image corners all land within ``tol``
    px of an earlier one's is dropped (guided refinement would only repeat the work)."""
    box = corners(shape)
    kept: list[Hypothesis] = []
    for h in hyps:
        if np.all(np.isfinite(transform_points(h.matrix, box))) and all(
            corner_distance(h.matrix, k.matrix, shape) > tol for k in kept
        ):
            kept.append(h)
    return kept


def agreeing(views: Sequence[View], matrix: np.ndarray, radius: float) -> int:
    """How many ratio-test matches (every representation) ``matrix`` maps within ``radius``."""
    return int(sum(np.count_nonzero(residuals(matrix, *v.putative()) <= radius) for v in views))


def _guided_round(
    views: Sequence[View], matrix: np.ndarray, radius: float, model: str, config: RegisterConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """One guided round around ``matrix``, pooled over ``views``: (matrix, src, dst, inliers), or
    None when fewer than 4 pairs agree."""
    pairs = [guided_pairs(v, matrix, radius) for v in views]
    src = np.concatenate([p[0] for p in pairs])
    dst = np.concatenate([p[1] for p in pairs])
    cv2.setRNGSeed(config.seed)  # OpenCV's RNG is per thread: seed it where the fits run
    m, inliers = fit_robust(src, dst, model, min(config.ransac_threshold, radius / 2))
    if m is None or np.count_nonzero(inliers) < 4:
        return None
    return m, src, dst, inliers


def _begin(views: Sequence[View], start: Hypothesis, model: str, config: RegisterConfig) -> Candidate | None:
    """The candidate of ``start`` after the first guided round (none when ``guided_radii`` is empty)."""
    if config.guided_radii:
        done = _guided_round(views, start.matrix, config.guided_radii[0], model, config)
        if done is None:
            return None
        matrix, src, dst, inliers = done
    else:
        matrix = start.matrix
        src, dst = pooled(views)
        inliers = residuals(matrix, src, dst) <= config.ransac_threshold
    reach = agreeing(views, matrix, 2 * config.ransac_threshold)
    return Candidate(start, Method.GUIDED, matrix, src, dst, inliers, reach)


def _finish(views: Sequence[View], first: Candidate, model: str, config: RegisterConfig) -> Candidate | None:
    """``first`` (a candidate after the first guided round) after the remaining, narrower rounds."""
    if len(config.guided_radii) < 2:
        return first
    matrix = first.matrix
    for radius in config.guided_radii[1:]:
        done = _guided_round(views, matrix, radius, model, config)
        if done is None:
            return None
        matrix, src, dst, inliers = done
    reach = agreeing(views, matrix, 2 * config.ransac_threshold)
    return Candidate(first.start, Method.GUIDED, matrix, src, dst, inliers, reach)


def refine_guided(
    views: Sequence[View], start: Hypothesis, model: str, config: RegisterConfig
) -> Candidate | None:
    """Guided matching rounds around ``start`` (widest radius first), pooled over ``views``."""
    first = _begin(views, start, model, config)
    return None if first is None else _finish(views, first, model, config)


def _leading(firsts: Sequence[Candidate | None], config: RegisterConfig) -> list[Candidate]:
    """The hypotheses worth their later guided rounds: all but those whose first round agrees with
    fewer than :data:`FOLLOW_SHARE` of the ratio-test matches that the leading one agrees with
    (when the leader has at least ``min_inliers``).

    The later rounds narrow the radius around the first round's transform: they refine it, they
    do not find another one, so such a hypothesis can neither win nor come near the winner.
    """
    kept = [c for c in firsts if c is not None]
    most = max((c.agreeing for c in kept), default=0)
    if most < config.min_inliers:
        return kept
    return [c for c in kept if c.agreeing >= FOLLOW_SHARE * most]


def choose(candidates: Sequence[Candidate | None]) -> tuple[Candidate | None, Candidate | None]:
    """The candidate most ratio-test matches agree with (ties: most inliers), and the runner-up."""
    ranked = sorted((c for c in candidates if c is not None), key=lambda c: c.score, reverse=True)
    return (ranked[0] if ranked else None), (ranked[1] if len(ranked) > 1 else None)


def search(
    views: Sequence[View], pf: Prepared, pm: Prepared, working: str, config: RegisterConfig, timer: Timer
) -> Found:
    """Hypotheses from ``views``, each refined by guided matching; the best two and the hypotheses."""
    with timer("hypotheses"):
        hyps = hypotheses(views, pf, pm, config)
    with timer("refine"):
        # Hypotheses are independent: refine them on the shared pool (OpenCV and numpy release the GIL).
        firsts = pmap(lambda h: _begin(views, h, working, config), hyps)
        best, runner_up = choose(pmap(lambda c: _finish(views, c, working, config), _leading(firsts, config)))
    return Found(best, runner_up, hyps)


@dataclass(frozen=True)
class Stage:
    """Representations that ``auto`` adds together, and how their keypoints are described.

    Attributes
    ----------
    names : tuple of str
        Names of :data:`register.represent.REPRESENTATIONS`.
    upright : bool
        Descriptors without orientation (``ahfd.DescribeConfig.upright``): more distinctive
        when the images share their orientation within about 15 degrees (a fundus camera, a
        north-up scene), as the orientation assigned to a keypoint is itself unstable across
        modalities.
    """

    names: tuple[str, ...]
    upright: bool = False


def stages(names: Sequence[str], modality: str) -> list[Stage]:
    """The order in which ``modality`` adds its representations ``names``.

    ``auto``: the first alone, then the other grey-level ones, then those grey-level ones with
    upright descriptors (:data:`UPRIGHT`), then those made from colour
    (:data:`register.represent.FROM_COLOUR`: worth their cost only when the grey levels failed).
    The others: all at once.
    """
    if modality != "auto":
        return [Stage(tuple(names))]
    rest = tuple(n for n in names[1:] if n not in FROM_COLOUR)
    colour = tuple(n for n in names[1:] if n in FROM_COLOUR)
    upright = tuple(n for n in rest if n in UPRIGHT)
    order = (Stage(tuple(names[:1])), Stage(rest), Stage(upright, upright=True), Stage(colour))
    return [s for s in order if s.names]


def search_views(
    pf: Prepared, pm: Prepared, config: RegisterConfig, timer: Timer
) -> tuple[list[View], Found]:
    """Features of the modality's representations and the search on them.

    ``auto`` searches the grey levels first and adds the other grey-level representations
    only when the grey-level result is weak (fewer than ``3 x confident_inliers`` agreeing
    matches). A candidate agrees with at most every ratio-test match, so when the grey levels
    have fewer matches than that, their search cannot be strong and is not run. While the
    result is still weak, the later stages (:func:`stages`: upright descriptors, then the colour
    representations the pair can make) are added one by one; each one's result is kept only
    when its own matches support it (:func:`_own_evidence`): a colour image that is no stained
    section (a fundus photograph) keeps the grey-level result. Upright descriptors are tried only
    when fewer than ``min_inliers`` matches agree with the rotation-invariant result (there is no
    feature evidence); a result they support is never ``ok`` (:func:`register.evaluate.evaluate`):
    it rests on the images sharing their orientation. When still no matches give evidence and
    ``config.views``, affine-simulated views of the grey levels are tried
    (:func:`register.synthesis.retry_views`), kept likewise on their own evidence.
    """
    names = BY_MODALITY[config.modality]
    working = working_model(config)
    strong = _STRONG_SAME * config.confident_inliers
    todo = [(st, available(st.names, pf, pm)) for st in stages(names, config.modality)]
    (first, first_names), *rest = [(st, n) for st, n in todo if n]
    with timer("features"):
        views = find_views(pf, pm, first_names, config, upright=first.upright)
    found = Found(None, None, [])
    if not rest or sum(len(v.matches.query) for v in views) >= strong:
        found = search(views, pf, pm, working, config, timer)
    for i, (stage, stage_names) in enumerate(rest):
        if found.best is not None and found.best.agreeing >= strong:
            break
        if stage.upright and found.best is not None and found.best.agreeing >= config.min_inliers:
            continue  # there is rotation-invariant feature evidence: no need to assume the orientation
        with timer("features"):
            more = find_views(pf, pm, stage_names, config, found=views, upright=stage.upright)
        trial = search([*views, *more], pf, pm, working, config, timer)
        if i == 0 or _own_evidence(more, trial, config):
            views, found = [*views, *more], trial
    gray = next((v for v in views if v.name == "gray" and not v.upright), None)
    if config.views and gray is not None and (found.best is None or found.best.agreeing < config.min_inliers):
        views, found = _with_views(views, gray, found, pf, pm, working, config, timer)
    return views, found


def _with_views(
    views: list[View],
    gray: View,
    found: Found,
    pf: Prepared,
    pm: Prepared,
    working: str,
    config: RegisterConfig,
    timer: Timer,
) -> tuple[list[View], Found]:
    """The search again with the view pair that verified in the view-synthesis retry, kept when
    its own matches support the result (:func:`_own_evidence`); ``found`` with the retry's record."""
    with timer("views"):
        view, retry = retry_views(gray, pf, pm, working, config)
    if view is not None:
        trial = search([*views, view], pf, pm, working, config, timer)
        if _own_evidence([view], trial, config):
            return [*views, view], dataclasses.replace(trial, views=dataclasses.replace(retry, used=True))
    return views, dataclasses.replace(found, views=retry)


def _own_evidence(views: Sequence[View], found: Found, config: RegisterConfig) -> bool:
    """Whether at least ``min_inliers`` of ``views``' own ratio-test matches agree with the best."""
    best = found.best
    return (
        best is not None and agreeing(views, best.matrix, 2 * config.ransac_threshold) >= config.min_inliers
    )
