"""Whether the cameras the matches gave are believable: a panorama must not stretch its images.

Two crops of one flat photo match through a translation, which a rotating camera explains
only with an absurd focal length and tilt: the spherical panorama of them came out "ok" and
stretched about 1.8x. The warp of a believable camera set maps each image's centre about as
it is (a 360-degree panorama stretches only near its poles, which wave correction keeps its
images away from): :func:`stretch` measures the anisotropy of the warp's Jacobian at each used
image's centre, with the warper itself, and :func:`doubt` says when it is beyond
:data:`STRETCH_LIMIT`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .pixel_size import warp_jacobian
from .types import Camera

__all__ = ["STRETCH_LIMIT", "doubt", "stretch", "stretched"]

#: Largest believable ratio of the warp's two scales at an image's centre. The public sets and
#: the samples give at most 1.03; the stretched two-crop panorama gives 1.84.
STRETCH_LIMIT = 1.25


def stretch(cameras: Sequence[Camera], scale: float, warper: str) -> tuple[float, ...]:
    """Per camera, the ratio of the larger to the smaller singular value of the warp's Jacobian at
    its image's centre (1: the image keeps its shape; 2: stretched twice as much one way).

    ``scale`` and ``warper`` are the panorama's ``cv2.PyRotationWarper`` (:class:`stitch.types.Canvas`).
    """
    ratios = []
    for camera in cameras:
        s = np.linalg.svd(warp_jacobian(camera, scale, warper), compute_uv=False)
        ratios.append(float(s[0] / s[1]) if s[1] > 0 else float("inf"))
    return tuple(ratios)


def stretched(cameras: Sequence[Camera], scale: float, warper: str) -> tuple[str, ...]:
    """The images the cameras stretch beyond :data:`STRETCH_LIMIT` (see :func:`stretch`)."""
    ratios = stretch(cameras, scale, warper)
    return tuple(c.image for c, r in zip(cameras, ratios, strict=True) if r > STRETCH_LIMIT)


def doubt(cameras: Sequence[Camera], scale: float, warper: str) -> str | None:
    """Why the cameras are not believable (an image stretched beyond :data:`STRETCH_LIMIT`), or None."""
    ratios = stretch(cameras, scale, warper)
    if not ratios or max(ratios) <= STRETCH_LIMIT:
        return None
    k = int(np.argmax(ratios))
    return (
        f"the {warper} cameras stretch {cameras[k].image} {ratios[k]:.2f}x one way "
        "(the matches do not show a rotating camera: a flat scene, or a camera that moved)"
    )
