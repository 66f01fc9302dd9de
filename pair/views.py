"""The view-synthesis retry of a pair whose plain match verified no homography (MODS style).

:func:`retry_with_views` runs :func:`ahfd.views.match_views` with the pair's homography
test, made stricter by :func:`pair.homography.plausible` (many view pairs are judged, so a
fit that passes the inlier count by chance must also be a possible view of a plane).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ahfd.config import AHFDConfig, MatchConfig
from ahfd.types import Features, Matches
from ahfd.views import ViewConfig, ViewSearch, match_views

from .homography import Estimate, HomographyConfig, estimate_homography, plausible

__all__ = ["ViewRetry", "retry_with_views", "views_payload", "views_summary"]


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
    """

    search: ViewSearch[Estimate]
    plain_matches: int
    plain_inliers: int
    config: ViewConfig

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
        maps image 1 to image 2 as the plain fit would); the plain ones when none verified.
    retry : ViewRetry
    """
    size = features[0].image_size

    def verify(fa: Features, fb: Features, m: Matches) -> tuple[Estimate, bool]:
        fit = estimate_homography(fa, fb, m, homography)
        return fit, fit.verified and plausible(fit.H, size)

    search = match_views(images, features, verify, views, config, match_config)
    matches, fit = plain
    retry = ViewRetry(search, len(matches), int(fit.inliers.sum()), views)
    if search.found is None:
        return features, matches, fit, retry
    return search.found.features, search.found.matches, search.found.fit, retry


def views_payload(retry: ViewRetry | None) -> dict[str, Any]:
    """The ``views`` entry of a pair's JSON document.

    Returns
    -------
    dict
        ``{"used": false}`` when no retry ran (the plain fit was verified, or view
        synthesis was off); else ``used`` (true), ``verified``, ``step`` and the verifying ``view1``/``view2``
        (``{"tilt", "angle"}``; tilt 1 is the image as it is) or None, view pairs
        ``tried``, views ``synthesized`` per image, the ``steps`` run, ``seconds``,
        the failed plain match (``plain``) and the ``config``.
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
        "seconds": round(s.seconds, 3),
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


def _view(tilt: float, angle: float) -> str:
    return "as it is" if tilt == 1.0 and angle == 0.0 else f"tilt {tilt:.3g}, rotation {angle:.1f} deg"


def views_summary(retry: ViewRetry | None) -> list[str]:
    """One line on the retry for a terminal (none when no retry ran)."""
    if retry is None:
        return []
    s, found = retry.search, retry.search.found
    head = (
        f"view synthesis: plain match unverified ({retry.plain_inliers} inliers of {retry.plain_matches}); "
        f"{s.tried} view pairs in {s.seconds:.1f} s"
    )
    if found is None:
        return [f"{head}, none verified (steps {', '.join(s.steps)})"]
    v1, v2 = found.views
    return [
        f"{head}; verified in step {found.step}: image 1 {_view(v1.tilt, v1.angle)}, "
        f"image 2 {_view(v2.tilt, v2.angle)}"
    ]
