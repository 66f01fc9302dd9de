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
from ahfd.views import ViewConfig, ViewSearch, match_views

from .config import RegisterConfig
from .models import fit_robust
from .prepare import Prepared, View

__all__ = ["ViewRetry", "retry_views"]


@dataclass(frozen=True)
class ViewRetry:
    """What the view-synthesis retry did, for the report.

    Attributes
    ----------
    search : ahfd.views.ViewSearch of int
        The steps run (image 1 is the moving image), the view pairs tried and the verifying
        one, whose ``fit`` is its number of inliers.
    used : bool
        Whether the search's result rests on the verifying views (set by the search).
    """

    search: ViewSearch[int]
    used: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The ``views`` entry of ``report.json``."""
        s, found = self.search, self.search.found
        return {
            "verified": found is not None,
            "used": self.used,
            "moving_view": None if found is None else found.views[0].as_dict(),
            "fixed_view": None if found is None else found.views[1].as_dict(),
            "inliers": 0 if found is None else found.fit,
            "tried": s.tried,
            "synthesized": {"moving": s.synthesized[0], "fixed": s.synthesized[1]},
            "steps": list(s.steps),
            "seconds": round(s.seconds, 3),
        }

    def summary(self) -> str:
        """One line for a terminal."""
        s, found = self.search, self.search.found
        head = f"view synthesis: {s.tried} view pairs in {s.seconds:.1f} s"
        if found is None:
            return f"{head}, none verified"
        moving, fixed = found.views
        pair = f"the moving image {moving.label()} against the fixed {fixed.label()} ({found.fit} inliers)"
        use = "used" if self.used else "not used: the search found no more support on it"
        return f"{head}; verified by {pair}, {use}"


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
    if found is None:
        return None, ViewRetry(search)
    fm, ff = found.features
    return View(gray.name, ff, fm, found.matches, synthetic=True), ViewRetry(search)
