"""The first stages: inputs checked, each image at matching resolution with its content mask,
and the features of both images in each representation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar

import cv2
import numpy as np

import ahfd
from ahfd.config import AHFDConfig
from ahfd.image import check_image, validate_mask
from ahfd.pipeline import extract_at
from ahfd.types import Features, Matches

from .config import RegisterConfig
from .errors import RegisterError
from .geometry import resize_matrix
from .represent import FROM_COLOUR, REPRESENTATIONS, colour, content_mask, luminance

T = TypeVar("T")

__all__ = [
    "Prepared",
    "View",
    "available",
    "check_pair",
    "check_points",
    "colour_layout",
    "find_views",
    "made_once",
    "pooled",
    "prepare",
    "represent",
    "to_full",
    "to_match",
]


#: Representations whose fixed image is the fixed grey levels themselves (``REPRESENTATIONS``).
_KEEPS_FIXED = ("gray", "inverted")


@dataclass(frozen=True)
class Prepared:
    """One image at matching resolution.

    Attributes
    ----------
    gray : (h, w) uint8
    mask : (h, w) uint8
        Content (255) where the image may be matched: the user's mask and the automatic one.
    scale : float
        Matching resolution over full resolution.
    size : (int, int)
        Full-resolution (height, width).
    source : ndarray or None
        The input image at full resolution when it has colour and no ``channel`` was asked for
        (the colour representations, :data:`register.represent.FROM_COLOUR`, are made from it
        when tried); None otherwise.
    made : dict
        What was made from this (fixed) image and a moving one, by name (:func:`represent`,
        :func:`register.search.hypotheses`, the flattened grey levels of
        :func:`register.refine.mi_overlap`): the moving image it was made with and the result.
    """

    gray: np.ndarray
    mask: np.ndarray
    scale: float
    size: tuple[int, int]
    source: np.ndarray | None = None
    made: dict[str, tuple[Prepared, Any]] = field(default_factory=dict, compare=False, repr=False)

    @property
    def has_colour(self) -> bool:
        """Whether the colour representations can be made."""
        return self.source is not None

    def colour(self) -> np.ndarray:
        """The colour at matching resolution, BGR float32 in [0, 1] ((h, w, 3)).

        Raises
        ------
        RegisterError
            When the image has no colour (:attr:`has_colour`).
        """
        bgr = None if self.source is None else colour(self.source)
        if bgr is None:
            raise RegisterError("the image has no colour; colour representations need a BGR image")
        if bgr.shape[:2] != self.gray.shape:
            bgr = cv2.resize(bgr, self.gray.shape[::-1], interpolation=cv2.INTER_AREA)
        return bgr


@dataclass(eq=False)
class View:
    """Features of both images in one representation and their ratio-test matches.

    ``upright``: the descriptors were computed without orientation (:func:`find_views`);
    ``synthetic``: the features are those of affine-simulated views of the images, mapped back
    into their pixels (:mod:`register.synthesis`).
    """

    name: str
    fixed: Features
    moving: Features
    matches: Matches
    upright: bool = False
    synthetic: bool = False

    def putative(self) -> tuple[np.ndarray, np.ndarray]:
        """(src moving, dst fixed) points of the ratio-test matches."""
        return self.moving.xy[self.matches.query], self.fixed.xy[self.matches.train]


def pooled(views: Sequence[View]) -> tuple[np.ndarray, np.ndarray]:
    """The ratio-test matches of every view in one set: (src moving, dst fixed), (N, 2) each."""
    src, dst = zip(*(v.putative() for v in views), strict=True)
    return np.concatenate(src), np.concatenate(dst)


#: ``check_pair``'s ``channel`` when it is not known yet: any channel count is taken.
ANY_CHANNEL = -1


def check_pair(
    fixed: object,
    moving: object,
    names: tuple[str, str] = ("fixed", "moving"),
    channel: int | None = ANY_CHANNEL,
) -> tuple[np.ndarray, np.ndarray]:
    """The two inputs, checked as every entry point checks an image (:func:`ahfd.image.check_image`:
    an array, its layout, dtype, size and finite values, with the same messages).

    An image of more channels than grey, BGR or BGRA is refused when ``channel`` is None (the
    luminance is registered), else checked on its first channel: ``channel`` picks the one
    registered, which is checked again when it is taken.

    Parameters
    ----------
    fixed, moving : ndarray
    names : (str, str)
        How the messages call them (their files, for the command line).
    channel : int or None
        ``RegisterConfig.channel``; :data:`ANY_CHANNEL` when not known yet.

    Raises
    ------
    ahfd.InvalidImageError
        Naming the image as ``names`` do.
    """
    return _checked(fixed, names[0], channel), _checked(moving, names[1], channel)


def _checked(image: object, name: str, channel: int | None) -> np.ndarray:
    """``image`` as given (a single channel axis kept), once :func:`check_image` took it."""
    many = isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] not in (0, 1, 3, 4)
    if many and channel is not None and isinstance(image, np.ndarray):
        check_image(image[:, :, 0], name)
        return image
    checked = check_image(image, name)  # raises unless an array
    return image if isinstance(image, np.ndarray) else checked


def check_points(points: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Corresponding (fixed, moving) points as two (N, 2) float64 arrays of finite values.

    Raises
    ------
    RegisterError
    """
    pf, pm = (np.asarray(p, np.float64) for p in points)
    if pf.ndim != 2 or pm.ndim != 2 or pf.shape[1] != 2 or pm.shape[1] != 2:
        raise RegisterError(f"points must be two (N, 2) arrays of x, y; got shapes {pf.shape} and {pm.shape}")
    if len(pf) != len(pm):
        raise RegisterError(
            f"{len(pf)} fixed points but {len(pm)} moving points; row i of both files must be the same point"
        )
    if not (np.all(np.isfinite(pf)) and np.all(np.isfinite(pm))):
        raise RegisterError("points contain non-finite values (NaN or inf); remove or fix those rows")
    return pf, pm


def prepare(image: np.ndarray, mask: np.ndarray | None, config: RegisterConfig, name: str) -> Prepared:
    """Grey levels (luminance or ``config.channel``) at matching resolution and the content mask."""
    if config.channel is not None and image.ndim == 3 and config.channel >= image.shape[2]:
        raise RegisterError(
            f"{name}: channel={config.channel} but the image has {image.shape[2]} channels; "
            f"choose 0-{image.shape[2] - 1}, or leave RegisterConfig.channel out for luminance"
        )
    gray = luminance(image, config.channel, name)
    size = (int(gray.shape[0]), int(gray.shape[1]))
    user = validate_mask(mask, size, f"{name} mask")
    if user is not None and not np.any(user):
        raise RegisterError(
            f"{name} mask covers nothing; give a mask that is non-zero where the image may be matched"
        )
    scale = min(1.0, math.sqrt(config.match_megapix * 1e6 / (size[0] * size[1])))
    if scale < 1.0:
        gray = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    auto = content_mask(gray)
    if user is not None:
        user = cv2.resize(user.astype(np.uint8), gray.shape[::-1], interpolation=cv2.INTER_NEAREST)
        auto = np.where(user > 0, auto, 0).astype(np.uint8)
    source = image if config.channel is None and colour_layout(image) else None
    return Prepared(gray, auto, scale, size, source)


#: Least chroma (largest minus smallest channel, in [0, 1]) that a tenth of an image's pixels
#: reach when it has colour: a grey image saved as colour (a JPEG's chroma noise) stays grey, and
#: a slide's white background does not hide its stained tissue.
MIN_CHROMA = 0.02


def colour_layout(image: np.ndarray) -> bool:
    """Whether ``image`` is BGR or BGRA whose channels differ by :data:`MIN_CHROMA` at a tenth of
    its pixels (of a sample of about 4096)."""
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        return False
    step = max(1, int(math.sqrt(image.shape[0] * image.shape[1] / 4096)))
    sample = colour(np.ascontiguousarray(image[::step, ::step]))
    return sample is not None and float(np.percentile(np.ptp(sample, axis=2), 90)) >= MIN_CHROMA


def find_views(
    fixed: Prepared,
    moving: Prepared,
    names: Sequence[str],
    config: RegisterConfig,
    found: Sequence[View] = (),
    upright: bool = False,
) -> list[View]:
    """AHFD features and ratio-test matches in each named representation (:data:`REPRESENTATIONS`).

    A representation made from colour (:data:`FROM_COLOUR`) is made so when both images have
    colour, and skipped otherwise (:func:`available`). A representation that leaves the
    fixed image's grey levels as they are (``gray``, ``inverted``) shares its fixed features with
    one already ``found`` or made here: the same pixels give the same features, extracted once.
    Otherwise the two images' features are extracted side by side (AHFD alone keeps about 1.3
    of 2 cores busy; each image's features are the same either way). ``upright`` describes the
    keypoints without their orientation (``DescribeConfig.upright``).
    """
    features = config.features
    if upright:
        describe = dataclasses.replace(features.describe, upright=True)
        features = dataclasses.replace(features, describe=describe)
    views: list[View] = []
    for name in available(names, fixed, moving):
        a, b = represent(name, fixed, moving)
        same = next(
            (v.fixed for v in (*found, *views) if v.name in _KEEPS_FIXED and v.upright == upright), None
        )
        moving_job = (b, features, moving.mask, _detected(found, name, "moving", upright))
        if a is fixed.gray and same is not None:
            ff, fm = same, _features(*moving_job)
        else:
            with ThreadPoolExecutor(2) as pool:
                later = pool.submit(_features, *moving_job)
                ff = _features(a, features, fixed.mask, _detected(found, name, "fixed", upright))
                fm = later.result()
        views.append(View(name, ff, fm, ahfd.match(fm, ff, config.match), upright))
    return views


def _detected(found: Sequence[View], name: str, side: str, upright: bool) -> Features | None:
    """Keypoints already detected on representation ``name`` (``side`` of a view ``found``) when
    only their description changes (upright): detection does not depend on it."""
    if not upright:
        return None
    view = next((v for v in found if v.name == name and not v.upright), None)
    return None if view is None else getattr(view, side)


def _features(
    image: np.ndarray, config: AHFDConfig, mask: np.ndarray, keypoints: Features | None
) -> Features:
    """AHFD features of ``image``, or ``keypoints`` described again under ``config``."""
    if keypoints is None:
        return ahfd.extract(image, config, mask)
    return extract_at(image, keypoints.xy, keypoints.scale, config)


def available(names: Sequence[str], fixed: Prepared, moving: Prepared) -> list[str]:
    """The ``names`` that can be made for this pair: the colour ones need colour in both images."""
    both = fixed.has_colour and moving.has_colour
    return [n for n in names if both or n not in FROM_COLOUR]


def represent(name: str, fixed: Prepared, moving: Prepared) -> tuple[np.ndarray, np.ndarray]:
    """(fixed, moving) in representation ``name``, from colour when it is made from colour.

    Made once per pair (:func:`made_once`): the search asks for a representation again at each
    later stage (the two ridge maps of a 500 x 600 fundus pair cost tens of milliseconds).
    """
    return made_once(f"representation {name}", fixed, moving, lambda: _represent(name, fixed, moving))


def made_once(key: str, fixed: Prepared, moving: Prepared, make: Callable[[], T]) -> T:
    """``make()`` the first time ``key`` is asked for with this ``moving`` image; the same object
    afterwards (kept in ``fixed.made``)."""
    kept = fixed.made.get(key)
    if kept is None or kept[0] is not moving:
        kept = fixed.made[key] = (moving, make())
    return kept[1]


def _represent(name: str, fixed: Prepared, moving: Prepared) -> tuple[np.ndarray, np.ndarray]:
    if name in FROM_COLOUR:
        make = FROM_COLOUR[name]
        return make(fixed.colour(), fixed.mask), make(moving.colour(), moving.mask)
    return REPRESENTATIONS[name](fixed.gray, moving.gray, fixed.mask, moving.mask)


def to_match(matrix: np.ndarray, fixed: Prepared, moving: Prepared) -> np.ndarray:
    """A full-resolution transform (moving -> fixed) at matching resolution."""
    return resize_matrix(fixed.scale) @ matrix @ np.linalg.inv(resize_matrix(moving.scale))


def to_full(matrix: np.ndarray, fixed: Prepared, moving: Prepared) -> np.ndarray:
    """A matching-resolution transform (moving -> fixed) at full resolution, ``[2, 2] == 1``."""
    full = np.linalg.inv(resize_matrix(fixed.scale)) @ matrix @ resize_matrix(moving.scale)
    return full / full[2, 2]
