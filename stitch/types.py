"""Typed, frozen results of the stitcher, and the pairwise fits its stages and observer share."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from infra.meta import ImageMeta

__all__ = [
    "Camera",
    "Canvas",
    "ControlPoints",
    "Dropped",
    "PairFit",
    "PairInfo",
    "StitchReport",
    "ViewRetry",
]


@dataclass(frozen=True)
class Dropped:
    """An input image left out of the panorama.

    Attributes
    ----------
    image : str
        Its name.
    reason : str
        Why, in words a user can act on.
    """

    image: str
    reason: str


@dataclass(frozen=True)
class PairFit:
    """One matched pair: inlier correspondences and the motion ``x_j ~ H x_i``.

    Attributes
    ----------
    i, j : int
        Image indices, ``i < j``.
    hom : (3, 3) float64 or None
        Motion in the matcher's frame (centred for homographies); None without a fit.
    query, train : (K,) int32
        Keypoint indices of the inlier matches in image i and j.
    matches : int
        Putative matches.
    confidence : float
        ``inliers / (8 + 0.3 * matches)``.
    duplicate : bool
        Whether the two images show the same view.
    """

    i: int
    j: int
    hom: np.ndarray | None
    query: np.ndarray
    train: np.ndarray
    matches: int
    confidence: float
    duplicate: bool = False

    @property
    def inliers(self) -> int:
        """Number of inlier matches."""
        return int(self.query.shape[0])


@dataclass(frozen=True)
class PairInfo:
    """The pairwise registration of two images.

    Attributes
    ----------
    images : (str, str)
        Names of the two images.
    matches : int
        Putative AHFD matches.
    inliers : int
        Matches consistent with the fitted motion.
    confidence : float
        ``inliers / (8 + 0.3 * matches)`` (Brown and Lowe 2007); 0 for a pair
        that looks like a duplicate (confidence above 3).
    """

    images: tuple[str, str]
    matches: int
    inliers: int
    confidence: float


@dataclass(frozen=True)
class ViewRetry:
    """A pair matched again on affine-simulated views because the plain match left one of its
    images out (:mod:`stitch.views`).

    Attributes
    ----------
    images : (str, str)
        The pair's images.
    verified : bool
        Whether a view pair fitted the mode's motion with the pair's confidence. When the
        cameras then cannot hold the views found, the stitch is planned again without them
        and its warnings say so.
    step : str or None
        The step of :data:`ahfd.views.VIEW_STEPS` that verified it.
    views : (str, str) or None
        The verifying view of each image (``as it is``, or its tilt and rotation).
    tried : int
        View pairs matched and judged.
    plain_inliers : int
        Inliers of the plain fit, which was not confident.
    inliers : int
        Inliers of the verifying fit (0 when none verified).
    confidence : float
        The verifying fit's confidence; the plain fit's when none verified.
    seconds : float
        Wall time of the retry.
    """

    images: tuple[str, str]
    verified: bool
    step: str | None
    views: tuple[str, str] | None
    tried: int
    plain_inliers: int
    inliers: int
    confidence: float
    seconds: float


@dataclass(frozen=True)
class Camera:
    """One used image's camera, as the panorama was composed with it, in the input image's pixels.

    A pixel ``x`` of the input image (OpenCV's convention: integers at pixel centres) looks along
    the ray ``R @ inv(K) @ [x, y, 1]`` of the panorama's frame (x right, y down, z forward), with
    ``K = [[f, 0, cx], [0, f * aspect, cy], [0, 0, 1]]``; :class:`Canvas` places rays on the
    panorama. In scans mode ``R`` is an affine camera (not a rotation; :func:`stitch.cameras.affine_cameras`),
    which maps the panorama into the image, and there are no angles.

    Attributes
    ----------
    image : str
        Its name.
    index : int
        Its position among the inputs.
    size : (int, int)
        (height, width) of the input image, in pixels.
    focal_px : float
        Focal length ``f``, in input pixels.
    principal_point : (float, float)
        ``(cx, cy)``, in input pixels.
    aspect : float
        Vertical over horizontal focal length.
    rotation : tuple of 3 tuples of 3 floats
        ``R`` (camera to panorama frame), row by row.
    yaw_pitch_roll_deg : (float, float, float) or None
        ``R`` as Hugin's yaw, pitch and roll in degrees (``R = Ry(yaw) Rx(pitch) Rz(roll)``:
        yaw turns the view right, pitch up, roll turns the picture clockwise), the angles of this
        camera in an equirectangular panorama of the same frame; None in scans mode.
    """

    image: str
    index: int
    size: tuple[int, int]
    focal_px: float
    principal_point: tuple[float, float]
    aspect: float
    rotation: tuple[tuple[float, float, float], ...]
    yaw_pitch_roll_deg: tuple[float, float, float] | None


@dataclass(frozen=True)
class Canvas:
    """Where the panorama lies on the warper's projection surface.

    A ray of :class:`Camera` is projected by ``cv2.PyRotationWarper(warper, scale)`` (the
    report's ``warper``) to surface pixel ``(u, v)``; panorama pixel ``(i, j)`` is surface pixel
    ``(corner[0] + i, corner[1] + j)``. Re-rendering at ``k`` times the size: ``k * scale`` and
    ``k * corner``.

    Attributes
    ----------
    scale : float
        The warper's scale (surface pixels per radian for the angular surfaces): the cameras'
        median focal length at the compose scale.
    compose_scale : float
        Panorama pixels per input pixel at which the images were composed (1: full resolution).
    corner : (int, int)
        (x, y) of the panorama's top-left pixel on the surface (after the crop).
    size : (int, int)
        (height, width) of the panorama.
    """

    scale: float
    compose_scale: float
    corner: tuple[int, int]
    size: tuple[int, int]


@dataclass(frozen=True)
class ControlPoints:
    """Inlier matches of one pair of used images, in input pixels (a subsample).

    Attributes
    ----------
    images : (int, int)
        Positions of the two images in ``StitchReport.cameras``.
    first, second : (K, 2) float64
        (x, y) of the matched points in the first and in the second image.
    """

    images: tuple[int, int]
    first: np.ndarray
    second: np.ndarray


@dataclass(frozen=True)
class PixelSize:
    """The panorama's pixel size, or why it has none.

    Attributes
    ----------
    size : (float, float) or None
        Physical (x, y) size of a panorama pixel, in ``unit``.
    unit : str or None
    reason : str
        Why ``size`` is None (``""`` when it is known, or when no input had a pixel size).
    """

    size: tuple[float, float] | None = None
    unit: str | None = None
    reason: str = ""

    @property
    def meta(self) -> ImageMeta:
        """The panorama's metadata for :func:`infra.raster.write_raster`."""
        return ImageMeta(pixel_size=self.size, unit=self.unit if self.size is not None else None)


@dataclass(frozen=True)
class StitchReport:
    """How a stitch went.

    Attributes
    ----------
    status : {"ok", "partial", "doubtful"}
        ``"ok"`` only when every input image is in the output; ``"doubtful"`` when the cameras
        stretch an image (:func:`stitch.evidence.doubt`) and no other model did better
        (``warnings`` says which and why).
    mode : str
        Stitching mode.
    warper : str
        Projection surface used.
    images_used : tuple of str
        Images in the panorama, in input order.
    images_dropped : tuple of Dropped
        Images left out, with the reason.
    pairs : tuple of PairInfo
        Every pair that was matched.
    reprojection_error_px : float
        RMS distance, in full-resolution pixels, between inlier matches mapped through
        the final cameras.
    entropy_coverage : dict
        ``{image: share}`` for every input, in input order: the share of the work image's
        block entropy (AHFD's blocks) held by blocks with at least one AHFD keypoint
        (:func:`ahfd.entropy.entropy_coverage`), inside the feature mask if one is given.
    output : str or None
        Where the panorama was written (filled in by the caller that writes it).
    size : (int, int)
        (height, width) of the panorama.
    timings_s : dict
        Seconds per stage, and ``"total"``.
    cameras : tuple of Camera
        The camera of each used image, in the order of ``images_used``.
    canvas : Canvas or None
        Where the panorama lies on the projection surface.
    control_points : tuple of ControlPoints
        Up to :data:`stitch.stitcher.CONTROL_POINTS` inlier matches per confident pair of used
        images, for a Hugin project (:mod:`stitch.pto`); not in :meth:`to_dict`.
    pixel_size : PixelSize
        The physical size of the panorama's pixels, from the inputs' (:mod:`stitch.pixel_size`).
    warnings : tuple of str
        What the stitch changed of the inputs that the user should know (float images made 16-bit).
    views : tuple of ViewRetry
        The pairs matched again on affine-simulated views (empty when every image joined).
    """

    status: str
    mode: str
    warper: str
    images_used: tuple[str, ...]
    images_dropped: tuple[Dropped, ...]
    pairs: tuple[PairInfo, ...]
    reprojection_error_px: float
    entropy_coverage: dict[str, float]
    size: tuple[int, int]
    timings_s: dict[str, float] = field(default_factory=dict)
    output: str | None = None
    cameras: tuple[Camera, ...] = ()
    canvas: Canvas | None = None
    control_points: tuple[ControlPoints, ...] = field(default=(), repr=False, compare=False)
    pixel_size: PixelSize = field(default_factory=PixelSize)
    warnings: tuple[str, ...] = ()
    views: tuple[ViewRetry, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The report as JSON-ready builtins (without the control points)."""
        out = _lists(dataclasses.asdict(dataclasses.replace(self, control_points=())))
        del out["control_points"]
        return out


def _lists(value: Any) -> Any:
    """``value`` with tuples turned into lists, recursively."""
    if isinstance(value, dict):
        return {k: _lists(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_lists(v) for v in value]
    return value
