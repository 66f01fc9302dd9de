"""Frozen configuration of every AHFD stage: the one home of each default.

Each stage of the pipeline (paper section 3) has its own dataclass. Fields
whose value is ``None`` are chosen adaptively from the image (paper 3.7) and
the value used is reported in :class:`ahfd.types.Adaptive`. Field names are
unique across the stage configs so that ``AHFD(**options)`` can route a flat
keyword to the stage that owns it.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .descriptors import DESCRIPTOR_TABLE
from .errors import InvalidParameterError

__all__ = [
    "CONTRAST_METHODS",
    "CORNER_METHODS",
    "DESCRIPTORS",
    "AHFDConfig",
    "DescribeConfig",
    "DetectConfig",
    "EntropyConfig",
    "MatchConfig",
    "PreprocessConfig",
]

#: Contrast enhancement choices (paper 3.2).
CONTRAST_METHODS = ("clahe", "equalize", "none")
#: Corner branch choices (paper 3.4).
CORNER_METHODS = ("fast", "harris", "none")
#: Descriptor choices (paper 3.5, plus a binary low-cost path): the names of
#: :data:`ahfd.descriptors.DESCRIPTOR_TABLE`, which validation reads itself.
DESCRIPTORS = tuple(DESCRIPTOR_TABLE)


#: The largest smoothing ``sigma`` in pixels: the adaptive one is at most 2.5, and a kernel
#: much wider only blurs the image away (1e308 exhausted the memory building it).
MAX_SIGMA = 50.0


def _check(ok: bool, name: str, value: Any, expect: str) -> None:
    if not ok:
        raise InvalidParameterError(f"{name}={value!r} is invalid: {expect}")


def _check_types(config: Any) -> None:
    """Reject values whose type does not fit the field (before any comparison)."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        if kind == "bool":
            ok = isinstance(value, (bool, np.bool_))
        elif kind == "int":
            ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
        elif kind.startswith("float"):
            ok = (value is None and "None" in kind) or (
                isinstance(value, (int, float, np.integer, np.floating))
                and not isinstance(value, bool)
                and bool(np.isfinite(value))
            )
        elif kind == "str":
            ok = isinstance(value, str)
        elif kind.startswith("tuple[float, float]"):
            if isinstance(value, list):  # as read from JSON or YAML
                value = tuple(value)
                object.__setattr__(config, f.name, value)
            ok = (
                isinstance(value, tuple)
                and len(value) == 2
                and all(isinstance(v, (int, float, np.integer, np.floating)) for v in value)
            )
        else:
            ok = True
        if not ok:
            raise InvalidParameterError(f"{f.name}={value!r} is invalid: {_expected(kind, value)}")


def _expected(kind: str, value: Any) -> str:
    """What a field of type ``kind`` takes, said against ``value``."""
    number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if kind.startswith("float") and number:  # the type is right: the value is NaN or infinite
        automatic = " (or leave it out for the automatic choice)" if "None" in kind else ""
        return f"give a finite number{automatic}"
    return f"expected {kind}, got {type(value).__name__}"


def _check_choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    _check(value in choices, name, value, f"choose one of {', '.join(choices)}")


@dataclass(frozen=True)
class PreprocessConfig:
    """Paper 3.2: grey conversion, noise-driven Gaussian, contrast enhancement.

    Attributes
    ----------
    sigma : float or None
        Gaussian smoothing sigma in pixels; None derives it from the noise
        estimate as ``clip(sigma_per_noise * noise, *sigma_range)``.
    sigma_per_noise : float
        Pixels of smoothing per unit of noise standard deviation (image in [0, 1]).
    sigma_range : (float, float)
        Bounds of the adaptive sigma; a lower bound of 0 disables smoothing on
        clean images.
    contrast : {"clahe", "equalize", "none"}
        Contrast enhancement method.
    clahe_clip : float
        CLAHE clip limit.
    clahe_tiles : int
        CLAHE tiles per side.
    """

    sigma: float | None = None
    sigma_per_noise: float = 60.0
    sigma_range: tuple[float, float] = (0.0, 2.5)
    contrast: str = "clahe"
    clahe_clip: float = 2.0
    clahe_tiles: int = 8

    def __post_init__(self) -> None:
        _check_types(self)
        _check(
            self.sigma is None or 0 <= self.sigma <= MAX_SIGMA,
            "sigma",
            self.sigma,
            f"use None or 0..{MAX_SIGMA:g} px (the automatic choice is at most {self.sigma_range[1]:g})",
        )
        _check(self.sigma_per_noise >= 0, "sigma_per_noise", self.sigma_per_noise, "use >= 0")
        lo, hi = self.sigma_range
        _check(0 <= lo <= hi, "sigma_range", self.sigma_range, "use (lo, hi) with 0 <= lo <= hi")
        _check_choice("contrast", self.contrast, CONTRAST_METHODS)
        _check(self.clahe_clip > 0, "clahe_clip", self.clahe_clip, "use > 0 (2.0 is typical)")
        _check(self.clahe_tiles >= 1, "clahe_tiles", self.clahe_tiles, "use an integer >= 1")


@dataclass(frozen=True)
class EntropyConfig:
    """Paper 3.3: block entropy, adaptive threshold T_H, per-block budget.

    Attributes
    ----------
    block_size : int
        Side of the non-overlapping square blocks in pixels.
    entropy_bins : int
        Histogram bins for the Shannon entropy (entropy is at most log2(bins)).
    entropy_threshold : float or None
        T_H in bits; None sets ``T_H = max(min_entropy, mean - entropy_k * std)``
        over the image's block entropies.
    entropy_k : float
        How many standard deviations below the mean block entropy T_H sits.
    min_entropy : float
        Floor of the adaptive T_H in bits: flat blocks are never informative.
    keypoints_per_block : float
        Keypoint density: the budget is ``keypoints_per_block`` times the
        number of selected blocks, so it follows the informative area of the
        image rather than its pixel count.
    max_keypoints : int
        Cap of the budget. Each selected block gets a share proportional to
        its entropy (at least one), so strong texture cannot take it all.
    block_budget_slack : float
        A block may hold up to ``slack`` times its proportional share, so the
        budget left unused by weak blocks can go to strong ones.
    """

    block_size: int = 32
    entropy_bins: int = 32
    entropy_threshold: float | None = None
    entropy_k: float = 1.5
    min_entropy: float = 0.5
    keypoints_per_block: float = 8.0
    max_keypoints: int = 4000
    block_budget_slack: float = 3.0

    def __post_init__(self) -> None:
        _check_types(self)
        _check(self.block_size >= 8, "block_size", self.block_size, "use >= 8 px")
        _check(2 <= self.entropy_bins <= 256, "entropy_bins", self.entropy_bins, "use 2..256")
        most = math.log2(self.entropy_bins)  # no block's entropy exceeds it: none would be kept
        _check(
            self.entropy_threshold is None or 0 <= self.entropy_threshold <= most,
            "entropy_threshold",
            self.entropy_threshold,
            f"use None (adaptive) or 0..{most:g} bits (the most {self.entropy_bins} bins hold)",
        )
        _check(self.entropy_k >= 0, "entropy_k", self.entropy_k, "use >= 0")
        _check(self.min_entropy >= 0, "min_entropy", self.min_entropy, "use >= 0 bits")
        _check(self.keypoints_per_block > 0, "keypoints_per_block", self.keypoints_per_block, "use > 0")
        _check(self.max_keypoints >= 1, "max_keypoints", self.max_keypoints, "use >= 1")
        _check(self.block_budget_slack >= 1, "block_budget_slack", self.block_budget_slack, "use >= 1")


@dataclass(frozen=True)
class DetectConfig:
    """Paper 3.4: corners united with Fast-Hessian blobs, duplicates merged.

    Attributes
    ----------
    corners : {"fast", "harris", "none"}
        Corner branch; corners are found on an image pyramid so they have a scale.
    blobs : bool
        Whether the SURF-like Fast-Hessian blob branch runs.
    octaves : int
        Hessian octaves; octave o runs filters 9, 15, 21, 27 on the image
        downsampled by 2**o (scales 1.2 * 2**o * L / 9).
    hessian_threshold : float
        Minimum determinant of Hessian (image in [0, 1]); kept low because the
        entropy budget picks the strongest responses.
    fast_threshold : int
        FAST intensity threshold on the 8-bit preprocessed image.
    corner_levels : int
        Pyramid levels of the corner branch.
    corner_scale_factor : float
        Downsampling factor between corner pyramid levels.
    corner_scale : float
        SURF scale s given to a corner on the finest level (descriptor window 20 s).
    corner_share : float
        Largest share of the keypoint budget that corners may take.
    dedupe_radius : float
        D_t: keypoints closer than ``dedupe_radius * min(s1, s2)`` ...
    dedupe_scale_ratio : float
        ... whose scales differ by less than this factor are duplicates; the
        one with the stronger (branch-normalised) response is kept.
    """

    corners: str = "fast"
    blobs: bool = True
    octaves: int = 4
    hessian_threshold: float = 2e-5
    fast_threshold: int = 15
    corner_levels: int = 4
    corner_scale_factor: float = 1.5
    corner_scale: float = 2.0
    corner_share: float = 0.5
    dedupe_radius: float = 1.0
    dedupe_scale_ratio: float = 1.6

    def __post_init__(self) -> None:
        _check_types(self)
        _check_choice("corners", self.corners, CORNER_METHODS)
        _check(1 <= self.octaves <= 8, "octaves", self.octaves, "use 1..8")
        _check(
            0 <= self.hessian_threshold <= 1,
            "hessian_threshold",
            self.hessian_threshold,
            "use 0..1 (2e-05 is typical; responses of images in [0, 1] stay far below 1)",
        )
        _check(1 <= self.fast_threshold <= 254, "fast_threshold", self.fast_threshold, "use 1..254")
        _check(1 <= self.corner_levels <= 12, "corner_levels", self.corner_levels, "use 1..12")
        _check(self.corner_scale_factor > 1, "corner_scale_factor", self.corner_scale_factor, "use > 1")
        _check(self.corner_scale > 0, "corner_scale", self.corner_scale, "use > 0 px")
        _check(0 <= self.corner_share <= 1, "corner_share", self.corner_share, "use 0..1")
        _check(self.dedupe_radius >= 0, "dedupe_radius", self.dedupe_radius, "use >= 0")
        _check(self.dedupe_scale_ratio >= 1, "dedupe_scale_ratio", self.dedupe_scale_ratio, "use >= 1")
        _check(
            self.blobs or self.corners != "none",
            "blobs",
            self.blobs,
            "with corners='none' the blob branch must stay on, or nothing is detected",
        )


@dataclass(frozen=True)
class DescribeConfig:
    """Paper 3.5: modified SURF descriptor (unit length) or a binary one.

    Attributes
    ----------
    descriptor : str
        A name of :data:`ahfd.descriptors.DESCRIPTOR_TABLE`: ``surf``, 64 floats
        (4x4 subregions of sum dx, dy, abs dx, abs dy), L2-normalised; ``binary``,
        TEBLID (Suarez et al. 2021) on the same keypoints, ``binary_bits`` bits.
    upright : bool
        Skip orientation assignment (faster; no rotation invariance).
    binary_bits : {256, 512}
        Length of the binary descriptor.
    """

    descriptor: str = "surf"
    upright: bool = False
    binary_bits: int = 256

    def __post_init__(self) -> None:
        _check_types(self)
        _check_choice("descriptor", self.descriptor, tuple(DESCRIPTOR_TABLE))
        _check(self.binary_bits in (256, 512), "binary_bits", self.binary_bits, "use 256 or 512")


@dataclass(frozen=True)
class MatchConfig:
    """Paper 3.6: nearest-neighbour ratio test with an adaptive tau.

    Attributes
    ----------
    ratio : float
        tau, the ratio threshold (0.75 in the paper).
    adaptive_ratio : bool
        When fewer than ``min_matches`` pass ``ratio``, raise tau to the ratio
        of the ``min_matches``-th most distinctive match, never above
        ``max_ratio``; the tau used is reported in :class:`ahfd.types.Matches`.
    min_matches : int
        Matches wanted before tau is relaxed.
    max_ratio : float
        Ceiling of the adaptive tau.
    mutual : bool
        Keep only matches that are also nearest neighbours in the other direction.
    """

    ratio: float = 0.75
    adaptive_ratio: bool = True
    min_matches: int = 30
    max_ratio: float = 0.9
    mutual: bool = False

    def __post_init__(self) -> None:
        _check_types(self)
        _check(0 < self.ratio <= 1, "ratio", self.ratio, "use 0 < ratio <= 1 (0.75 is typical)")
        _check(self.min_matches >= 0, "min_matches", self.min_matches, "use >= 0")
        _check(
            self.ratio <= self.max_ratio <= 1,
            "max_ratio",
            self.max_ratio,
            f"the adaptive ceiling must lie between ratio ({self.ratio}) and 1; "
            f"with ratio={self.ratio}, also pass max_ratio >= {self.ratio}",
        )


@dataclass(frozen=True)
class AHFDConfig:
    """Configuration of the whole extraction pipeline (preprocess to describe)."""

    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    entropy: EntropyConfig = field(default_factory=EntropyConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)
    describe: DescribeConfig = field(default_factory=DescribeConfig)

    @classmethod
    def from_options(cls, **options: Any) -> AHFDConfig:
        """Build a config from flat keyword options, e.g. ``max_keypoints=2000``.

        Raises
        ------
        InvalidParameterError
            For an unknown option (with the closest known names) or a bad value.
        """
        return with_options(cls(), **options)

    def options(self) -> dict[str, Any]:
        """Flat ``{option: value}`` view of every field (the inverse of ``from_options``)."""
        return {k: v for part in _parts(self).values() for k, v in dataclasses.asdict(part).items()}


def _parts(config: AHFDConfig) -> dict[str, Any]:
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}


def option_names(config_type: type = AHFDConfig) -> dict[str, str]:
    """Map each flat option name to the stage config field that owns it."""
    owners = {}
    for part in dataclasses.fields(config_type):
        stage = part.default_factory  # each stage field defaults to its config class
        if callable(stage):
            for f in dataclasses.fields(stage()):
                owners[f.name] = part.name
    return owners


def with_options(config: AHFDConfig, **options: Any) -> AHFDConfig:
    """Return ``config`` with flat options replaced in the stages that own them."""
    owners = option_names(type(config))
    unknown = [k for k in options if k not in owners]
    if unknown:
        hints = []
        for k in unknown:
            close = difflib.get_close_matches(k, owners, n=2)
            hints.append(f"{k!r}" + (f" (did you mean {' or '.join(close)}?)" if close else ""))
        raise InvalidParameterError(
            f"unknown option {', '.join(hints)}; known options: {', '.join(sorted(owners))}"
        )
    parts = _parts(config)
    for name in {owners[k] for k in options}:
        mine = {k: v for k, v in options.items() if owners[k] == name}
        parts[name] = dataclasses.replace(parts[name], **mine)
    return type(config)(**parts)
