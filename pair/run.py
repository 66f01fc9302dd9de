"""One image pair from files to a verified homography: read, detect, match, fit (:func:`run_pair`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import ahfd
from ahfd.config import AHFDConfig, MatchConfig
from ahfd.observe import NULL_OBSERVER, Observer
from ahfd.types import Features, Matches
from infra.io import read_image

from .homography import Estimate, HomographyConfig, estimate_homography
from .observe import log_match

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
        AHFD features of each image.
    matches : Matches
        Matches from image 1 (query) to image 2 (train).
    fit : Estimate
        The homography ``x2 ~ H x1`` and its inliers.
    """

    paths: tuple[Path, Path]
    images: tuple[np.ndarray, np.ndarray]
    features: tuple[Features, Features]
    matches: Matches
    fit: Estimate


def run_pair(
    paths: tuple[Path, Path],
    config: AHFDConfig | None = None,
    match_config: MatchConfig | None = None,
    homography: HomographyConfig | None = None,
    observer: Observer = NULL_OBSERVER,
    progress: Callable[[str], None] | None = None,
) -> PairResult:
    """Read, detect, match and fit one image pair.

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
        Called with the name of each of the 5 steps as it starts.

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
    log_match(observer.scoped("match/pair"), images, (f1, f2), matches, fit.H, fit.inliers, fit.verified)
    return PairResult((paths[0], paths[1]), images, (f1, f2), matches, fit)
