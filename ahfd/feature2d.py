"""OpenCV ``Feature2D``-style wrappers: :class:`AHFD` and a faithful :class:`SURF`.

They take and return what OpenCV code expects (tuples of ``cv2.KeyPoint``
and descriptor arrays), so either drops into an existing OpenCV pipeline.
The typed API (:func:`ahfd.extract`, :func:`ahfd.match`) sits beside them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from .config import AHFDConfig, with_options
from .describe import SURF64, SURF_LENGTH, IntensityPyramid, orientations, surf_descriptors
from .descriptors import DESCRIPTOR_TABLE
from .errors import InvalidParameterError
from .hessian import fast_hessian
from .image import to_gray_float, validate_mask
from .parallel import single_threaded_blas
from .pipeline import extract, extract_at
from .types import SIZE_PER_SCALE, Features

__all__ = ["AHFD", "SURF"]


def _keypoint_arrays(keypoints: Sequence[cv2.KeyPoint], image: object) -> tuple[np.ndarray, np.ndarray]:
    """(xy (N, 2) float32, scale (N,) float32) of the OpenCV keypoints that lie on ``image``.

    As OpenCV's ``compute`` does, keypoints that cannot be described are dropped: here those
    at a NaN or infinite position or outside the image (the returned keypoints say which).
    """
    if len(keypoints) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
    xy = np.asarray(cv2.KeyPoint.convert(list(keypoints)), np.float32).reshape(-1, 2)
    size = np.array([k.size for k in keypoints], np.float32)
    if not np.all(size > 0):
        raise InvalidParameterError("keypoints need a positive size (the detector's scale); got size <= 0")
    if isinstance(image, np.ndarray) and image.ndim >= 2:  # else the image's own check speaks
        h, w = image.shape[:2]
        with np.errstate(invalid="ignore"):
            on = np.isfinite(xy).all(1) & (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1)
            on &= (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
        xy, size = xy[on], size[on]
    return xy, size / SIZE_PER_SCALE


class _Feature2DBase:
    """What AHFD and SURF share: OpenCV's method names on top of ``_features``."""

    norm: int = cv2.NORM_L2
    _cv_type: int = cv2.CV_32F

    def _features(self, image: np.ndarray, mask: np.ndarray | None) -> Features:
        raise NotImplementedError

    def _features_at(self, image: np.ndarray, keypoints: Sequence[cv2.KeyPoint]) -> Features:
        raise NotImplementedError

    def detect(self, image: np.ndarray, mask: np.ndarray | None = None) -> tuple[cv2.KeyPoint, ...]:
        """Keypoints of ``image`` (strongest first)."""
        return tuple(self._features(image, mask).keypoints())

    def compute(
        self, image: np.ndarray, keypoints: Sequence[cv2.KeyPoint]
    ) -> tuple[tuple[cv2.KeyPoint, ...], np.ndarray]:
        """Descriptors for given keypoints; orientation is recomputed (unless upright).

        Keypoints at a NaN position or outside the image are dropped, as OpenCV drops those it
        cannot describe: the keypoints returned are the ones described.
        """
        f = self._features_at(image, keypoints)
        return tuple(f.keypoints()), f.descriptors

    def detectAndCompute(  # noqa: N802 (OpenCV's name)
        self,
        image: np.ndarray,
        mask: np.ndarray | None = None,
        keypoints: Sequence[cv2.KeyPoint] | None = None,
        useProvidedKeypoints: bool = False,  # noqa: N803 (OpenCV's name)
    ) -> tuple[tuple[cv2.KeyPoint, ...], np.ndarray]:
        """Keypoints and their descriptors, like ``cv2.Feature2D.detectAndCompute``.

        With ``useProvidedKeypoints=True`` the given ``keypoints`` are described
        (as :meth:`compute` does) instead of detecting new ones.
        """
        if useProvidedKeypoints:
            return self.compute(image, keypoints or ())
        f = self._features(image, mask)
        return tuple(f.keypoints()), f.descriptors

    def defaultNorm(self) -> int:  # noqa: N802
        return self.norm

    def descriptorType(self) -> int:  # noqa: N802
        return self._cv_type

    def getDefaultName(self) -> str:  # noqa: N802
        return f"Feature2D.{type(self).__name__}"


class AHFD(_Feature2DBase):
    """Adaptive Hybrid Feature Detector with an OpenCV ``Feature2D`` interface.

    Parameters
    ----------
    config : AHFDConfig, optional
        Full configuration; flat ``options`` override its fields.
    **options
        Any field of the stage configs, e.g. ``max_keypoints=2000``,
        ``descriptor="binary"``, ``contrast="equalize"`` (see
        :func:`ahfd.config.option_names`).

    Examples
    --------
    >>> import ahfd, cv2, numpy as np
    >>> det = ahfd.AHFD(max_keypoints=500)
    >>> kps, desc = det.detectAndCompute(np.zeros((64, 64), np.uint8), None)
    >>> len(kps), desc.shape, det.defaultNorm() == cv2.NORM_L2
    (0, (0, 64), True)
    """

    def __init__(self, config: AHFDConfig | None = None, **options: Any) -> None:
        self.config = with_options(config or AHFDConfig(), **options)
        self._descriptor = DESCRIPTOR_TABLE[self.config.describe.descriptor]
        self.norm = self._descriptor.norm
        self._cv_type = self._descriptor.cv_type

    def extract(self, image: np.ndarray, mask: np.ndarray | None = None) -> Features:
        """Typed result of detection and description (see :func:`ahfd.extract`)."""
        return extract(image, self.config, mask)

    _features = extract

    def _features_at(self, image: np.ndarray, keypoints: Sequence[cv2.KeyPoint]) -> Features:
        xy, scale = _keypoint_arrays(keypoints, image)
        return extract_at(image, xy, scale, self.config)

    def descriptorSize(self) -> int:  # noqa: N802
        return self._descriptor.length(self.config.describe)

    def __repr__(self) -> str:
        changed = {k: v for k, v in self.config.options().items() if AHFDConfig().options()[k] != v}
        return f"AHFD({', '.join(f'{k}={v!r}' for k, v in changed.items())})"


class SURF(_Feature2DBase):
    """Faithful SURF (Bay et al. 2008): Fast-Hessian + SURF-64, no preprocessing.

    OpenCV's SURF is not in the OpenCV 5 wheels (patent), so this serves as
    the SURF baseline. Defaults follow OpenCV's ``SURF_create``.

    Parameters
    ----------
    hessian_threshold : float
        On 8-bit intensities, as in OpenCV (100).
    octaves, octave_layers : int
        4 and 2 (so 4 filter layers per octave).
    upright : bool
    """

    def __init__(
        self,
        hessian_threshold: float = 100.0,
        octaves: int = 4,
        octave_layers: int = 2,
        upright: bool = False,
    ) -> None:
        if not 0 <= hessian_threshold <= 255.0**2 or octaves < 1 or octave_layers < 1:  # NaN too
            raise InvalidParameterError(
                f"SURF(hessian_threshold={hessian_threshold}, octaves={octaves}, "
                f"octave_layers={octave_layers}): use a threshold of 0..65025 (on 8-bit intensities) "
                "and at least one octave and layer"
            )
        self.hessian_threshold = hessian_threshold
        self.octaves = octaves
        self.octave_layers = octave_layers
        self.upright = upright

    def _describe(
        self, gray: np.ndarray, xy: np.ndarray, scale: np.ndarray, response: np.ndarray
    ) -> Features:
        pyr = IntensityPyramid(gray)
        with single_threaded_blas():
            angle = np.zeros(xy.shape[0], np.float32) if self.upright else orientations(pyr, xy, scale)
            desc = surf_descriptors(pyr, xy, scale, angle, SURF64)
        return Features(
            xy.astype(np.float32),
            scale.astype(np.float32),
            angle,
            response.astype(np.float32),
            np.ones(xy.shape[0], np.uint8),
            desc,
            cv2.NORM_L2,
            gray.shape[:2],
        )

    def _features(self, image: np.ndarray, mask: np.ndarray | None) -> Features:
        gray = to_gray_float(image)
        valid_mask = validate_mask(mask, gray.shape)
        blobs = fast_hessian(gray, self.octaves, self.octave_layers + 2, self.hessian_threshold / 255.0**2)
        xy, scale, response = blobs.xy, blobs.scale, blobs.response
        h, w = gray.shape
        keep = (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
        if valid_mask is not None:
            col = np.clip(np.rint(xy[:, 0]).astype(np.int64), 0, w - 1)
            row = np.clip(np.rint(xy[:, 1]).astype(np.int64), 0, h - 1)
            keep &= valid_mask[row, col]
        order = np.nonzero(keep)[0]
        order = order[np.argsort(-response[order], kind="stable")]
        return self._describe(gray, xy[order], scale[order], response[order])

    def _features_at(self, image: np.ndarray, keypoints: Sequence[cv2.KeyPoint]) -> Features:
        gray = to_gray_float(image)
        xy, scale = _keypoint_arrays(keypoints, image)
        return self._describe(gray, xy, scale, np.ones(xy.shape[0], np.float32))

    def descriptorSize(self) -> int:  # noqa: N802
        return SURF_LENGTH

    def __repr__(self) -> str:
        return (
            f"SURF(hessian_threshold={self.hessian_threshold}, octaves={self.octaves}, "
            f"octave_layers={self.octave_layers}, upright={self.upright})"
        )
