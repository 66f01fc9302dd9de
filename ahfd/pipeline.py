"""The AHFD pipeline as pure functions: preprocess -> detect -> describe."""

from __future__ import annotations

import numpy as np

from .config import AHFDConfig, DescribeConfig
from .describe import IntensityPyramid
from .descriptors import DESCRIPTOR_TABLE, Keypoints
from .detect import Detections, detect
from .image import to_gray_float, validate_mask
from .observe import NULL_OBSERVER, Observer, log_detections, log_features, log_preprocessed
from .parallel import single_threaded_blas, submit
from .preprocess import Preprocessed, preprocess
from .types import Adaptive, Features

__all__ = ["describe", "extract", "extract_at"]


def _adaptive(pre: Preprocessed, det: Detections | None) -> Adaptive:
    return Adaptive(
        noise_sigma=pre.noise_sigma,
        smoothing_sigma=pre.smoothing_sigma,
        contrast=pre.contrast,
        entropy_threshold=det.entropy_threshold if det is not None else float("nan"),
        blocks_selected=int(det.selected.sum()) if det is not None else 0,
        blocks_total=int(det.selected.size) if det is not None else 0,
    )


def describe(
    pre: Preprocessed,
    xy: np.ndarray,
    scale: np.ndarray,
    response: np.ndarray,
    branch: np.ndarray,
    config: DescribeConfig | None = None,
    adaptive: Adaptive | None = None,
    pyramid: IntensityPyramid | None = None,
) -> Features:
    """Orientation and descriptors for keypoints on a preprocessed image (paper 3.5).

    Parameters
    ----------
    pre : Preprocessed
    xy : (N, 2) float32
    scale, response : (N,) float32
    branch : (N,) uint8
    config : DescribeConfig, optional
    adaptive : Adaptive, optional
        Carried into the result.
    pyramid : IntensityPyramid, optional
        ``IntensityPyramid(pre.image)``, perhaps built already (no other thread
        may be building it).

    Returns
    -------
    Features
        Described with the entry ``config.descriptor`` of
        :data:`ahfd.descriptors.DESCRIPTOR_TABLE`, whose norm it carries; keypoints
        that the descriptor could not describe are dropped (TEBLID drops none
        in OpenCV 5.1).
    """
    config = config or DescribeConfig()
    entry = DESCRIPTOR_TABLE[config.descriptor]
    pyr = pyramid if pyramid is not None else IntensityPyramid(pre.image)
    angle = np.zeros(xy.shape[0], np.float32) if config.upright else None
    out = entry.describe(Keypoints(pyr, pre.image_u8, xy, scale, angle), config)
    if out.kept is not None:
        xy, scale, response, branch = (a[out.kept] for a in (xy, scale, response, branch))
    return Features(
        xy=np.ascontiguousarray(xy, np.float32),
        scale=np.ascontiguousarray(scale, np.float32),
        angle=np.ascontiguousarray(out.angle, np.float32),
        response=np.ascontiguousarray(response, np.float32),
        branch=np.ascontiguousarray(branch, np.uint8),
        descriptors=out.descriptors,
        norm=entry.norm,
        image_size=pre.image.shape[:2],
        adaptive=adaptive,
    )


def extract(
    image: np.ndarray,
    config: AHFDConfig | None = None,
    mask: np.ndarray | None = None,
    *,
    observer: Observer = NULL_OBSERVER,
    name: str = "image",
) -> Features:
    """Detect and describe AHFD features (paper section 3).

    Parameters
    ----------
    image : ndarray
        Grey, BGR or BGRA; uint8, uint16, float32 or float64.
    config : AHFDConfig, optional
    mask : (H, W) array, optional
        Non-zero where keypoints may be detected.
    observer : Observer, optional
        Shown each stage's result (:mod:`ahfd.observe`); the default shows nothing.
    name : str, optional
        What error messages call the image (its file name, as the user gave it).

    Returns
    -------
    Features
        Strongest first; ``adaptive`` holds the automatic choices made.

    Examples
    --------
    >>> import ahfd, numpy as np
    >>> f = ahfd.extract(np.zeros((64, 64), np.uint8))
    >>> len(f), f.descriptors.shape
    (0, (0, 64))
    """
    config = config or AHFDConfig()
    gray = to_gray_float(image, name)
    valid_mask = validate_mask(mask, gray.shape, f"the mask of {name}")
    with single_threaded_blas():
        pre = preprocess(gray, config.preprocess)
        log_preprocessed(observer, gray, pre)
        # The descriptor's pyramid is built in the pool while detection runs.
        pyramid = IntensityPyramid(pre.image)
        pyramid_job = submit(pyramid.build)
        blob_image = pre.image_u8 if pre.exact_u8 else pre.image
        det = detect(blob_image, pre.image_u8, config.detect, config.entropy, valid_mask)
        log_detections(observer, det, gray.shape)
        pyramid_job.result()
        features = describe(
            pre, det.xy, det.scale, det.response, det.branch, config.describe, _adaptive(pre, det), pyramid
        )
    log_features(observer, features)
    return features


def extract_at(
    image: np.ndarray, xy: np.ndarray, scale: np.ndarray, config: AHFDConfig | None = None
) -> Features:
    """Describe given keypoints with AHFD's preprocessing and descriptor.

    Parameters
    ----------
    image : ndarray
    xy : (N, 2) float32
    scale : (N,) float32
        SURF scale s (``cv2.KeyPoint.size / 7.5``).
    config : AHFDConfig, optional

    Returns
    -------
    Features
        Branch is marked as blob; response is 1.
    """
    config = config or AHFDConfig()
    gray = to_gray_float(image)
    pre = preprocess(gray, config.preprocess)
    xy = np.asarray(xy, np.float32).reshape(-1, 2)
    scale = np.asarray(scale, np.float32).reshape(-1)
    n = xy.shape[0]
    with single_threaded_blas():
        return describe(
            pre,
            xy,
            scale,
            np.ones(n, np.float32),
            np.ones(n, np.uint8),
            config.describe,
            _adaptive(pre, None),
        )
