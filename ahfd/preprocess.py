"""Paper 3.2: noise estimation, noise-driven Gaussian smoothing and contrast enhancement."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .config import PreprocessConfig
from .parallel import scratch

__all__ = ["Preprocessed", "enhance_contrast", "estimate_noise", "preprocess", "smoothing_sigma"]

# Immerkaer's Laplacian-difference kernel: it cancels image structure up to
# second order, leaving mostly noise.
_IMMERKAER = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], dtype=np.float32)


_MIN_SIGMA = 0.05


@dataclass(frozen=True, eq=False)
class Preprocessed:
    """Output of :func:`preprocess`.

    Attributes
    ----------
    image : (H, W) float32
        Smoothed, contrast-enhanced grey image in [0, 1].
    image_u8 : (H, W) uint8
        The same, quantised (for FAST and the entropy histogram).
    noise_sigma, smoothing_sigma : float
        Noise estimate and the Gaussian sigma applied.
    contrast : str
        Contrast method applied.
    """

    image: np.ndarray
    image_u8: np.ndarray
    noise_sigma: float
    smoothing_sigma: float
    contrast: str

    @property
    def exact_u8(self) -> bool:
        """Whether ``image`` is ``image_u8 / 255`` (so integer kernels may run on ``image_u8``)."""
        return self.contrast != "none"


def estimate_noise(gray: np.ndarray) -> float:
    """Standard deviation of additive Gaussian noise (Immerkaer 1996).

    Parameters
    ----------
    gray : (H, W) float32
        Grey image in [0, 1].

    Returns
    -------
    float
        ``sqrt(pi / 2) / (6 (W - 2) (H - 2)) * sum |gray * N|`` with N the
        3x3 Laplacian-difference kernel (borders excluded).
    """
    h, w = gray.shape
    if h < 3 or w < 3:
        return 0.0
    response = cv2.filter2D(
        gray, cv2.CV_32F, _IMMERKAER, dst=scratch("noise.response", (h, w)), borderType=cv2.BORDER_REFLECT
    )
    total = cv2.norm(response[1:-1, 1:-1], cv2.NORM_L1)  # sum |.| in float64, one pass
    return float(np.sqrt(np.pi / 2.0) * total / (6.0 * (w - 2) * (h - 2)))


def smoothing_sigma(noise_sigma: float, config: PreprocessConfig) -> float:
    """Gaussian sigma for a noise level (paper 3.7); ``config.sigma`` overrides."""
    if config.sigma is not None:
        return float(config.sigma)
    lo, hi = config.sigma_range
    return float(np.clip(config.sigma_per_noise * noise_sigma, lo, hi))


def enhance_contrast(image_u8: np.ndarray, config: PreprocessConfig) -> np.ndarray:
    """Histogram equalisation or CLAHE of an 8-bit grey image."""
    if config.contrast == "clahe":
        tiles = config.clahe_tiles
        return cv2.createCLAHE(clipLimit=config.clahe_clip, tileGridSize=(tiles, tiles)).apply(image_u8)
    if config.contrast == "equalize":
        return cv2.equalizeHist(image_u8)
    return image_u8


def preprocess(gray: np.ndarray, config: PreprocessConfig | None = None) -> Preprocessed:
    """Smooth by the noise estimate, then enhance contrast (paper 3.2).

    Parameters
    ----------
    gray : (H, W) float32
        Grey image in [0, 1] (see :func:`ahfd.image.to_gray_float`).
    config : PreprocessConfig, optional

    Returns
    -------
    Preprocessed
    """
    config = config or PreprocessConfig()
    noise = estimate_noise(gray)
    sigma = smoothing_sigma(noise, config)
    if sigma < _MIN_SIGMA:  # a kernel this narrow would not change the image
        sigma = 0.0
    enhanced = config.contrast != "none"
    # With contrast enhancement the smoothed and quantised images are temporaries: reused buffers.
    smoothed_buf = scratch("preprocess.smoothed", gray.shape) if enhanced else None
    quantised_buf = scratch("preprocess.u8", gray.shape, np.uint8) if enhanced else None
    smoothed = (
        cv2.GaussianBlur(gray, (0, 0), sigma, dst=smoothed_buf, borderType=cv2.BORDER_REFLECT)
        if sigma
        else gray
    )
    image_u8 = enhance_contrast(cv2.convertScaleAbs(smoothed, quantised_buf, alpha=255.0), config)
    # Downstream stages see the enhanced image (or the smoothed one when contrast is off).
    image = np.multiply(image_u8, np.float32(1.0 / 255.0), dtype=np.float32) if enhanced else smoothed
    return Preprocessed(image, image_u8, noise, sigma, config.contrast)
