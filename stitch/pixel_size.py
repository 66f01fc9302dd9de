"""The physical size of the panorama's pixels, from the inputs' and the cameras.

Scans of a slide or a map carry their pixel size (OME ``PhysicalSizeX/Y``, TIFF resolution);
the mosaic should too. A panorama pixel covers ``J^-1`` input pixels, ``J`` the Jacobian of
the warp (input pixel -> panorama pixel) at the image's centre, measured with the warper
itself; every used image must give the same size (within :data:`AGREEMENT`), else the
panorama gets none and the report says why.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from infra.meta import ImageMeta, length_unit

from .types import Camera, Canvas, PixelSize

__all__ = ["AGREEMENT", "panorama_pixel_size", "warp_jacobian"]

#: Relative spread of the per-image estimates beyond which the panorama gets no pixel size.
AGREEMENT = 0.02


def warp_jacobian(camera: Camera, scale: float, warper: str) -> np.ndarray:
    """d(panorama pixel) / d(input pixel) at the image's centre, through ``cv2.PyRotationWarper(warper,
    scale)``: (2, 2)."""
    f, (cx, cy) = camera.focal_px, camera.principal_point
    k = np.array([[f, 0, cx], [0, f * camera.aspect, cy], [0, 0, 1]], np.float32)
    r = np.asarray(camera.rotation, np.float32)
    warp = cv2.PyRotationWarper(warper, scale)
    h, w = camera.size
    x, y = (w - 1) / 2.0, (h - 1) / 2.0
    at = [np.asarray(warp.warpPoint((px, py), k, r), np.float64) for px, py in ((x - 0.5, y), (x + 0.5, y))]
    at += [np.asarray(warp.warpPoint((px, py), k, r), np.float64) for px, py in ((x, y - 0.5), (x, y + 0.5))]
    return np.stack([at[1] - at[0], at[3] - at[2]], 1)


def panorama_pixel_size(
    metas: Sequence[ImageMeta], cameras: Sequence[Camera], canvas: Canvas | None, warper: str
) -> PixelSize:
    """The physical size of a panorama pixel.

    Parameters
    ----------
    metas : sequence of ImageMeta
        Of every input, in input order.
    cameras : sequence of Camera
        Of the used images (:attr:`Camera.index` into ``metas``).
    canvas : Canvas or None
    warper : str
        The ``cv2.PyRotationWarper`` type the panorama was composed with.

    Returns
    -------
    PixelSize
    """
    used = [metas[c.index] for c in cameras]
    with_size = [m for m in used if m.pixel_size is not None]
    if not with_size:
        return PixelSize()
    if len(with_size) < len(used) or canvas is None:
        return PixelSize(reason="not every used image has a pixel size")
    units = {length_unit(m.unit) for m in used}
    if len(units) != 1 or None in units:
        return PixelSize(reason="the images' pixel sizes are in different or unknown units")
    (unit,) = units
    sizes = []
    for camera, meta in zip(cameras, used, strict=True):
        step = np.linalg.inv(warp_jacobian(camera, canvas.scale, warper))  # input pixels per panorama pixel
        sizes.append(np.linalg.norm(np.diag(meta.pixel_size or (1.0, 1.0)) @ step, axis=0))
    spread = np.ptp(sizes, axis=0) / np.mean(sizes, axis=0)
    if float(spread.max()) > AGREEMENT:
        return PixelSize(
            reason=f"the images give panorama pixel sizes {100 * float(spread.max()):.0f} % apart "
            "(different magnifications or a projection that stretches them)"
        )
    mean = np.mean(sizes, axis=0)
    return PixelSize((round(float(mean[0]), 9), round(float(mean[1]), 9)), unit)
