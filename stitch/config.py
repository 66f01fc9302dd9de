"""Frozen configuration of the stitcher: the one home of each default.

:data:`MODES` maps a mode name to the camera model it implies (estimator, bundle
adjuster, default warper, wave correction), as OpenCV's ``Stitcher`` does for its
PANORAMA and SCANS modes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ahfd.config import AHFDConfig, MatchConfig
from ahfd.errors import InvalidParameterError

__all__ = ["ESTIMATORS", "MODES", "SEAM_FINDERS", "WARPERS", "Mode", "StitchConfig"]


@dataclass(frozen=True)
class Mode:
    """The camera model of one stitching mode.

    Attributes
    ----------
    model : {"homography", "affine"}
        Pairwise motion fitted: a homography (rotating camera) or a partial affine
        transform (rotation, uniform scale, shift: a flat scene under a moving scanner).
    estimator : str
        ``cv2.detail`` estimator class that turns pairwise motions into cameras.
    adjuster : str
        ``cv2.detail`` bundle adjuster class that refines them.
    warper : str
        Default projection surface.
    wave_correct : bool
        Whether to straighten the horizon (``cv2.detail.waveCorrect``).
    """

    model: str
    estimator: str
    adjuster: str
    warper: str
    wave_correct: bool


#: Stitching modes by name.
MODES: dict[str, Mode] = {
    "panorama": Mode("homography", "HomographyBasedEstimator", "BundleAdjusterRay", "spherical", True),
    "scans": Mode("affine", "AffineBasedEstimator", "BundleAdjusterAffinePartial", "affine", False),
}
#: Projection surfaces of ``cv2.PyRotationWarper``.
WARPERS = ("spherical", "cylindrical", "plane", "affine")
#: Seam finders: graph cut on colour, dynamic programming on colour, or none (overlap split evenly).
SEAM_FINDERS = ("gc_color", "dp_color", "voronoi")
#: Robust estimators of the pairwise homography, by name.
ESTIMATORS = ("magsac", "ransac")


def _check(ok: bool, name: str, value: object, hint: str) -> None:
    if not ok:
        raise InvalidParameterError(f"{name}={value!r} is invalid: {hint}")


@dataclass(frozen=True)
class StitchConfig:
    """Every choice of the stitcher.

    Attributes
    ----------
    mode : {"panorama", "scans"}
        Camera model (see MODES): a rotating camera, or flat scans.
    warper : str or None
        Projection surface: spherical, cylindrical, plane or affine; the mode's default when None.
    work_megapix : float
        Image area, in megapixels, at which features are found and cameras estimated.
    seam_megapix : float
        Image area, in megapixels, at which exposure and seams are computed.
    compose_megapix : float or None
        Image area, in megapixels, of the composed images; full resolution when None.
    keep_megapix : float
        Decoded inputs stay in memory from loading to compositing while their total area (the
        first image's times their number) is at most this many megapixels; larger sets are read
        again, one image at a time, when composed (bounded memory; arrays are always kept).
    range_width : int or None
        Match each image only with the next ``range_width`` images in input order; all pairs when None.
    estimator : {"magsac", "ransac"}
        Robust estimator of the pairwise homography.
    reproj_threshold : float
        Inlier threshold of the pairwise fit, in pixels at work resolution.
    confidence_threshold : float
        Pairs whose confidence (inliers / (8 + 0.3 matches)) is below this do not join images.
    blend_strength : float
        Width of the multi-band transition, in percent of the panorama's size (0 disables blending).
    seam_finder : str
        Seam finder: gc_color (graph cut), dp_color (dynamic programming) or voronoi.
    exposure_blocks : bool
        Compensate exposure with gains per 32 px block (else one gain per image).
    crop : bool
        Crop the result to a rectangle holding only panorama pixels.
    max_canvas_side : int
        Largest output side in pixels (OpenCV images are limited to 32767).
    max_canvas_megapix : float
        Largest output area in megapixels, a guard against exhausting memory.
    features : AHFDConfig
        AHFD detector configuration; at most 1000 keypoints per work image: pairwise
        matching costs grow with the square of the count, and 1000 (against 2000)
        kept every image of the four public sets while matching 4x less.
    matching : MatchConfig
        AHFD matcher configuration.
    """

    mode: str = "panorama"
    warper: str | None = None
    work_megapix: float = 0.6
    seam_megapix: float = 0.1
    compose_megapix: float | None = None
    keep_megapix: float = 100.0
    range_width: int | None = None
    estimator: str = "magsac"
    reproj_threshold: float = 3.0
    confidence_threshold: float = 1.0
    blend_strength: float = 5.0
    seam_finder: str = "gc_color"
    exposure_blocks: bool = True
    crop: bool = False
    max_canvas_side: int = 32767
    max_canvas_megapix: float = 400.0
    features: AHFDConfig = field(default_factory=lambda: AHFDConfig.from_options(max_keypoints=1000))
    matching: MatchConfig = field(default_factory=MatchConfig)

    def __post_init__(self) -> None:
        _check(self.mode in MODES, "mode", self.mode, f"choose one of {', '.join(MODES)}")
        _check(
            self.warper is None or self.warper in WARPERS,
            "warper",
            self.warper,
            f"choose one of {', '.join(WARPERS)}",
        )
        _check(self.work_megapix > 0, "work_megapix", self.work_megapix, "use > 0 (0.6 is typical)")
        _check(self.seam_megapix > 0, "seam_megapix", self.seam_megapix, "use > 0 (0.1 is typical)")
        _check(
            self.compose_megapix is None or self.compose_megapix > 0,
            "compose_megapix",
            self.compose_megapix,
            "use > 0, or omit it for full resolution",
        )
        _check(
            self.keep_megapix >= 0, "keep_megapix", self.keep_megapix, "use >= 0 (0 reads every file twice)"
        )
        _check(
            self.range_width is None or self.range_width >= 1,
            "range_width",
            self.range_width,
            "use >= 1, or omit it to match all pairs",
        )
        _check(
            self.estimator in ESTIMATORS,
            "estimator",
            self.estimator,
            f"choose one of {', '.join(ESTIMATORS)}",
        )
        _check(
            self.reproj_threshold > 0, "reproj_threshold", self.reproj_threshold, "use > 0 px (3 is typical)"
        )
        _check(self.confidence_threshold >= 0, "confidence_threshold", self.confidence_threshold, "use >= 0")
        _check(0 <= self.blend_strength <= 100, "blend_strength", self.blend_strength, "use 0..100 (percent)")
        _check(
            self.seam_finder in SEAM_FINDERS,
            "seam_finder",
            self.seam_finder,
            f"choose one of {', '.join(SEAM_FINDERS)}",
        )
        _check(0 < self.max_canvas_side <= 32767, "max_canvas_side", self.max_canvas_side, "use 1..32767 px")
        _check(self.max_canvas_megapix > 0, "max_canvas_megapix", self.max_canvas_megapix, "use > 0")

    @property
    def camera(self) -> Mode:
        """The camera model of :attr:`mode`."""
        return MODES[self.mode]

    @property
    def surface(self) -> str:
        """The projection surface used: :attr:`warper` or the mode's default."""
        return self.warper or self.camera.warper

    def replace(self, **changes: object) -> StitchConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
