"""One image pair from files to a verified homography: read, detect, match, fit (:func:`run_pair`),
and, when that verifies nothing, the same on synthetic views (:mod:`pair.views`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import ahfd
from ahfd.config import AHFDConfig, MatchConfig
from ahfd.observe import NULL_OBSERVER, Observer
from ahfd.types import Features, Matches
from ahfd.views import ViewConfig
from infra.io import read_image

from .homography import Estimate, HomographyConfig, estimate_homography
from .observe import log_match
from .views import ViewRetry, retry_with_views

__all__ = ["PairResult", "run_pair"]


@dataclass(frozen=True)
class PairResult:
    """Everything known about one matched image pair.

    Attributes
    ----------
    paths : (Path, Path)
        The two image files.
    images : (ndarray, ndarray)
        As read by :func:`infra.io.read_image` (any depth and channels).
    features : (Features, Features)
        AHFD features of each image; of the verifying views when view synthesis found the
        homography (in the original images' pixels all the same).
    matches : Matches
        Matches from image 1 (query) to image 2 (train).
    fit : Estimate
        The homography ``x2 ~ H x1`` and its inliers.
    views : ViewRetry or None
        The view-synthesis retry, when the plain match verified nothing and it ran.
    """

    paths: tuple[Path, Path]
    images: tuple[np.ndarray, np.ndarray]
    features: tuple[Features, Features]
    matches: Matches
    fit: Estimate
    views: ViewRetry | None = None


def run_pair(
    paths: tuple[Path, Path],
    config: AHFDConfig | None = None,
    match_config: MatchConfig | None = None,
    homography: HomographyConfig | None = None,
    observer: Observer = NULL_OBSERVER,
    progress: Callable[[str], None] | None = None,
    views: ViewConfig | None = ViewConfig(),  # noqa: B008 (frozen: one shared default is safe)
) -> PairResult:
    """Read, detect, match and fit one image pair; on failure, again on synthetic views.

    Parameters
    ----------
    paths : (Path, Path)
        Image 1 and image 2.
    config : AHFDConfig, optional
        Detector settings, the same for both images.
    match_config : MatchConfig, optional
        Ratio test settings.
    homography : HomographyConfig, optional
        Estimator settings.
    observer : Observer, optional
        Receives ``detect/image1``, ``detect/image2`` and ``match/pair``.
    progress : callable(str), optional
        Called with the name of each of the 5 steps as it starts (and of a 6th, the
        view-synthesis retry, when it runs).
    views : ViewConfig or None, optional
        The affine views tried, MODS style, when the plain match verifies no homography;
        None never tries them. A pair whose plain fit is verified does not pay for them.

    Returns
    -------
    PairResult

    Raises
    ------
    AHFDError
        An image cannot be read (naming the file) or a setting is invalid.
    """
    config, match_config = config or AHFDConfig(), match_config or MatchConfig()
    homography = homography or HomographyConfig()
    step = progress or (lambda _: None)
    step(f"reading {paths[0].name}, {paths[1].name}")
    images = (read_image(paths[0]), read_image(paths[1]))
    step(f"detecting in {paths[0].name}")
    f1 = ahfd.extract(images[0], config, observer=observer.scoped("detect/image1"), name=str(paths[0]))
    step(f"detecting in {paths[1].name}")
    f2 = ahfd.extract(images[1], config, observer=observer.scoped("detect/image2"), name=str(paths[1]))
    step("matching")
    matches = ahfd.match(f1, f2, match_config)
    step(f"fitting a homography ({homography.estimator})")
    fit = estimate_homography(f1, f2, matches, homography)
    features, retry = (f1, f2), None
    if views is not None and not fit.verified:
        step("no verified homography: matching synthetic views")
        features, matches, fit, retry = retry_with_views(
            images, features, (matches, fit), views, config, match_config, homography
        )
    log_match(
        observer.scoped("match/pair"), images, features, matches, fit.H, fit.inliers, fit.verified, retry
    )
    return PairResult((paths[0], paths[1]), images, features, matches, fit, retry)
