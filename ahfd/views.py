"""Affine view synthesis: AHFD on tilted and rotated views of an image, keypoints mapped back.

A plane seen from far off moves, locally, by an affine map ``A = lambda R(psi) T_t R(phi)``
(a rotation, a tilt ``t`` along one direction, a rotation); detectors and descriptors that
are invariant to similarities cope with ``t`` up to about 2. ASIFT (Morel and Yu 2009)
simulates the rest: it tilts the image by each ``t`` of the series sqrt(2)^k after rotating it
by ``phi`` in steps of ``72 deg / t``, so that one simulated view differs from the other image by
little more than a similarity. MODS (Mishkin, Matas and Perdoch 2015) makes this cheap: it
synthesises views only when the plain match fails, in one image first and then in both, and
stops at the first view whose model is verified.

This module makes the views (:func:`view_list`, :func:`synthesize`), extracts AHFD features
on a view and maps them back to the original image (:func:`extract_view`), and runs the
MODS-style retry over :data:`VIEW_STEPS` (:func:`match_views`), judging each view pair with a
verifier the caller gives (a homography, an affine model, ...): this package knows nothing of
the model the application fits.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Generic, TypeVar

import cv2
import numpy as np

from .config import AHFDConfig, MatchConfig
from .errors import InvalidParameterError
from .image import MIN_IMAGE_SIDE, to_gray_float, validate_mask
from .match import match
from .pipeline import extract
from .types import Features, Matches

__all__ = [
    "BORDER_MARGIN",
    "BORDER_SCALE",
    "IDENTITY",
    "VIEW_STEPS",
    "View",
    "ViewConfig",
    "ViewMatch",
    "ViewSearch",
    "ViewStep",
    "extract_view",
    "map_back",
    "match_views",
    "synthesize",
    "view_list",
    "view_pairs",
]

#: The step from the image to the fill of a view is an edge of the view, not of the scene: a
#: keypoint of scale ``s`` (view pixels) is kept only when it lies at least
#: ``max(BORDER_MARGIN, BORDER_SCALE * s)`` px from it. BORDER_SCALE is half the side of the
#: Hessian box filter of scale s (L = 7.5 s), which covers FAST's circle too (radius 1.5 s on
#: its level); BORDER_MARGIN keeps the finest filters (9 px) off it.
BORDER_MARGIN = 5.0
BORDER_SCALE = 3.75
#: Pixel-centre bounds tolerance when a keypoint is mapped back into the original image.
_INSIDE_EPS = 1e-3

T = TypeVar("T")


@dataclass(frozen=True)
class ViewStep:
    """One step of the retry: which images get synthetic views.

    Attributes
    ----------
    image1, image2 : bool
        Whether the views of image 1 (of image 2) are simulated; an image that is not is
        matched as it is. With both, every view of one image meets every view of the other
        up to :attr:`ViewConfig.max_pairs` pairs.
    description : str
    """

    image1: bool
    image2: bool
    description: str


#: The retry steps, MODS style (cheapest first): views of one image against the other image
#: as it is (one tilted view can undo any tilt up to the largest simulated), then of the
#: other (when image 1 is the oblique one, tilting image 2 loses less detail), then of both
#: (transition tilts beyond the largest simulated, as ASIFT).
VIEW_STEPS: dict[str, ViewStep] = {
    "image1": ViewStep(True, False, "views of image 1 against image 2 as it is"),
    "image2": ViewStep(False, True, "image 1 as it is against views of image 2"),
    "both": ViewStep(True, True, "views of image 1 against views of image 2"),
}


@dataclass(frozen=True)
class ViewConfig:
    """Which affine views are simulated, and how (ASIFT's parameters; MODS's schedule).

    Attributes
    ----------
    tilts : tuple of float
        Simulated tilts ``t > 1``, increasing: ASIFT's series sqrt(2)^k for k = 1..4 by
        default (tilts up to 4, viewing angles up to about 75 deg from the normal).
    rotation_step : float
        ASIFT's ``b`` in degrees: a tilt ``t`` is simulated at the in-plane rotations
        ``0, b/t, 2b/t, ...`` below 180 deg (72 deg in ASIFT and MODS).
    max_views : int
        Most synthetic views made of one image (the default tilts and step give 27).
    max_pairs : int
        Most view pairs matched in the step ``"both"``, the lowest combined tilts first
        (every view of one image against every view of the other would be 27 x 27; 32 costs
        about one one-sided step).
    antialias : float
        ASIFT's ``c``: before an image is subsampled by ``t`` along x it is blurred along x with
        a Gaussian of sigma ``c * sqrt(t**2 - 1)`` (0.8 in ASIFT; 0 switches the blur off).
    steps : tuple of str
        Retry steps in order, keys of :data:`VIEW_STEPS`.

    Raises
    ------
    InvalidParameterError
        Naming the field: no tilt, a tilt <= 1 or non-increasing, a rotation step outside
        (0, 180], ``max_views`` or ``max_pairs`` < 1, a negative ``antialias`` or an unknown step.
    """

    tilts: tuple[float, ...] = (math.sqrt(2.0), 2.0, 2.0 * math.sqrt(2.0), 4.0)
    rotation_step: float = 72.0
    max_views: int = 32
    max_pairs: int = 32
    antialias: float = 0.8
    steps: tuple[str, ...] = ("image1", "image2", "both")

    def __post_init__(self) -> None:
        tilts = tuple(self.tilts) if isinstance(self.tilts, (list, tuple)) else self.tilts
        steps = tuple(self.steps) if isinstance(self.steps, (list, tuple)) else self.steps
        object.__setattr__(self, "tilts", tilts)
        object.__setattr__(self, "steps", steps)
        numbers = isinstance(tilts, tuple) and all(_is_number(t) for t in tilts)
        if not numbers or not tilts or not all(t > 1 for t in tilts) or list(tilts) != sorted(set(tilts)):
            raise InvalidParameterError(
                f"tilts={self.tilts!r} is invalid: give increasing finite numbers > 1, "
                "e.g. (1.414, 2, 2.828, 4) (ASIFT's sqrt(2)**k)"
            )
        if not _is_number(self.rotation_step) or not 0 < self.rotation_step <= 180:
            raise InvalidParameterError(
                f"rotation_step={self.rotation_step!r} is invalid: use degrees in (0, 180] (72 in ASIFT)"
            )
        for name in ("max_views", "max_pairs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InvalidParameterError(f"{name}={value!r} is invalid: give an integer >= 1")
        if not _is_number(self.antialias) or self.antialias < 0:
            raise InvalidParameterError(
                f"antialias={self.antialias!r} is invalid: use >= 0 (0.8 in ASIFT; 0 for no blur)"
            )
        unknown = [s for s in steps if s not in VIEW_STEPS] if isinstance(steps, tuple) else [steps]
        if unknown or not steps or len(set(steps)) != len(steps):
            raise InvalidParameterError(
                f"steps={self.steps!r} is invalid: give distinct steps among {', '.join(VIEW_STEPS)}"
            )


def _is_number(value: object) -> bool:
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, bool)
        and bool(np.isfinite(value))
    )


@dataclass(frozen=True)
class View:
    """One simulated view: the image rotated by ``angle`` then compressed by ``tilt`` along x.

    Attributes
    ----------
    tilt : float
        1 for the image itself.
    angle : float
        In-plane rotation in degrees, applied before the tilt.
    """

    tilt: float
    angle: float

    @property
    def identity(self) -> bool:
        """Whether this is the image as it is (no synthesis)."""
        return self.tilt == 1.0 and self.angle == 0.0

    def affine(self, size: tuple[int, int]) -> tuple[np.ndarray, tuple[int, int]]:
        """The map from image pixels to view pixels, and the view's size.

        Parameters
        ----------
        size : (int, int)
            (height, width) of the image.

        Returns
        -------
        affine : (2, 3) float64
            ``[x_v, y_v] = affine @ [x, y, 1]``, pixel centres at integers (OpenCV).
        view_size : (int, int)
            (height, width) of the view, holding the whole image.
        """
        h, w = size
        a = math.radians(self.angle)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64) @ rot.T
        lo = corners.min(0)
        # Rotate, shift the bounding box to the origin, then compress x by the tilt.
        linear = np.diag([1.0 / self.tilt, 1.0]) @ rot
        shift = -np.diag([1.0 / self.tilt, 1.0]) @ lo
        extent = (corners.max(0) - lo) * np.array([1.0 / self.tilt, 1.0])
        view_size = (math.ceil(extent[1] - 1e-9) + 1, math.ceil(extent[0] - 1e-9) + 1)
        return np.hstack([linear, shift[:, None]]), view_size

    def as_dict(self) -> dict[str, float]:
        """``{"tilt": t, "angle": degrees}`` for reports."""
        return {"tilt": float(self.tilt), "angle": float(self.angle)}

    def label(self) -> str:
        """``as it is`` or ``tilt 2.83, rotation 76.4 deg``, for a terminal."""
        return "as it is" if self.identity else f"tilt {self.tilt:.3g}, rotation {self.angle:.1f} deg"


#: The image itself, as a view.
IDENTITY = View(1.0, 0.0)


def view_list(config: ViewConfig | None = None) -> tuple[View, ...]:
    """The synthetic views of one image, lower tilts first (ASIFT's sampling).

    Parameters
    ----------
    config : ViewConfig, optional

    Returns
    -------
    tuple of View
        For each tilt ``t``, rotations ``k * rotation_step / t`` for k = 0, 1, ... below 180 deg;
        at most ``max_views`` of them. The identity is not among them.
    """
    config = config or ViewConfig()
    views = [
        View(float(t), float(k * config.rotation_step / t))
        for t in config.tilts
        for k in range(math.ceil(180.0 * t / config.rotation_step - 1e-9))
    ]
    return tuple(views[: config.max_views])


def map_back(xy: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """View pixels to image pixels through the inverse of ``affine``.

    Parameters
    ----------
    xy : (N, 2) float
        Points in the view.
    affine : (2, 3) float64
        The view's map from image to view (:meth:`View.affine`).

    Returns
    -------
    (N, 2) float64
    """
    a = np.asarray(affine, np.float64)
    inv = cv2.invertAffineTransform(a)
    return np.asarray(xy, np.float64).reshape(-1, 2) @ inv[:, :2].T + inv[:, 2]


def synthesize(
    image: np.ndarray, view: View, antialias: float = ViewConfig.antialias
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The image as ``view`` sees it, where its pixels came from the image, and the map.

    Parameters
    ----------
    image : ndarray
        Any dtype and channel count :func:`ahfd.image.to_gray_float` accepts (grey
        after conversion).
    view : View
    antialias : float, optional
        ASIFT's ``c`` (:attr:`ViewConfig.antialias`).

    Returns
    -------
    view_image : (Hv, Wv) uint8 or float32
        Grey; outside the image its edge pixels are repeated (a fill of constant value
        would make a step edge all along the border). 8-bit when ``image`` is (so that the
        detector treats it as it treats the image), else float32 in [0, 1].
    distance : (Hv, Wv) float32
        Distance of each view pixel from the synthetic border (the nearest view pixel that
        does not come from the image); 0 outside the image, inf everywhere for the identity.
    affine : (2, 3) float64
        Image pixels to view pixels (:meth:`View.affine`).
    """
    gray = to_gray_float(image)
    affine, (hv, wv) = view.affine(gray.shape[:2])
    if view.identity:
        same = np.asarray(image).dtype == np.uint8
        out = np.rint(gray * 255.0).astype(np.uint8) if same else gray
        return out, np.full(gray.shape[:2], np.inf, np.float32), affine
    # Rotate at full resolution, blur across the tilt, then subsample x by t (ASIFT's order).
    replicate = cv2.BORDER_REPLICATE
    rotation = np.diag([view.tilt, 1.0]) @ affine
    wr = math.ceil((wv - 1) * view.tilt - 1e-9) + 1
    rotated = cv2.warpAffine(gray, rotation, (wr, hv), flags=cv2.INTER_LINEAR, borderMode=replicate)
    sigma = antialias * math.sqrt(view.tilt**2 - 1.0)
    if sigma > 0:
        radius = math.ceil(4 * sigma)
        kernel = cv2.getGaussianKernel(2 * radius + 1, sigma, cv2.CV_32F)
        rotated = cv2.sepFilter2D(rotated, cv2.CV_32F, kernel, np.ones((1, 1), np.float32))
    squeeze = np.array([[1.0 / view.tilt, 0.0, 0.0], [0.0, 1.0, 0.0]])
    out = cv2.warpAffine(rotated, squeeze, (wv, hv), flags=cv2.INTER_LINEAR, borderMode=replicate)
    if np.asarray(image).dtype == np.uint8:
        out = np.rint(np.clip(out, 0.0, 1.0) * 255.0).astype(np.uint8)
    return np.ascontiguousarray(out), _border_distance(gray.shape[:2], affine, (hv, wv)), affine


def _border_distance(size: tuple[int, int], affine: np.ndarray, view_size: tuple[int, int]) -> np.ndarray:
    """Distance of each view pixel from the nearest view pixel whose preimage is not in the image."""
    h, w = size
    inside = cv2.warpAffine(
        np.full((h, w), 255, np.uint8), affine, view_size[::-1], flags=cv2.INTER_NEAREST, borderValue=0
    )
    # A frame of fill around the view, so that the view's own edges count as border too.
    framed = cv2.copyMakeBorder(inside, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    return np.ascontiguousarray(cv2.distanceTransform(framed, cv2.DIST_L2, 5)[1:-1, 1:-1])


def extract_view(
    image: np.ndarray,
    view: View,
    config: AHFDConfig | None = None,
    antialias: float = ViewConfig.antialias,
    features: Features | None = None,
    mask: np.ndarray | None = None,
) -> Features:
    """AHFD features of a simulated view, in the original image's pixels.

    Parameters
    ----------
    image : ndarray
    view : View
    config : AHFDConfig, optional
    antialias : float, optional
        ASIFT's ``c``.
    features : Features, optional
        The image's own features, returned as they are for the identity view.
    mask : (H, W) array, optional
        Non-zero where keypoints may be detected in the image (warped into the view).

    Returns
    -------
    Features
        ``xy`` mapped back through the inverse affine (float32); keypoints outside the
        original image or too near the synthetic border (:data:`BORDER_SCALE`) dropped;
        ``scale`` divided by the view's linear scale (``sqrt(det)`` of its affine) and
        ``angle`` the direction the keypoint's orientation has in the image; descriptors are
        those of the view. ``image_size`` is the original image's.
    """
    if view.identity:
        return features if features is not None else extract(image, config, mask)
    view_image, distance, affine = synthesize(image, view, antialias)
    allowed = distance >= BORDER_MARGIN
    h, w = np.asarray(image).shape[:2]
    if mask is not None:
        valid = validate_mask(mask, (h, w), "the mask")
        if valid is not None:
            warped = cv2.warpAffine(
                valid.astype(np.uint8), affine, distance.shape[::-1], flags=cv2.INTER_NEAREST, borderValue=0
            )
            allowed &= warped > 0
    return _mapped_back(extract(view_image, config, allowed), affine, distance, (h, w))


def _mapped_back(f: Features, affine: np.ndarray, distance: np.ndarray, size: tuple[int, int]) -> Features:
    """A view's features in the image's pixels, those off the image or near the border dropped."""
    h, w = size
    xy = map_back(f.xy, affine)
    col = np.clip(np.rint(f.xy[:, 0]).astype(np.intp), 0, distance.shape[1] - 1)
    row = np.clip(np.rint(f.xy[:, 1]).astype(np.intp), 0, distance.shape[0] - 1)
    keep = (
        (distance[row, col] >= np.maximum(BORDER_MARGIN, BORDER_SCALE * f.scale))
        & (xy[:, 0] >= -_INSIDE_EPS)
        & (xy[:, 0] <= w - 1 + _INSIDE_EPS)
        & (xy[:, 1] >= -_INSIDE_EPS)
        & (xy[:, 1] <= h - 1 + _INSIDE_EPS)
    )
    inv = cv2.invertAffineTransform(affine)[:, :2]
    rad = np.radians(f.angle[keep].astype(np.float64))
    direction = np.stack([np.cos(rad), np.sin(rad)], 1) @ inv.T
    angle = np.degrees(np.arctan2(direction[:, 1], direction[:, 0])) % 360.0
    linear_scale = math.sqrt(abs(float(np.linalg.det(affine[:, :2]))))
    return Features(
        xy=np.ascontiguousarray(xy[keep], np.float32),
        scale=np.ascontiguousarray(f.scale[keep] / linear_scale, np.float32),
        angle=np.ascontiguousarray(angle, np.float32),
        response=f.response[keep],
        branch=f.branch[keep],
        descriptors=f.descriptors[keep],
        norm=f.norm,
        image_size=(int(h), int(w)),
        adaptive=f.adaptive,
    )


@dataclass(frozen=True)
class ViewMatch(Generic[T]):
    """The view pair whose matches verified a model.

    Attributes
    ----------
    step : str
        The key of :data:`VIEW_STEPS` it was found in.
    views : (View, View)
        The view of image 1 and of image 2 (:data:`IDENTITY` for an image as it is).
    features : (Features, Features)
        Their features, in the original images' pixels (:func:`extract_view`).
    matches : Matches
        From ``features[0]`` (query) to ``features[1]`` (train).
    fit : T
        What the verifier returned for them.
    """

    step: str
    views: tuple[View, View]
    features: tuple[Features, Features]
    matches: Matches
    fit: T


@dataclass(frozen=True)
class ViewSearch(Generic[T]):
    """The outcome of :func:`match_views`.

    Attributes
    ----------
    found : ViewMatch or None
        The first verified view pair; None when no pair verified a model.
    tried : int
        View pairs matched and judged.
    synthesized : (int, int)
        Synthetic views made of image 1 and of image 2 (by this search: not those it found in
        the caller's ``caches``).
    steps : tuple of str
        The steps that ran, in order.
    seconds : float
        Wall time of the search.
    """

    found: ViewMatch[T] | None
    tried: int
    synthesized: tuple[int, int]
    steps: tuple[str, ...]
    seconds: float


def view_pairs(step: ViewStep, views: tuple[View, ...], max_pairs: int) -> Iterator[tuple[View, View]]:
    """The view pairs a step matches, in order: lower tilts first.

    One-sided steps pair each view with the other image as it is; ``"both"`` pairs synthetic
    views of both images, the lowest product of tilts first, at most ``max_pairs``.
    """
    if step.image1 and step.image2:
        pairs = sorted(
            ((a, b) for a in views for b in views), key=lambda ab: (ab[0].tilt * ab[1].tilt, ab[0].tilt)
        )
        yield from pairs[:max_pairs]
    elif step.image1:
        yield from ((v, IDENTITY) for v in views)
    elif step.image2:
        yield from ((IDENTITY, v) for v in views)


def match_views(
    images: tuple[np.ndarray, np.ndarray],
    features: tuple[Features, Features],
    verify: Callable[[Features, Features, Matches], tuple[T, bool]],
    config: ViewConfig | None = None,
    ahfd_config: AHFDConfig | None = None,
    match_config: MatchConfig | None = None,
    masks: tuple[np.ndarray | None, np.ndarray | None] = (None, None),
    caches: tuple[dict[View, Features], dict[View, Features]] | None = None,
) -> ViewSearch[T]:
    """Match simulated views step by step until a view pair verifies a model (MODS).

    Call it once the plain match of ``features`` has failed; each synthetic view is made
    and described once, when a step first needs it.

    Parameters
    ----------
    images : (ndarray, ndarray)
        Image 1 and image 2, as ``features`` were extracted from.
    features : (Features, Features)
        Their plain AHFD features (reused for an image matched as it is).
    verify : callable(Features, Features, Matches) -> (T, bool)
        Fits the caller's model to the matches of two feature sets (in the original
        images' pixels) and says whether it is verified.
    config : ViewConfig, optional
    ahfd_config : AHFDConfig, optional
        Detector settings for the views (those of ``features``).
    match_config : MatchConfig, optional
        Ratio test settings.
    masks : (ndarray or None, ndarray or None), optional
        Where keypoints may be detected in each image (those ``features`` were found with).
    caches : (dict, dict), optional
        Each image's synthetic views' features by :class:`View`, read and filled in: a caller
        that retries one image against several others passes the same dict for it each time,
        so its views are made once (the features, configuration and mask must be the same).

    Returns
    -------
    ViewSearch
        With the first verified view pair, or none after every step.
    """
    config = config or ViewConfig()
    start = time.perf_counter()
    views = view_list(config)
    cache = caches if caches is not None else ({}, {})
    before = [len(c) - (IDENTITY in c) for c in cache]  # synthetic views made by earlier calls
    for side in (0, 1):
        cache[side][IDENTITY] = features[side]

    def view_features(side: int, view: View) -> Features:
        if view not in cache[side]:
            cache[side][view] = extract_view(
                images[side], view, ahfd_config, config.antialias, features[side], masks[side]
            )
        return cache[side][view]

    def fits(side: int, view: View) -> bool:
        """Whether the view is large enough for the detector's filters (a small image tilted by 4
        is squeezed below them)."""
        return min(view.affine(np.asarray(images[side]).shape[:2])[1]) >= MIN_IMAGE_SIDE

    tried, ran = 0, []
    found: ViewMatch[T] | None = None
    for name in config.steps:
        ran.append(name)
        for v1, v2 in view_pairs(VIEW_STEPS[name], views, config.max_pairs):
            if not (fits(0, v1) and fits(1, v2)):
                continue
            fa, fb = view_features(0, v1), view_features(1, v2)
            m = match(fa, fb, match_config)
            fit, ok = verify(fa, fb, m)
            tried += 1
            if ok:
                found = ViewMatch(name, (v1, v2), (fa, fb), m, fit)
                break
        if found is not None:
            break
    made = (len(cache[0]) - 1 - before[0], len(cache[1]) - 1 - before[1])
    return ViewSearch(found, tried, made, tuple(ran), time.perf_counter() - start)
