"""Stage 8, compose: warp the full-resolution images, apply gains and seams, and blend.

One image at a time: while the blender takes image n, a second thread reads (if it was not
kept), warps and compensates image n + 1, so at most two warped images are in memory
besides the blender's canvas. The canvas is the union of the images' warp rois; the result
is cropped to the union of the maps' rois (``warpRoi`` may be a pixel larger).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from .blend import Claims, StripBlender, blender_for, feedable, from_blender
from .exposure import apply_gains
from .load import Loaded, full_image, resize
from .warp import MAP_STEP, project, scaled_k, warp_scale

__all__ = ["compose"]

#: Seam masks are dilated by one pixel (OpenCV's default 3 x 3 kernel) before they are scaled.
SEAM_DILATION = np.ones((3, 3), np.uint8)

#: An image ready for the blender: its corner on the canvas, its pixels and its mask.
Prepared = tuple[tuple[int, int], np.ndarray, np.ndarray]


def _rect(roi: Sequence[int]) -> tuple[int, int, int, int]:
    return int(roi[0]), int(roi[1]), int(roi[2]), int(roi[3])


def _canvas(bounds: Sequence[Sequence[int]]) -> tuple[int, int, int, int]:
    """The (x, y, w, h) union of the rois ``bounds``."""
    return _rect(
        cv2.detail.resultRoi(corners=[(r[0], r[1]) for r in bounds], sizes=[(r[2], r[3]) for r in bounds])
    )


def _blend(
    blender: cv2.detail.Blender | StripBlender,
    prepare: Callable[[int], Prepared],
    count: int,
    claims: Claims | None,
) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int, int]]:
    """Feed the ``count`` prepared images to ``blender`` (the next one prepared meanwhile) and
    blend: the result, its mask and the union of the fed images' rois."""
    corners, shapes = [], []
    with ThreadPoolExecutor(1) as pool:
        pending = pool.submit(prepare, 0)
        for n in range(count):
            corner, warped, mask = pending.result()
            if n + 1 < count:
                pending = pool.submit(prepare, n + 1)
            if claims is not None:
                mask = claims.claim(corner, mask)
            corners.append(corner)
            shapes.append((warped.shape[1], warped.shape[0]))
            blender.feed(feedable(blender, warped), mask, corner)
            del warped, mask
    result, result_mask = blender.blend(None, None)  # type: ignore[call-overload]  # zero outside the mask
    return result, result_mask, _rect(cv2.detail.resultRoi(corners=corners, sizes=shapes))


def compose(
    loaded: Loaded,
    keep: Sequence[int],
    cameras: Sequence[cv2.detail.CameraParams],
    gains: Sequence[np.ndarray],
    seams: Sequence[np.ndarray],
    surface: str,
    blender: str,
    strength: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Warp images ``keep`` at the compose scale onto ``surface``, apply their gains and seams,
    and blend them with ``BLENDERS[blender]`` at ``strength`` percent.

    Returns
    -------
    panorama : (H, W, 3) uint8 or uint16
        The inputs' depth (16 bit when any input is), black outside the images.
    mask : (H, W) uint8
        255 where the panorama has pixels.
    """
    compose_scale = loaded.scales.compose
    aspect = compose_scale / loaded.scales.work
    warper = cv2.PyRotationWarper(surface, warp_scale(cameras) * aspect)
    coarse = cv2.PyRotationWarper(surface, warp_scale(cameras) * aspect / MAP_STEP)
    sizes = [loaded.sizes[k] for k in keep]
    sizes = [(round(h * compose_scale), round(w * compose_scale)) for h, w in sizes]
    kmats = [scaled_k(cam, aspect) for cam in cameras]
    bounds = [
        warper.warpRoi((w, h), kmat, cam.R) for (h, w), kmat, cam in zip(sizes, kmats, cameras, strict=True)
    ]
    canvas = _canvas(bounds)

    def prepare(n: int) -> Prepared:
        img = resize(full_image(loaded, keep[n]), compose_scale, cv2.INTER_LINEAR_EXACT)
        corner, warped, mask = project(warper, img, kmats[n], cameras[n].R, coarse)
        del img
        warped = apply_gains(warped, gains[n])
        seam = cv2.resize(
            cv2.dilate(seams[n], SEAM_DILATION),
            (mask.shape[1], mask.shape[0]),
            interpolation=cv2.INTER_LINEAR,
        )
        return corner, warped, cv2.bitwise_and(seam, mask)

    claims = Claims(canvas) if loaded.depth == np.uint16 else None
    result, result_mask, (x, y, w, h) = _blend(
        blender_for(canvas, blender, strength, cv2.getNumThreads()), prepare, len(keep), claims
    )
    inner = np.s_[y - canvas[1] : y - canvas[1] + h, x - canvas[0] : x - canvas[0] + w]
    return from_blender(result[inner], loaded.depth), np.ascontiguousarray(result_mask[inner])
