"""The view-synthesis retry of a pair whose plain match verified no homography (MODS style).

:func:`retry_with_views` runs :func:`ahfd.views.match_views` with the pair's homography
test, made stricter by :func:`pair.homography.plausible` (many view pairs are judged, so a
fit that passes the inlier count by chance must also be a possible view of a plane), then
refines the verified homography by guided matching (:func:`guided_refit`): the ratio test
that found it keeps few of a tilted view's correct matches.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ahfd.config import AHFDConfig, MatchConfig
from ahfd.types import Features, Matches
from ahfd.views import ViewConfig, ViewSearch, match_views

from .homography import Estimate, HomographyConfig, estimate_homography, plausible

__all__ = [
    "GUIDED_NEIGHBOURS",
    "GUIDED_ROUNDS",
    "ViewRetry",
    "guided_refit",
    "retry_with_views",
    "views_payload",
    "views_summary",
]

#: Nearest descriptors of each image-1 keypoint among which guided matching looks for one that
#: the verified homography puts within the inlier threshold.
GUIDED_NEIGHBOURS = 8
#: Most rounds of guided matching and refitting (each round starts from the last fit, as the
#: local optimisation of LO-RANSAC does); they stop early once the inliers stop growing.
GUIDED_ROUNDS = 4


@dataclass(frozen=True)
class ViewRetry:
    """What view synthesis did for a pair whose plain match failed.

    Attributes
    ----------
    search : ViewSearch of Estimate
        The steps run, the view pairs tried and the verified one, if any.
    plain_matches, plain_inliers : int
        Matches and inliers of the plain match, which verified nothing.
    config : ViewConfig
        The views simulated.
    verified_inliers : int
        Inliers of the verifying view pair's own fit (before :func:`guided_refit`; 0 when
        none verified).
    seconds : float
        Wall time of the whole retry (the view search and the guided refit).
    """

    search: ViewSearch[Estimate]
    plain_matches: int
    plain_inliers: int
    config: ViewConfig
    verified_inliers: int = 0
    seconds: float = 0.0

    @property
    def verified(self) -> bool:
        """Whether a view pair verified a homography."""
        return self.search.found is not None


def retry_with_views(
    images: tuple[np.ndarray, np.ndarray],
    features: tuple[Features, Features],
    plain: tuple[Matches, Estimate],
    views: ViewConfig,
    config: AHFDConfig,
    match_config: MatchConfig,
    homography: HomographyConfig,
) -> tuple[tuple[Features, Features], Matches, Estimate, ViewRetry]:
    """Match synthetic views until one pair verifies a plausible homography.

    Parameters
    ----------
    images : (ndarray, ndarray)
    features : (Features, Features)
        Plain features of both images.
    plain : (Matches, Estimate)
        The plain match and its unverified fit.
    views : ViewConfig
    config, match_config, homography
        The pair's settings.

    Returns
    -------
    features, matches, fit
        Of the verified view pair (features in the original images' pixels, so ``fit.H``
        maps image 1 to image 2 as the plain fit would), the matches and fit those of
        :func:`guided_refit`; the plain ones when none verified.
    retry : ViewRetry
    """
    start = time.perf_counter()
    size = features[0].image_size

    def verify(fa: Features, fb: Features, m: Matches) -> tuple[Estimate, bool]:
        fit = estimate_homography(fa, fb, m, homography)
        return fit, fit.verified and plausible(fit.H, size)

    search = match_views(images, features, verify, views, config, match_config)
    matches, fit = plain
    if search.found is None:
        seconds = time.perf_counter() - start
        return (
            features,
            matches,
            fit,
            ViewRetry(search, len(matches), int(fit.inliers.sum()), views, 0, seconds),
        )
    found = search.found
    refined, refit = guided_refit(found.features, found.matches, found.fit, homography)
    seconds = time.perf_counter() - start
    retry = ViewRetry(
        search, len(matches), int(fit.inliers.sum()), views, int(found.fit.inliers.sum()), seconds
    )
    return found.features, refined, refit, retry


def guided_refit(
    features: tuple[Features, Features], matches: Matches, fit: Estimate, homography: HomographyConfig
) -> tuple[Matches, Estimate]:
    """More matches for a verified homography, and the homography fitted again to them.

    Each image-1 keypoint is matched to the nearest of its :data:`GUIDED_NEIGHBOURS` nearest
    descriptors that the fit puts within ``homography.reproj_threshold`` px, and the
    homography is fitted to those matches; again from that fit, up to :data:`GUIDED_ROUNDS`
    rounds, while the inliers grow (the neighbours are searched once). The guided matches
    agree with the fit by construction, so they refine it but cannot verify it: the result
    keeps ``fit``'s verdict.

    Parameters
    ----------
    features : (Features, Features)
    matches : Matches
        The matches that verified ``fit``.
    fit : Estimate
        Verified, with an ``H``.
    homography : HomographyConfig

    Returns
    -------
    matches, fit
        The guided matches (``ratio``: the chosen distance over the next neighbour's;
        ``tau`` 1) and their fit, of the last round whose fit was plausible and had more
        inliers than the one before; ``matches`` and ``fit`` when no round had.
    """
    fa, fb = features
    if fit.H is None or len(fa) == 0 or len(fb) < 2:
        return matches, fit
    k = min(GUIDED_NEIGHBOURS, len(fb))
    dtype = cv2.CV_32S if fa.norm == cv2.NORM_HAMMING else cv2.CV_32F
    dist, idx = cv2.batchDistance(fa.descriptors, fb.descriptors, dtype, normType=fa.norm, K=k)
    dist = dist.astype(np.float32)
    for _ in range(GUIDED_ROUNDS):
        guided = _guided_matches(fa, fb, dist, idx, fit.H, homography.reproj_threshold)
        refit = estimate_homography(fa, fb, guided, homography)
        if (
            refit.H is None
            or not plausible(refit.H, fa.image_size)
            or refit.inliers.sum() <= fit.inliers.sum()
        ):
            break
        matches, fit = guided, Estimate(refit.H, refit.inliers, fit.verified)
    return matches, fit


def _guided_matches(
    fa: Features,
    fb: Features,
    dist: np.ndarray,
    idx: np.ndarray,
    H: np.ndarray,  # noqa: N803 (a homography)
    threshold: float,
) -> Matches:
    """Each image-1 keypoint to its nearest neighbour (of ``idx``) that ``H`` puts within ``threshold``."""
    projected = cv2.perspectiveTransform(fa.xy.reshape(-1, 1, 2).astype(np.float64), H).reshape(-1, 2)
    near = np.linalg.norm(fb.xy[idx] - projected[:, None, :], axis=2) <= threshold
    query = np.nonzero(near.any(1))[0]
    first = near[query].argmax(1)
    k = idx.shape[1]
    chosen, following = dist[query, first], dist[query, np.minimum(first + 1, k - 1)]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(following > 0, chosen / following, 1.0).astype(np.float32)
    return Matches(query.astype(np.int32), idx[query, first].astype(np.int32), chosen, ratio, 1.0, len(fa))


def views_payload(retry: ViewRetry | None) -> dict[str, Any]:
    """The ``views`` entry of a pair's JSON document.

    Returns
    -------
    dict
        ``{"used": false}`` when no retry ran (the plain fit was verified, or view
        synthesis was off); else ``used`` (true), ``verified``, ``step`` and the verifying
        ``view1``/``view2`` (``{"tilt", "angle"}``; tilt 1 is the image as it is) or None, view pairs
        ``tried``, views ``synthesized`` per image, the ``steps`` run, ``seconds``,
        the inliers of the verifying view pair before guided matching
        (``verified_inliers``), the failed plain match (``plain``) and the ``config``.
    """
    if retry is None:
        return {"used": False}
    s, found = retry.search, retry.search.found
    return {
        "used": True,
        "verified": found is not None,
        "step": found.step if found else None,
        "view1": found.views[0].as_dict() if found else None,
        "view2": found.views[1].as_dict() if found else None,
        "tried": s.tried,
        "synthesized": {"image1": s.synthesized[0], "image2": s.synthesized[1]},
        "steps": list(s.steps),
        "seconds": round(retry.seconds, 3),
        "verified_inliers": retry.verified_inliers,
        "plain": {"matches": retry.plain_matches, "inliers": retry.plain_inliers, "verified": False},
        "config": {
            "tilts": list(retry.config.tilts),
            "rotation_step": retry.config.rotation_step,
            "max_views": retry.config.max_views,
            "max_pairs": retry.config.max_pairs,
            "antialias": retry.config.antialias,
            "steps": list(retry.config.steps),
        },
    }


def views_summary(retry: ViewRetry | None) -> list[str]:
    """One line on the retry for a terminal (none when no retry ran)."""
    if retry is None:
        return []
    s, found = retry.search, retry.search.found
    head = (
        f"view synthesis: plain match unverified ({retry.plain_inliers} inliers of {retry.plain_matches}); "
        f"{s.tried} view pairs in {retry.seconds:.1f} s"
    )
    if found is None:
        return [f"{head}, none verified (steps {', '.join(s.steps)})"]
    v1, v2 = found.views
    return [
        f"{head}; verified in step {found.step}: image 1 {v1.label()}, "
        f"image 2 {v2.label()}, {retry.verified_inliers} inliers "
        f"(the homography's inliers above are of guided matching, which refined it)"
    ]
