"""The one table of compared methods: name -> :class:`Method` (label, factory, settings, baseline).

Every factory returns an object with OpenCV's ``Feature2D`` interface
(``detectAndCompute(image, mask)`` and ``defaultNorm()``); the benchmark
drives all of them through the same matcher, with the norm the method's own
``defaultNorm()`` gives, and the same RANSAC (:mod:`bench.evaluate`), so only
the detector and descriptor differ. Tables, figures, the command line's
choices and its help read this table; adding a method is one entry here.

Settings are OpenCV's defaults unless listed in ``Method.settings``; nothing
here was tuned on the evaluation images.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import cv2
import numpy as np

import ahfd

__all__ = ["METHODS", "DetectDescribe", "Feature2DLike", "Method", "create", "is_baseline", "split_known"]


class Feature2DLike(Protocol):
    """What the benchmark needs of a method (OpenCV ``Feature2D`` subset)."""

    def detectAndCompute(  # noqa: N802 (OpenCV's name)
        self, image: np.ndarray, mask: np.ndarray | None, /
    ) -> tuple[Sequence[cv2.KeyPoint], np.ndarray | None]: ...

    def defaultNorm(self) -> int: ...  # noqa: N802


class DetectDescribe:
    """A detector and a separate descriptor extractor joined as one ``Feature2D``.

    Parameters
    ----------
    detector : cv2.Feature2D
        Provides ``detect``.
    extractor : cv2.Feature2D
        Provides ``compute`` and ``defaultNorm``; it may drop keypoints it
        cannot describe (BRIEF drops those near the border).
    """

    def __init__(self, detector: Any, extractor: Any) -> None:
        self.detector = detector
        self.extractor = extractor

    def detectAndCompute(  # noqa: N802
        self, image: np.ndarray, mask: np.ndarray | None = None
    ) -> tuple[Sequence[cv2.KeyPoint], np.ndarray | None]:
        """Detect with ``detector``, describe with ``extractor``."""
        keypoints = self.detector.detect(image, mask)
        return self.extractor.compute(image, keypoints)

    def defaultNorm(self) -> int:  # noqa: N802
        """The extractor's norm."""
        return int(self.extractor.defaultNorm())


@dataclass(frozen=True)
class Method:
    """One compared method.

    Attributes
    ----------
    label : str
        Name shown in tables and figures.
    factory : callable
        ``() -> Feature2DLike``; called inside the worker.
    settings : str
        Non-default settings and provenance, printed in the report.
    baseline : bool
        A method AHFD is compared against (False: an AHFD variant, the subject of the
        comparison: drawn with solid lines, and ranked against the baselines in the report).
    """

    label: str
    factory: Callable[[], Feature2DLike]
    settings: str
    baseline: bool = True


def _fast_brief() -> DetectDescribe:
    return DetectDescribe(
        cv2.FastFeatureDetector.create(), cv2.xfeatures2d.BriefDescriptorExtractor.create(32)
    )


def _harris_brief() -> DetectDescribe:
    detector = cv2.GFTTDetector.create(maxCorners=5000, useHarrisDetector=True)
    return DetectDescribe(detector, cv2.xfeatures2d.BriefDescriptorExtractor.create(32))


#: name -> Method. Order is the order of tables and figures.
METHODS: dict[str, Method] = {
    "ahfd": Method(
        "AHFD", lambda: ahfd.AHFD(), "ahfd.AHFD() defaults (SURF-64 float descriptor)", baseline=False
    ),
    "ahfd-binary": Method(
        "AHFD (binary)",
        lambda: ahfd.AHFD(descriptor="binary"),
        'ahfd.AHFD(descriptor="binary") (256-bit binary descriptor)',
        baseline=False,
    ),
    "sift": Method("SIFT", lambda: cv2.SIFT.create(), "cv2.SIFT_create() defaults"),
    "surf": Method(
        "SURF (project impl.)",
        lambda: ahfd.SURF(),
        "ahfd.SURF(): the project's own SURF (OpenCV's is not in the wheels), hessian threshold 100",
    ),
    "orb": Method("ORB", lambda: cv2.ORB.create(nfeatures=5000), "cv2.ORB_create(nfeatures=5000)"),
    "brisk": Method(
        "BRISK", lambda: cv2.xfeatures2d.BRISK.create(), "cv2.xfeatures2d.BRISK_create() defaults"
    ),
    "fast-brief": Method(
        "FAST+BRIEF",
        _fast_brief,
        "cv2.FastFeatureDetector_create() (threshold 10, non-max suppression)"
        " + BRIEF 32 bytes (no orientation)",
    ),
    "harris-brief": Method(
        "Harris+BRIEF",
        _harris_brief,
        "cv2.GFTTDetector_create(maxCorners=5000, useHarrisDetector=True) + BRIEF 32 bytes (no orientation)",
    ),
    "akaze": Method(
        "AKAZE", lambda: cv2.xfeatures2d.AKAZE.create(), "cv2.xfeatures2d.AKAZE_create() defaults"
    ),
}


def split_known(names: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Split method names into (known, unknown), each in the given order, without duplicates."""
    unique = tuple(dict.fromkeys(names))
    return tuple(n for n in unique if n in METHODS), tuple(n for n in unique if n not in METHODS)


def create(name: str) -> Feature2DLike:
    """A fresh instance of method ``name``.

    Raises
    ------
    KeyError
        With the known names, for an unknown ``name``.
    """
    if name not in METHODS:
        raise KeyError(f"unknown method {name!r}; known methods: {', '.join(METHODS)}")
    return METHODS[name].factory()


def is_baseline(name: str) -> bool:
    """Whether method ``name`` is a baseline (see :attr:`Method.baseline`); names not in the table are."""
    return name not in METHODS or METHODS[name].baseline
