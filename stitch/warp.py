"""Stage 4, warp: project the images onto the panorama surface (``cv2.PyRotationWarper``).

:data:`SURFACES` is the table of projection surfaces: every one ``cv2.PyRotationWarper``
accepts, under OpenCV's names, and Hugin's names of the same projections as aliases. The
surface's scale is the cameras' median focal length (:func:`warp_scale`); images at
another scale than the work images use the cameras' matrices scaled alike
(:func:`scaled_k`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from .errors import StitchError
from .load import alpha_mask

__all__ = [
    "SURFACES",
    "CoarseMaps",
    "Surface",
    "Warped",
    "canvas_bounds",
    "check_canvas",
    "coarse_maps",
    "over_limits",
    "project",
    "scaled_k",
    "warp_images",
    "warp_scale",
]


@dataclass(frozen=True)
class Surface:
    """A projection surface.

    Attributes
    ----------
    opencv : str
        Its ``cv2.PyRotationWarper`` type.
    description : str
        What it suits, for the docs.
    """

    opencv: str
    description: str


#: Projection surfaces by the name ``--warper`` takes: OpenCV's names, then Hugin's aliases.
SURFACES: dict[str, Surface] = {
    "spherical": Surface("spherical", "longitude and latitude: wide and tall panoramas"),
    "cylindrical": Surface("cylindrical", "longitude and height: wide panoramas, verticals straight"),
    "plane": Surface("plane", "rectilinear: straight lines straight, fields of view under about 120 degrees"),
    "affine": Surface("affine", "no projection: the affine cameras of flat scans"),
    "fisheye": Surface("fisheye", "equidistant fisheye: radius proportional to the angle off the axis"),
    "stereographic": Surface("stereographic", "stereographic: conformal, very wide fields"),
    "compressedPlaneA2B1": Surface("compressedPlaneA2B1", "plane compressed towards the sides (A 2, B 1)"),
    "compressedPlaneA1.5B1": Surface(
        "compressedPlaneA1.5B1", "plane compressed towards the sides (A 1.5, B 1)"
    ),
    "compressedPlanePortraitA2B1": Surface(
        "compressedPlanePortraitA2B1", "plane compressed towards top and bottom (A 2, B 1)"
    ),
    "compressedPlanePortraitA1.5B1": Surface(
        "compressedPlanePortraitA1.5B1", "plane compressed towards top and bottom (A 1.5, B 1)"
    ),
    "paniniA2B1": Surface("paniniA2B1", "Panini: verticals and radial lines straight (A 2, B 1)"),
    "paniniA1.5B1": Surface("paniniA1.5B1", "Panini (A 1.5, B 1)"),
    "paniniPortraitA2B1": Surface("paniniPortraitA2B1", "Panini for tall panoramas (A 2, B 1)"),
    "paniniPortraitA1.5B1": Surface("paniniPortraitA1.5B1", "Panini for tall panoramas (A 1.5, B 1)"),
    "mercator": Surface("mercator", "Mercator: a conformal cylinder"),
    "transverseMercator": Surface("transverseMercator", "transverse Mercator: tall panoramas"),
    # Hugin's names of the same projections.
    "rectilinear": Surface("plane", "Hugin's name of plane"),
    "equirectangular": Surface("spherical", "Hugin's name of spherical"),
    "transverse_mercator": Surface("transverseMercator", "Hugin's transverse Mercator"),
    "panini": Surface("paniniA2B1", "Hugin's Panini, as paniniA2B1"),
}


@dataclass(frozen=True)
class Warped:
    """Images projected onto the panorama surface at one scale.

    Attributes
    ----------
    corners : list of (x, y) int
        Top-left of each warped image on the surface.
    images : list of (h, w, 3) ndarray
        The warped images.
    masks : list of (h, w) uint8
        255 where each warped image has source pixels.
    """

    corners: list[tuple[int, int]]
    images: list[np.ndarray]
    masks: list[np.ndarray]


def scaled_k(cam: cv2.detail.CameraParams, aspect: float) -> np.ndarray:
    """Camera matrix (3, 3) float32 of ``cam`` for images scaled by ``aspect`` relative to the
    work images."""
    kmat = cam.K().astype(np.float32)
    kmat[0, 0] *= aspect
    kmat[0, 2] *= aspect
    kmat[1, 1] *= aspect
    kmat[1, 2] *= aspect
    return kmat


def warp_scale(cameras: Sequence[cv2.detail.CameraParams]) -> float:
    """Scale of the projection surface: the median focal length (work pixels)."""
    return float(np.median([c.focal for c in cameras]))


def canvas_bounds(
    cameras: Sequence[cv2.detail.CameraParams],
    sizes: Sequence[tuple[int, int]],
    aspect: float,
    surface: str,
) -> tuple[int, int, int, int]:
    """The composed canvas ``(x, y, width, height)`` on the surface: the union of the images'
    ``warpRoi`` (arguments as :func:`check_canvas`)."""
    warper = cv2.PyRotationWarper(surface, warp_scale(cameras) * aspect)
    rois = [
        warper.warpRoi((w, h), scaled_k(c, aspect), c.R) for c, (h, w) in zip(cameras, sizes, strict=True)
    ]
    x0 = min(r[0] for r in rois)
    y0 = min(r[1] for r in rois)
    x1 = max(r[0] + r[2] for r in rois)
    y1 = max(r[1] + r[3] for r in rois)
    return x0, y0, x1 - x0, y1 - y0


def over_limits(width: int, height: int, limits: tuple[int, float]) -> bool:
    """Whether a canvas of ``width`` x ``height`` px exceeds ``limits`` (largest side in px, area in MP)."""
    side, megapix = limits
    return max(width, height) > side or width * height > megapix * 1e6


def check_canvas(
    cameras: Sequence[cv2.detail.CameraParams],
    sizes: Sequence[tuple[int, int]],
    names: Sequence[str],
    aspect: float,
    surface: str,
    limits: tuple[int, float],
) -> tuple[int, int, int, int]:
    """The composed canvas ``(x, y, width, height)`` on the surface, refused when too large.

    Parameters
    ----------
    cameras : sequence of cv2.detail.CameraParams
        At the work scale.
    sizes : sequence of (int, int)
        (height, width) of the composed images.
    names : sequence of str
    aspect : float
        Compose scale over work scale.
    surface : str
        ``cv2.PyRotationWarper`` type.
    limits : (int, float)
        Largest side in pixels and largest area in megapixels.

    Returns
    -------
    (x, y, width, height) : int
        The union of the images' ``warpRoi``: (x, y) is the composed panorama's top-left
        on the surface (the maps' rois share it; ``warpRoi`` is a pixel wider and taller).

    Raises
    ------
    StitchError
        When a side or the area exceeds its limit.
    """
    x0, y0, width, height = canvas_bounds(cameras, sizes, aspect, surface)
    if over_limits(width, height, limits):
        side, megapix = limits
        raise StitchError(
            f"the panorama of {', '.join(names)} would be {width} x {height} px (limits: "
            f"{side} px a side, {megapix:g} megapixels); the {surface} projection blows up: try "
            "--warper cylindrical or spherical, --mode scans for flat documents, or a smaller "
            "--compose-megapix"
        )
    return x0, y0, width, height


#: Projection maps of images of at least this many pixels are computed on a grid
#: :data:`MAP_STEP` times coarser; then an affine projection is warped directly
#: (``cv2.warpAffine``, no maps) and the others' maps are interpolated bilinearly.
COARSE_MAPS_MIN_PIXELS = 1_000_000
MAP_STEP = 4
#: Coarse source pixels added on every side so that the coarse grid covers the full roi.
MAP_PAD = 2


@dataclass(frozen=True)
class CoarseMaps:
    """Projection maps of one image on a grid :data:`MAP_STEP` times coarser.

    Attributes
    ----------
    corner : (x, y) int
        Top-left of the full-resolution warped image on the surface.
    size : (width, height)
        Of the full-resolution warped image.
    xmap, ymap : (h, w) float32
        Full-resolution source coordinates of the coarse grid's pixels.
    to_coarse : (2, 3) float32
        Full-resolution warped pixel -> coarse grid pixel.
    """

    corner: tuple[int, int]
    size: tuple[int, int]
    xmap: np.ndarray
    ymap: np.ndarray
    to_coarse: np.ndarray

    def affine(self) -> np.ndarray | None:
        """The (2, 3) full-resolution warped pixel -> source pixel map when the maps are
        affine (to 0.01 px at the grid's fourth corner), else None."""
        h, w = self.xmap.shape
        coarse = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], np.float32)
        full = cv2.invertAffineTransform(self.to_coarse)
        dst = coarse @ full[:, :2].T + full[:, 2]
        src = np.array(
            [[self.xmap[b, a], self.ymap[b, a]] for a, b in coarse.astype(int).tolist()], np.float32
        )
        inverse = cv2.getAffineTransform(dst[:3].astype(np.float32), src[:3])
        predicted = inverse[:, :2] @ dst[3] + inverse[:, 2]
        return inverse if np.abs(predicted - src[3]).max() < 0.01 else None

    def full(self) -> tuple[np.ndarray, np.ndarray]:
        """Full-resolution maps, interpolated bilinearly."""
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        xs, ys = (
            cv2.warpAffine(m, self.to_coarse, self.size, flags=flags, borderMode=cv2.BORDER_REPLICATE)
            for m in (self.xmap, self.ymap)
        )
        return xs, ys


def coarse_maps(
    warper: cv2.PyRotationWarper,
    coarse: cv2.PyRotationWarper,
    size: tuple[int, int],
    kmat: np.ndarray,
    rot: np.ndarray,
) -> CoarseMaps:
    """``warper``'s maps of an image of ``size`` (w, h), on a grid :data:`MAP_STEP` times
    coarser (``coarse``: the same surface at 1 / MAP_STEP the scale).

    Surface point u of the full maps is u / MAP_STEP of the coarse ones, whose source
    coordinates are 1 / MAP_STEP of the full ones (the camera matrix scaled down and
    shifted by :data:`MAP_PAD`, the source enlarged by it on every side).
    """
    w, h = size
    x, y, width, height = warper.warpRoi(size, kmat, rot)
    small = kmat.astype(np.float32).copy()
    small[:2] /= MAP_STEP
    small[0, 2] += MAP_PAD
    small[1, 2] += MAP_PAD
    grid = (w // MAP_STEP + 2 * MAP_PAD + 1, h // MAP_STEP + 2 * MAP_PAD + 1)
    roi, xs, ys = coarse.buildMaps(grid, small, rot)
    step = 1.0 / MAP_STEP
    to_coarse = np.array([[step, 0, x * step - roi[0]], [0, step, y * step - roi[1]]], np.float32)
    scale = np.float32(MAP_STEP)
    return CoarseMaps(
        (int(x), int(y)), (int(width), int(height)), (xs - MAP_PAD) * scale, (ys - MAP_PAD) * scale, to_coarse
    )


def project(
    warper: cv2.PyRotationWarper,
    image: np.ndarray,
    kmat: np.ndarray,
    rot: np.ndarray,
    coarse: cv2.PyRotationWarper | None = None,
) -> tuple[tuple[int, int], np.ndarray, np.ndarray]:
    """Warp an image and its mask (all of it, or a BGRA image's opaque part) with one projection.

    ``PyRotationWarper.warp`` builds the projection maps on every call; here they are
    built once for the image and its mask, and for images of at least
    :data:`COARSE_MAPS_MIN_PIXELS` (given ``coarse``, the surface at 1 / MAP_STEP the
    scale) on a coarse grid (:func:`coarse_maps`): an affine projection is then warped
    with ``cv2.warpAffine`` and no maps, any other with the maps interpolated (within
    0.002 px of the exact ones on the public sets; warped pixels within one level).

    Returns
    -------
    corner : (x, y) int
        Top-left of the warped image on the panorama surface.
    warped : ndarray
        The image, bilinear, reflected at its borders.
    mask : (h, w) uint8
        255 where the warped image has source pixels.
    """
    h, w = image.shape[:2]
    full = alpha_mask(image)  # a BGRA image's alpha is its mask; its colour is what is warped
    if full is None:
        full = np.full((h, w), 255, np.uint8)
    else:
        image = np.ascontiguousarray(image[:, :, :3])
    if coarse is not None and h * w >= COARSE_MAPS_MIN_PIXELS:
        maps = coarse_maps(warper, coarse, (w, h), kmat, rot)
        inverse = maps.affine()
        if inverse is not None:
            flags = cv2.WARP_INVERSE_MAP
            warped = cv2.warpAffine(
                image, inverse, maps.size, flags=flags | cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
            )
            mask = cv2.warpAffine(
                full, inverse, maps.size, flags=flags | cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT
            )
            return maps.corner, warped, mask
        corner = maps.corner
        xmap, ymap = maps.full()
    else:
        roi, xmap, ymap = warper.buildMaps((w, h), kmat, rot)
        corner = (int(roi[0]), int(roi[1]))
    warped = cv2.remap(image, xmap, ymap, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    mask = cv2.remap(full, xmap, ymap, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
    return corner, warped, mask


def warp_images(
    images: Sequence[np.ndarray],
    cameras: Sequence[cv2.detail.CameraParams],
    aspect: float,
    surface: str,
) -> Warped:
    """Project images (already scaled by ``aspect`` relative to the work images) and their
    masks onto ``surface`` (a ``cv2.PyRotationWarper`` type)."""
    warper = cv2.PyRotationWarper(surface, warp_scale(cameras) * aspect)
    corners, warped, masks = [], [], []
    for img, cam in zip(images, cameras, strict=True):
        corner, out, mask = project(warper, img, scaled_k(cam, aspect), cam.R)
        corners.append(corner)
        warped.append(out)
        masks.append(mask)
    return Warped(corners, warped, masks)
