"""Second surfaces: candidates fitted to the ratio-test matches that the winner leaves.

A scene with relief (a roof above the ground, a canopy above the soil) gives two homographies.
The search's hypotheses are robust fits to all of a representation's matches, and the first
guided round (``guided_radii[0]``, 30 px) draws any start within its reach to the better
supported surface, so the second surface is seldom a candidate: on ``skimage.data.gravel()``
with a smooth 30 px step between its halves, every candidate lay on one half, and the result
was ``ok`` with the other half 30 px off. Fitted to the matches the winner leaves and refined
from the second radius on, the other half is a candidate; it then raises the doubt "a
different transform is almost as well supported" (:func:`register.evaluate.rivals`), which
the local model answers (:func:`register.local_stage.second_surface`).

Transforms map moving to fixed pixels at matching resolution.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np

from .config import RegisterConfig
from .models import fit_robust, residuals
from .prepare import View
from .search import Candidate, Hypothesis, Origin, refine_guided

__all__ = ["leftovers"]


def leftovers(
    views: Sequence[View], best: Candidate, model: str, config: RegisterConfig
) -> tuple[Candidate, ...]:
    """Candidates fitted to the ratio-test matches that ``best`` leaves, one per view at most.

    Only for a winner with ``confident_inliers`` agreeing matches: a rival needs 0.8 of its
    support, which the chance agreements among a thin winner's leftovers would reach.

    Parameters
    ----------
    views : sequence of View
        The representations the winner's support is counted on (matching resolution).
    best : Candidate
        The winner.
    model : str
        The search's working model (:func:`register.search.working_model`).
    config : RegisterConfig

    Returns
    -------
    tuple of Candidate
        Each view's robust homography of the matches more than 2 ``ransac_threshold`` from
        ``best``, refined by the guided rounds after the first (which would reach back to
        ``best``); empty when the winner is thin, when there is one guided radius only, or
        when the leftovers have fewer than ``min_inliers`` inliers.
    """
    if best.agreeing < config.confident_inliers or len(config.guided_radii) < 2:
        return ()  # with one guided radius, the refinement would reach back to ``best``
    narrow = dataclasses.replace(config, guided_radii=config.guided_radii[1:])
    found = []
    for view in views:
        src, dst = view.putative()
        rest = residuals(best.matrix, src, dst) > 2 * config.ransac_threshold
        if np.count_nonzero(rest) < config.min_inliers:
            continue
        cv2.setRNGSeed(config.seed)  # OpenCV's RNG is per thread: seed it where the fit runs
        matrix, inliers = fit_robust(src[rest], dst[rest], "homography", config.ransac_threshold)
        if matrix is None or np.count_nonzero(inliers) < config.min_inliers:
            continue
        start = Hypothesis(Origin.LEFTOVERS, matrix, view.name, view.upright, view.synthetic)
        candidate = refine_guided(views, start, model, narrow)
        if candidate is not None:
            found.append(candidate)
    return tuple(found)
