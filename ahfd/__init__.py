"""AHFD: the Adaptive Hybrid Feature Detector.

Corners (FAST/Harris on a pyramid) united with SURF-like Fast-Hessian blobs,
chosen by an entropy budget after noise-adaptive preprocessing, described by a
modified SURF descriptor (or TEBLID bits) and matched by an adaptive ratio
test. See ``../shared/seed/AHFD-paper.txt``, section 3.

Two interfaces:

- ``ahfd.AHFD(**options)`` and ``ahfd.SURF()`` behave like OpenCV ``Feature2D``.
- ``ahfd.extract(image, config) -> Features`` and ``ahfd.match(f1, f2, config) -> Matches``.
"""

from .config import (
    AHFDConfig,
    DescribeConfig,
    DetectConfig,
    EntropyConfig,
    MatchConfig,
    PreprocessConfig,
)
from .errors import AHFDError, InvalidImageError, InvalidMaskError, InvalidParameterError
from .feature2d import AHFD, SURF
from .match import match, match_descriptors
from .pipeline import extract
from .types import BLOB, CORNER, Adaptive, Features, Matches

__all__ = [
    "AHFD",
    "BLOB",
    "CORNER",
    "SURF",
    "AHFDConfig",
    "AHFDError",
    "Adaptive",
    "DescribeConfig",
    "DetectConfig",
    "EntropyConfig",
    "Features",
    "InvalidImageError",
    "InvalidMaskError",
    "InvalidParameterError",
    "MatchConfig",
    "Matches",
    "PreprocessConfig",
    "extract",
    "match",
    "match_descriptors",
]

__version__ = "0.1.0"
