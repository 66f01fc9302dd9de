"""The view-synthesis retry of a search that found no feature evidence (MODS style, :mod:`ahfd.views`).

A plane seen from a very different angle (an oblique aerial frame against a map, a document
photographed from the side) is tilted beyond what similarity-invariant descriptors follow.
When no representation's ratio-test matches agree with any candidate, :func:`retry_views`
matches affine-simulated views of the grey levels, the moving image's first, until a view pair
verifies the working model; its features, mapped back into the images' pixels, become one
more view of the search. Pairs with feature evidence never get here, so they pay nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ahfd.types import Features, Matches
from ahfd.views import View as SyntheticView
from ahfd.views import ViewConfig, match_views

from .config import RegisterConfig
from .models import fit_robust
from .prepare import Prepared, View

__all__ = ["ViewRetry", "retry_views"]


@dataclass(frozen=True)
class ViewRetry:
    """What the view-synthesis retry did, for the report.

    Attributes
    ----------
    tried : int
        View pairs matched and judged.
    synthesized : (int, int)
        Synthetic views made of the moving and of the fixed image.
    steps : tuple of str
        The retry steps that ran (keys of :data:`ahfd.views.VIEW_STEPS`; image 1 is the moving
        image).
    seconds : float
    views : (ahfd.views.View, ahfd.views.View) or None
        The moving and the fixed view whose matches verified the working model; None when
        none did.
    inliers : int
        Inliers of that verification (0 when none).
    used : bool
        Whether the search's result rests on those views (set by the search).
    """

    tried: int
    synthesized: tuple[int, int]
    steps: tuple[str, ...]
    seconds: float
    views: tuple[SyntheticView, SyntheticView] | None
    inliers: int = 0
    used: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The ``views`` entry of ``report.json``."""
        return {
            "verified": self.views is not None,
            "used": self.used,
            "moving_view": None if self.views is None else self.views[0].as_dict(),
            "fixed_view": None if self.views is None else self.views[1].as_dict(),
            "inliers": self.inliers,
            "tried": self.tried,
            "synthesized": {"moving": self.synthesized[0], "fixed": self.synthesized[1]},
            "steps": list(self.steps),
            "seconds": round(self.seconds, 3),
        }

    def summary(self) -> str:
        """One line for a terminal."""
        head = f"view synthesis: {self.tried} view pairs in {self.seconds:.1f} s"
        if self.views is None:
            return f"{head}, none verified"
        moving, fixed = (_named(v) for v in self.views)
        use = "used" if self.used else "not used: the search found no more support on it"
        pair = f"the moving image {moving} against the fixed {fixed} ({self.inliers} inliers)"
        return f"{head}; verified by {pair}, {use}"


def _named(view: SyntheticView) -> str:
    if view.tilt == 1.0 and view.angle == 0.0:
        return "as it is"
    return f"tilted by {view.tilt:.3g} at {view.angle:.1f} deg"


def retry_views(
    gray: View, fixed: Prepared, moving: Prepared, working: str, config: RegisterConfig
) -> tuple[View | None, ViewRetry]:
    """Synthetic views of the grey levels until a view pair verifies ``working`` (MODS steps).

    A view pair verifies when a robust fit of the working model to its ratio-test matches (in
    the images' pixels) keeps ``confident_inliers`` of them and does not mirror the image:
    dozens of pairs are judged, and at ``min_inliers`` a pair of unrelated views verified by
    chance on the synthetic oblique pairs of the tests.

    Parameters
    ----------
    gray : View
        The grey-level view of the search (its features are reused for an image as it is).
    fixed, moving : Prepared
    working : str
        The search's working model (:func:`register.search.working_model`).
    config : RegisterConfig

    Returns
    -------
    view : View or None
        Named ``gray``: the verifying view pair's features (matching-resolution pixels of
        the images) and ratio-test matches; None when none verified.
    retry : ViewRetry
    """

    def verify(fm: Features, ff: Features, m: Matches) -> tuple[int, bool]:
        matrix, inliers = fit_robust(fm.xy[m.query], ff.xy[m.train], working, 2 * config.ransac_threshold)
        count = int(np.count_nonzero(inliers))
        kept = matrix is not None and count >= config.confident_inliers and np.linalg.det(matrix[:2, :2]) > 0
        return count, bool(kept)

    search = match_views(
        (moving.gray, fixed.gray),
        (gray.moving, gray.fixed),
        verify,
        ViewConfig(),
        config.features,
        config.match,
        (moving.mask, fixed.mask),
    )
    found = search.found
    retry = ViewRetry(
        search.tried,
        search.synthesized,
        search.steps,
        search.seconds,
        None if found is None else found.views,
        0 if found is None else found.fit,
    )
    if found is None:
        return None, retry
    fm, ff = found.features
    return View(gray.name, ff, fm, found.matches, synthetic=True), retry
