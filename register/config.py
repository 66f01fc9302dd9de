"""Frozen configuration of the registration: the one home of each default.

The choices come from the tables next to their code: :data:`MODELS` (the motion models,
:mod:`register.models`), :data:`MODALITIES` (:data:`register.represent.BY_MODALITY`);
:data:`REFINEMENTS` and :data:`LOCAL_MODES` are the modes of two stages. :data:`OPTIONS`
gives the type of each option the command line offers, choices read from those tables.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from ahfd.config import AHFDConfig, EntropyConfig, MatchConfig
from ahfd.errors import InvalidParameterError

from .local_models import LOCAL_MODELS
from .models import MODELS
from .represent import BY_MODALITY

__all__ = [
    "LOCAL_MODES",
    "MODALITIES",
    "MODELS",
    "OPTIONS",
    "REFINEMENTS",
    "LocalConfig",
    "PyramidOptions",
    "RegisterConfig",
]

#: ``same``: grey levels match; ``multi``: contrast may invert or change (fundus vs angiography,
#: stains, sensors); ``auto``: try both and keep what the evidence supports.
MODALITIES = tuple(BY_MODALITY)
#: Intensity refinement after the feature fit: ECC, or none. ``auto`` runs ECC when the grey
#: levels or the inverted moving image won, and keeps it only if it raises |NCC|.
REFINEMENTS = ("auto", "ecc", "none")


#: The local (thin-plate spline) refinement: ``auto`` when cross-validation on the inliers says
#: the global model of an ``ok`` result leaves a smooth field, ``on`` whenever there are enough
#: inliers, ``off``.
LOCAL_MODES = ("auto", "on", "off")


#: The largest ``seed``: OpenCV's RNG takes a C int, NumPy's generators a non-negative one.
MAX_SEED = 2**31 - 1


def _check(ok: bool, name: str, value: object, hint: str) -> None:
    if not ok:
        raise InvalidParameterError(f"{name}={value!r} is invalid: {hint}")


def _registration_features() -> AHFDConfig:
    # Registration pairs are small and the evidence is thin (multi-modal pairs keep a few
    # dozen true matches), so allow more keypoints than the detector's default budget.
    return AHFDConfig(entropy=EntropyConfig(max_keypoints=5000))


@dataclass(frozen=True)
class LocalConfig:
    """Options of the local refinement (:mod:`register.local`), on top of the global model.

    Attributes
    ----------
    smoothings : tuple of float
        Spline smoothings tried (coordinates in hundredths of the fixed image's diagonal);
        cross-validation picks one.
    folds : int
        Folds of the cross-validation; at least ``5 * folds`` inliers are needed.
    gate_relative, gate_absolute : float
        ``auto`` uses the spline when its held-out median residual on the inliers is at most
        ``1 - gate_relative`` times the global model's and at least ``gate_absolute``
        full-resolution pixels lower.
    keypoints_per_block : float
        Keypoint budget per entropy block of the dense re-detection (the registration's own
        features keep the default budget, which leaves weak texture without keypoints).
    max_keypoints : int
        Most keypoints per image of the dense re-detection.
    radii : tuple of float
        Search radii (matching-resolution px) of the dense guided rounds, widest first.
    tolerance : float
        A dense match is kept when its residual vector is within this many matching-resolution
        pixels of the median vector of its ``neighbours`` nearest matches.
    neighbours : int
    cells : float
        Matches are averaged per square cell of 1/cells of the diagonal before the spline is fitted.
    """

    smoothings: tuple[float, ...] = (1.0, 10.0, 100.0, 1000.0)
    folds: int = 5
    gate_relative: float = 0.10
    gate_absolute: float = 0.25
    keypoints_per_block: float = 16.0
    max_keypoints: int = 20000
    radii: tuple[float, ...] = (32.0, 16.0, 8.0)
    tolerance: float = 3.0
    neighbours: int = 8
    cells: float = 40.0

    def __post_init__(self) -> None:
        _check(
            len(self.smoothings) > 0 and all(s > 0 for s in self.smoothings),
            "smoothings",
            self.smoothings,
            "give positive smoothings, e.g. (1, 10, 100, 1000)",
        )
        object.__setattr__(self, "smoothings", tuple(float(s) for s in self.smoothings))
        _check(isinstance(self.folds, int) and self.folds >= 2, "folds", self.folds, "give at least 2")
        _check(0 <= self.gate_relative < 1, "gate_relative", self.gate_relative, "give a share in [0, 1)")
        _check(self.gate_absolute >= 0, "gate_absolute", self.gate_absolute, "give pixels >= 0")
        _check(self.keypoints_per_block > 0, "keypoints_per_block", self.keypoints_per_block, "give > 0")
        _check(
            isinstance(self.max_keypoints, int) and self.max_keypoints > 0,
            "max_keypoints",
            self.max_keypoints,
            "give a positive count",
        )
        _check(
            len(self.radii) > 0 and all(r > 0 for r in self.radii),
            "radii",
            self.radii,
            "give positive radii, widest first, e.g. (32, 16, 8)",
        )
        object.__setattr__(self, "radii", tuple(float(r) for r in self.radii))
        _check(self.tolerance > 0, "tolerance", self.tolerance, "give pixels > 0")
        _check(
            isinstance(self.neighbours, int) and self.neighbours >= 3,
            "neighbours",
            self.neighbours,
            "give at least 3",
        )
        _check(self.cells >= 1, "cells", self.cells, "give at least 1")


@dataclass(frozen=True)
class RegisterConfig:
    """Options of :func:`register.register`.

    Attributes
    ----------
    model : str
        auto (the simplest model the correspondences support) or the motion model to fit;
        :data:`register.models.MODELS` lists them, simplest first. ``auto`` refines with the
        affine model, then chooses by GRIC (Torr 1998: capped squared residuals of all correspondences plus
        k log(4 n) for k degrees of freedom): a more general model must explain more than
        its extra parameters cost. Mutual-information results are affine.
    modality : str
        same (grey levels correspond), multi (contrast inverts or changes: fundus vs
        angiography, stains, sensors) or auto (grey levels first, the multi-modal
        representations when their evidence is weak).
    channel : int or None
        Channel used for matching (0 = first, B in BGR; ignored for grey images); None: luminance.
    match_megapix : float
        Images above this size are matched on a pyramid level of about this many
        megapixels; the transform is scaled back to full resolution.
    ransac_threshold : float
        Inlier threshold of the robust fits, in matching-resolution pixels.
    guided_radii : tuple of float
        Search radii (matching-resolution px) of the guided-matching rounds that
        refine each hypothesis, widest first.
    min_inliers : int
        Fewer inliers than this and the result is ``failed``.
    confident_inliers : int
        Fewer than this (but at least ``min_inliers``) gives ``low_confidence``.
    refine : str
        ECC intensity refinement: auto (when the winning representation is the grey levels
        or the inverted moving image, kept when it raises |NCC|), ecc (always tried) or none.
    local : str
        Local refinement for scenes no 3x3 model fits: auto (with ``model="auto"``, on an
        ``ok`` result, when cross-validation on the inliers shows a smooth residual field), on
        (with any model and status but ``failed``) or off.
    local_model : str
        The local model of that refinement (one module each in ``register/local_models``):
        thin_plate_spline, a smoothed thin-plate spline.
    views : bool
        When no representation's matches give evidence, retry on affine-simulated views of the
        grey levels (``ahfd.views``, MODS style): for a viewpoint too oblique for the descriptors.
    seed : int
        Seed of the robust estimators (OpenCV's RNG), so results repeat.
    features : AHFDConfig
        Detector and descriptor options.
    match : MatchConfig
        Ratio-test options of the putative matches.
    local_options : LocalConfig
        Options of the local refinement.
    """

    model: str = "auto"
    modality: str = "auto"
    channel: int | None = None
    match_megapix: float = 1.0
    ransac_threshold: float = 3.0
    guided_radii: tuple[float, ...] = (30.0, 10.0, 6.0)
    min_inliers: int = 12
    confident_inliers: int = 40
    refine: str = "auto"
    local: str = "auto"
    local_model: str = "thin_plate_spline"
    views: bool = True
    seed: int = 0
    features: AHFDConfig = field(default_factory=_registration_features)
    match: MatchConfig = field(default_factory=MatchConfig)
    local_options: LocalConfig = field(default_factory=LocalConfig)

    def __post_init__(self) -> None:
        self._check_choices()
        self._check_matching()
        self._check_evidence()

    def _check_choices(self) -> None:
        _check(
            self.model == "auto" or self.model in MODELS,
            "model",
            self.model,
            f"choose auto or one of {', '.join(MODELS)}",
        )
        _check(
            self.modality in MODALITIES, "modality", self.modality, f"choose one of {', '.join(MODALITIES)}"
        )
        _check(self.refine in REFINEMENTS, "refine", self.refine, f"choose one of {', '.join(REFINEMENTS)}")
        _check(self.local in LOCAL_MODES, "local", self.local, f"choose one of {', '.join(LOCAL_MODES)}")
        _check(isinstance(self.views, bool), "views", self.views, "give True or False")
        _check(
            self.local_model in LOCAL_MODELS,
            "local_model",
            self.local_model,
            f"choose one of {', '.join(LOCAL_MODELS)}",
        )

    def _check_matching(self) -> None:
        _check(
            self.channel is None or (isinstance(self.channel, int) and 0 <= self.channel < 4),
            "channel",
            self.channel,
            "give 0-3 (0 = first channel; B of a BGR image), or leave RegisterConfig.channel out "
            "for luminance",
        )
        _check(
            isinstance(self.match_megapix, (int, float))
            and math.isfinite(self.match_megapix)
            and self.match_megapix > 0.01,
            "match_megapix",
            self.match_megapix,
            "give a size above 0.01 megapixels",
        )
        _check(
            isinstance(self.ransac_threshold, (int, float)) and 0 < self.ransac_threshold <= 50,
            "ransac_threshold",
            self.ransac_threshold,
            "give a pixel distance in (0, 50]",
        )
        _check(
            isinstance(self.guided_radii, (tuple, list)),
            "guided_radii",
            self.guided_radii,
            "give a tuple of pixel radii, widest first, e.g. (30, 10, 6)",
        )
        radii = tuple(self.guided_radii)
        _check(
            all(isinstance(r, (int, float)) and r > 0 for r in radii),
            "guided_radii",
            self.guided_radii,
            "give positive pixel radii, widest first, e.g. (30, 10, 6); () turns guided matching off",
        )
        object.__setattr__(self, "guided_radii", tuple(float(r) for r in radii))

    def _check_evidence(self) -> None:
        _check(
            isinstance(self.min_inliers, int) and self.min_inliers >= 4,
            "min_inliers",
            self.min_inliers,
            "give at least 4 (a homography needs 4 points)",
        )
        _check(
            isinstance(self.confident_inliers, int) and self.confident_inliers >= self.min_inliers,
            "confident_inliers",
            self.confident_inliers,
            f"give at least min_inliers={self.min_inliers}",
        )
        _check(
            isinstance(self.seed, int) and 0 <= self.seed <= MAX_SEED,
            "seed",
            self.seed,
            f"give a whole number from 0 to {MAX_SEED}",
        )
        _check(
            isinstance(self.features, AHFDConfig),
            "features",
            type(self.features).__name__,
            "give an ahfd.AHFDConfig",
        )
        _check(
            isinstance(self.match, MatchConfig),
            "match",
            type(self.match).__name__,
            "give an ahfd.MatchConfig",
        )
        _check(
            isinstance(self.local_options, LocalConfig),
            "local_options",
            type(self.local_options).__name__,
            "give a register.config.LocalConfig",
        )

    @property
    def wants_local(self) -> bool:
        """Whether a local model is wanted: ``local="on"``, or ``"auto"`` with the model chosen
        too (a model asked for is what the user wants)."""
        return self.local == "on" or (self.local == "auto" and self.model == "auto")

    def replace(self, **changes: Any) -> RegisterConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


#: The choices of ``RegisterConfig.model``.
MODEL_CHOICES = ("auto", *MODELS)
#: The type of each option of :class:`RegisterConfig` that the command line offers (its help is
#: the field's entry in the class's "Attributes" section); choices come from the tables.
OPTIONS: dict[str, Any] = {
    "model": Literal[MODEL_CHOICES],
    "modality": Literal[MODALITIES],
    "channel": int | None,
    "match_megapix": float,
    "ransac_threshold": float,
    "min_inliers": int,
    "confident_inliers": int,
    "refine": Literal[REFINEMENTS],
    "local": Literal[LOCAL_MODES],
    "local_model": Literal[tuple(LOCAL_MODELS)],
    "views": bool,
    "seed": int,
}


@dataclass(frozen=True)
class PyramidOptions:
    """Options of :func:`register_pyramid` (the registration's own are its ``RegisterConfig``).

    Attributes
    ----------
    budget_pixels : float
        The coarse stage registers the finest level of each image with at most this many pixels.
    patches : int
        Patches of the refinement, spread over the fixed image on a grid of about this many cells
        (one patch per cell, where it has the most texture).
    patch_side : int
        Side of a patch, level-0 pixels.
    rounds : int
        Rounds of refinement (measure the patches, refit); 0 keeps the coarse transform.
    min_response : float
        Phase-correlation peaks weaker than this are rejected (``cv2.phaseCorrelate``'s response).
    max_shift : float
        Residual shifts longer than this share of ``patch_side`` are rejected.
    min_texture : float
        Cells whose best patch has less gradient energy than this share of the cells' 90th
        percentile are skipped (glass around tissue, water, sky).
    """

    budget_pixels: float = 4e6
    patches: int = 64
    patch_side: int = 512
    rounds: int = 2
    min_response: float = 0.05
    max_shift: float = 0.25
    min_texture: float = 0.1

    def __post_init__(self) -> None:
        _check(self.budget_pixels >= 1e4, "budget_pixels", self.budget_pixels, "give at least 1e4 pixels")
        _check(
            isinstance(self.patches, int) and self.patches >= 4, "patches", self.patches, "give at least 4"
        )
        _check(
            isinstance(self.patch_side, int) and self.patch_side >= 32,
            "patch_side",
            self.patch_side,
            "give at least 32 pixels, e.g. 512",
        )
        _check(isinstance(self.rounds, int) and self.rounds >= 0, "rounds", self.rounds, "give 0 or more")
        _check(0 <= self.min_response < 1, "min_response", self.min_response, "give a value in [0, 1)")
        _check(0 < self.max_shift <= 0.5, "max_shift", self.max_shift, "give a share in (0, 0.5]")
        _check(0 <= self.min_texture < 1, "min_texture", self.min_texture, "give a share in [0, 1)")
