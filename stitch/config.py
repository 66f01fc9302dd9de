"""Frozen configuration of the stitcher: the one home of each default.

Every choice is a key of the table next to its code, which the validation here, the CLI
(:data:`OPTIONS`) and the docs read: :data:`stitch.cameras.MODES`,
:data:`stitch.warp.SURFACES`, :data:`stitch.pairs.ESTIMATORS`,
:data:`stitch.exposure.COMPENSATORS`, :data:`stitch.seam.FINDERS`,
:data:`stitch.blend.BLENDERS` and :data:`stitch.tiled.TILED_MODES`.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any, Literal

from ahfd.config import AHFDConfig, MatchConfig
from ahfd.errors import InvalidParameterError

from .blend import BLENDERS
from .cameras import MODES, Mode
from .exposure import COMPENSATORS
from .pairs import ESTIMATORS
from .seam import FINDERS
from .tiled import TILED_MODES
from .warp import SURFACES

__all__ = ["ESTIMATORS", "MODES", "OPTIONS", "SEAM_FINDERS", "WARPERS", "Mode", "StitchConfig"]

#: Names ``warper`` takes (the keys of :data:`stitch.warp.SURFACES`).
WARPERS = tuple(SURFACES)
#: Names ``seam_finder`` takes (the keys of :data:`stitch.seam.FINDERS`).
SEAM_FINDERS = tuple(FINDERS)


def _flag(name: str) -> str:
    """How the user names a field: its CLI flag if it has one, else the field's name."""
    return "--" + name.replace("_", "-") if name in OPTIONS else name


def _check(ok: bool, name: str, value: object, hint: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):  # inf passed "> 0" and ran as a size
        ok, hint = False, f"give a finite number; {hint}"
    if not ok:
        raise InvalidParameterError(f"{_flag(name)} {value!r} is invalid: {hint}")


def _check_choice(name: str, value: object, choices: Collection[str]) -> None:
    """``value`` must be one of ``choices``; the message suggests the closest ones."""
    if isinstance(value, str) and value in choices:
        return
    close = difflib.get_close_matches(value, list(choices), n=2) if isinstance(value, str) else []
    guess = f" (did you mean {' or '.join(close)}?)" if close else ""
    _check(False, name, value, f"choose one of {', '.join(choices)}{guess}")


def _choices(table: Collection[str]) -> str:
    return ", ".join(f'"{k}"' for k in table)


@dataclass(frozen=True)
class StitchConfig:
    """Every choice of the stitcher.

    Attributes
    ----------
    mode : {%(modes)s}
        Camera model: a rotating camera, or flat scans; see :data:`stitch.cameras.MODES`.
    warper : {%(warpers)s} or None
        Projection surface, by OpenCV's name or Hugin's; the mode's default when None; see
        :data:`stitch.warp.SURFACES`.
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
    estimator : {%(estimators)s}
        Robust estimator of the pairwise homography; see :data:`stitch.pairs.ESTIMATORS`.
    reproj_threshold : float
        Inlier threshold of the pairwise fit, in pixels at work resolution.
    confidence_threshold : float
        Pairs whose confidence (inliers / (8 + 0.3 matches)) is below this do not join images.
    exposure : {%(compensators)s}
        Exposure compensation: gains per image or 32 px block, for all channels or each; see
        :data:`stitch.exposure.COMPENSATORS`.
    seam_finder : {%(finders)s}
        Where each image gives way to the next; see :data:`stitch.seam.FINDERS`.
    blender : {%(blenders)s}
        How the images are merged along their seams; see :data:`stitch.blend.BLENDERS`.
    blend_strength : float
        Width of the blender's transition, in percent of the panorama's size (0 disables blending).
    crop : bool
        Crop the result to a rectangle holding only panorama pixels.
    max_canvas_side : int
        Largest output side in pixels (OpenCV images are limited to 32767).
    max_canvas_megapix : float
        Largest output area in megapixels, a guard against exhausting memory.
    tiled : {%(tiled)s}
        Compose the panorama tile by tile into a tiled, pyramidal TIFF (bounded memory, any
        size): "auto" when the canvas is over max_canvas_side or max_canvas_megapix, "on"
        always, "off" never; see :data:`stitch.tiled.TILED_MODES`.
    tile_size : int
        Side, in pixels, of the blocks composed at once when tiled (a multiple of 16).
    views : bool
        When the plain matches leave an image out, match its pairs again on affine-simulated
        views (tilts and rotations as in ASIFT, ``ahfd.views``), for views too oblique for the
        descriptors; see :mod:`stitch.views`.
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
    exposure: str = "gain_blocks"
    seam_finder: str = "gc_color"
    blender: str = "multiband"
    blend_strength: float = 5.0
    crop: bool = False
    max_canvas_side: int = 32767
    max_canvas_megapix: float = 400.0
    tiled: str = "auto"
    tile_size: int = 2048
    views: bool = True
    features: AHFDConfig = field(default_factory=lambda: AHFDConfig.from_options(max_keypoints=1000))
    matching: MatchConfig = field(default_factory=MatchConfig)

    def __post_init__(self) -> None:
        _check_choice("mode", self.mode, MODES)
        if self.warper is not None:
            _check_choice("warper", self.warper, SURFACES)
        _check_choice("estimator", self.estimator, ESTIMATORS)
        _check_choice("exposure", self.exposure, COMPENSATORS)
        _check_choice("seam_finder", self.seam_finder, FINDERS)
        _check_choice("blender", self.blender, BLENDERS)
        _check_choice("tiled", self.tiled, TILED_MODES)
        _check(isinstance(self.views, bool), "views", self.views, "give True or False")
        _check(
            isinstance(self.tile_size, int) and self.tile_size >= 16 and self.tile_size % 16 == 0,
            "tile_size",
            self.tile_size,
            "use a multiple of 16 px (2048 is typical)",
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
            self.reproj_threshold > 0, "reproj_threshold", self.reproj_threshold, "use > 0 px (3 is typical)"
        )
        _check(self.confidence_threshold >= 0, "confidence_threshold", self.confidence_threshold, "use >= 0")
        _check(0 <= self.blend_strength <= 100, "blend_strength", self.blend_strength, "use 0..100 (percent)")
        _check(0 < self.max_canvas_side <= 32767, "max_canvas_side", self.max_canvas_side, "use 1..32767 px")
        _check(self.max_canvas_megapix > 0, "max_canvas_megapix", self.max_canvas_megapix, "use > 0")

    @property
    def camera(self) -> Mode:
        """The camera model of :attr:`mode`."""
        return MODES[self.mode]

    @property
    def surface(self) -> str:
        """The ``cv2.PyRotationWarper`` type used: :attr:`warper`'s, or the mode's default's."""
        return SURFACES[self.warper or self.camera.warper].opencv

    def replace(self, **changes: Any) -> StitchConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


# The choices in the docstring are the tables' keys (the CLI's help is read from it).
StitchConfig.__doc__ = (StitchConfig.__doc__ or "") % {
    "modes": _choices(MODES),
    "warpers": _choices(SURFACES),
    "estimators": _choices(ESTIMATORS),
    "compensators": _choices(COMPENSATORS),
    "finders": _choices(FINDERS),
    "blenders": _choices(BLENDERS),
    "tiled": _choices(TILED_MODES),
}

#: The fields the CLI offers as flags (``--work-megapix`` for ``work_megapix``), in their help's
#: order, with the flag's type: a choice is a ``Literal`` of its table's keys.
OPTIONS: dict[str, Any] = {
    "mode": Literal[tuple(MODES)],
    "warper": Literal[tuple(SURFACES)] | None,
    "work_megapix": float,
    "compose_megapix": float | None,
    "range_width": int | None,
    "crop": bool,
    "exposure": Literal[tuple(COMPENSATORS)],
    "seam_finder": Literal[tuple(FINDERS)],
    "blender": Literal[tuple(BLENDERS)],
    "blend_strength": float,
    "tiled": Literal[tuple(TILED_MODES)],
    "views": bool,
}
