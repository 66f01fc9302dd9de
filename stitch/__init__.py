"""Panorama and scan stitching on AHFD features (issue 4).

``Stitcher(config).stitch(images) -> (panorama, StitchReport)``;
``Stitcher(config).stitch_to(path, images) -> StitchReport`` writes it, tile by tile when it is
bigger than memory (:mod:`~stitch.tiled`). The modules are the stages, in order:
:mod:`~stitch.load`, :mod:`~stitch.pairs`, :mod:`~stitch.cameras`,
:mod:`~stitch.warp`, :mod:`~stitch.exposure`, :mod:`~stitch.seam`, :mod:`~stitch.blend`
(with :mod:`~stitch.compose`), :mod:`~stitch.crop`; :mod:`~stitch.stitcher` runs them and
``docs/stitch.md`` gives the user's view.
"""

from .blend import BLENDERS
from .config import MODES, OPTIONS, WARPERS, Mode, StitchConfig
from .errors import StitchError
from .exposure import COMPENSATORS
from .load import to_bgr8
from .seam import FINDERS
from .stitcher import Stitcher, check_tiled, stitch
from .tiled import TILED_MODES
from .types import Dropped, PairInfo, StitchReport, ViewRetry
from .warp import SURFACES

__all__ = [
    "BLENDERS",
    "COMPENSATORS",
    "FINDERS",
    "MODES",
    "OPTIONS",
    "SURFACES",
    "TILED_MODES",
    "WARPERS",
    "Dropped",
    "Mode",
    "PairInfo",
    "StitchConfig",
    "StitchError",
    "StitchReport",
    "Stitcher",
    "ViewRetry",
    "check_tiled",
    "stitch",
    "to_bgr8",
]
