"""Two images matched: AHFD features, the adaptive ratio test and a verified homography.

What ``ahfd match``, ``ahfd detect`` and ``ahfd demo`` do, usable from Python::

    from pair import run_pair, match_payload, draw_matches

    result = run_pair((Path("a.png"), Path("b.png")))
    result.fit.H, result.fit.verified

Modules: :mod:`pair.homography` (settings and the robust fit), :mod:`pair.run` (files to a
:class:`PairResult`), :mod:`pair.payload` (the JSON documents), :mod:`pair.draw` (drawings),
:mod:`pair.observe` (what a viewer is shown).
"""

from .draw import draw_keypoints, draw_matches
from .homography import ESTIMATORS, Estimate, HomographyConfig, estimate_homography, load_homography
from .payload import features_brief, features_payload, match_payload
from .run import PairResult, run_pair

__all__ = [
    "ESTIMATORS",
    "Estimate",
    "HomographyConfig",
    "PairResult",
    "draw_keypoints",
    "draw_matches",
    "estimate_homography",
    "features_brief",
    "features_payload",
    "load_homography",
    "match_payload",
    "run_pair",
]
