"""Panorama and scan stitching on AHFD features (issue 4).

``Stitcher(config).stitch(images) -> (panorama, StitchReport)``; see :mod:`stitch.pipeline`
for the stages and ``docs/stitch.md`` for the user's view.
"""

from .config import MODES, WARPERS, Mode, StitchConfig
from .errors import StitchError
from .pipeline import Stitcher, stitch, to_bgr8
from .types import Dropped, PairInfo, StitchReport

__all__ = [
    "MODES",
    "WARPERS",
    "Dropped",
    "Mode",
    "PairInfo",
    "StitchConfig",
    "StitchError",
    "StitchReport",
    "Stitcher",
    "stitch",
    "to_bgr8",
]
