"""Synthetic pairs of the paper's Table 1: a source image and a transformed copy with its exact homography.

Geometric transformations act about the image centre ``c = ((w - 1) / 2, (h - 1) / 2)``
(OpenCV pixel-centre convention) and are applied with ``cv2.warpPerspective``
(bilinear, black border); the warped image keeps the source size, so content
leaves the frame (scale 1.3, rotation) or a black border appears (scale 0.7).
Photometric transformations keep the geometry (H = identity). Noise comes
from a ``numpy`` Generator seeded by the run seed and the (source,
transformation) names, so a pair is rebuilt bit for bit on any worker.

Sources are referred to by :class:`Source` (a bundled ``skimage.data`` name or
a file path) and rebuilt where they are used, so workers receive recipes, not
arrays.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "BUNDLED",
    "IMAGE_SUFFIXES",
    "QUICK_BUNDLED",
    "TRANSFORMS",
    "TUNING_IMAGES",
    "Source",
    "Transform",
    "apply",
    "folder_sources",
    "homography",
    "load_source",
    "to_gray_u8",
]

#: ``skimage.data`` images that AHFD's own design decisions were tuned on
#: (``benchmarks/synthetic_pairs.py``); the default evaluation leaves them out.
TUNING_IMAGES = (
    "astronaut",
    "coffee",
    "chelsea",
    "rocket",
    "camera",
    "brick",
    "grass",
    "gravel",
    "hubble_deep_field",
)
#: Bundled ``skimage.data`` images used by default: varied content (tissue, coins, craters, cells,
#: an indoor object, printed text), none of them in :data:`TUNING_IMAGES`.
BUNDLED = ("immunohistochemistry", "coins", "moon", "cell", "clock", "page")
#: Subset used by ``--quick``.
QUICK_BUNDLED = ("immunohistochemistry", "coins")
#: File name endings read from an ``--images`` folder.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".ppm", ".pgm", ".webp")


@dataclass(frozen=True)
class Transform:
    """One synthetic transformation.

    Attributes
    ----------
    key : str
        Identifier used in options and JSON (``"sv-30"``).
    label : str
        Column label of the paper's Table 1 (``"SV -30%"``).
    scale : float
        Isotropic scale about the centre.
    angle : float
        Rotation about the centre in degrees, counter-clockwise as displayed
        (``cv2.getRotationMatrix2D`` convention).
    blur_sigma : float
        Gaussian blur sigma in pixels (0: none).
    noise_sigma : float
        Additive Gaussian noise sigma in grey levels of 255 (0: none).
    gamma, gain : float
        Illumination change ``out = gain * 255 * (in / 255) ** gamma``.
    """

    key: str
    label: str
    scale: float = 1.0
    angle: float = 0.0
    blur_sigma: float = 0.0
    noise_sigma: float = 0.0
    gamma: float = 1.0
    gain: float = 1.0

    @property
    def geometric(self) -> bool:
        """Whether the transformation moves pixels (H is not the identity)."""
        return self.scale != 1.0 or self.angle != 0.0


#: key -> Transform, in the paper's order (Table 1 plus noise and illumination from section 4).
TRANSFORMS: dict[str, Transform] = {
    t.key: t
    for t in (
        Transform("sv-30", "SV -30%", scale=0.7),
        Transform("sv+30", "SV +30%", scale=1.3),
        Transform("rot+45", "Rot +45°", angle=45.0),
        Transform("rot-45", "Rot -45°", angle=-45.0),
        Transform("blur", "Blur", blur_sigma=2.0),
        Transform("noise", "Noise", noise_sigma=10.0),
        Transform("illumination", "Illumination", gamma=1.5, gain=0.8),
    )
}


@dataclass(frozen=True)
class Source:
    """A source image by reference.

    Attributes
    ----------
    name : str
        Short name used in pair names (``"astronaut"``, a file stem).
    path : Path or None
        Image file; None for the bundled ``skimage.data`` image ``name``.
    """

    name: str
    path: Path | None = None


def to_gray_u8(image: np.ndarray, rgb: bool = False) -> np.ndarray:
    """Grey uint8 copy of a grey, colour (BGR, or RGB when ``rgb``) or alpha image.

    Parameters
    ----------
    image : ndarray
        (H, W), (H, W, 1), (H, W, 3) or (H, W, 4); uint8 or uint16.
    rgb : bool
        Channel order is RGB(A) (``skimage``) rather than BGR(A) (OpenCV).

    Returns
    -------
    (H, W) uint8
    """
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 or uint16 image, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        return np.ascontiguousarray(image)
    if image.ndim == 3 and image.shape[2] in (3, 4):
        code = {
            (3, False): cv2.COLOR_BGR2GRAY,
            (4, False): cv2.COLOR_BGRA2GRAY,
            (3, True): cv2.COLOR_RGB2GRAY,
            (4, True): cv2.COLOR_RGBA2GRAY,
        }[(image.shape[2], rgb)]
        return cv2.cvtColor(image, code)
    raise ValueError(f"shape {image.shape} is not an image")


def load_source(source: Source) -> np.ndarray:
    """Grey uint8 pixels of ``source``.

    Raises
    ------
    ValueError
        When the file cannot be read as an image or the bundled name is unknown.
    """
    if source.path is None:
        import skimage.data

        loader = getattr(skimage.data, source.name, None)
        if loader is None or source.name.startswith("_"):
            raise ValueError(f"skimage.data has no image {source.name!r}")
        return to_gray_u8(np.asarray(loader()), rgb=True)
    image = cv2.imread(str(source.path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"{source.path}: OpenCV cannot read this file as an image")
    return to_gray_u8(image)


def folder_sources(folder: Path) -> tuple[Source, ...]:
    """Every image file of ``folder`` (by suffix, sorted by name; not recursive)."""
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    return tuple(Source(p.stem, p) for p in files)


def homography(transform: Transform, shape: tuple[int, int]) -> np.ndarray:
    """Exact homography (3, 3) float64 mapping source pixels to transformed pixels.

    Parameters
    ----------
    transform : Transform
    shape : (int, int)
        (height, width) of the source image.
    """
    h, w = shape
    affine = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), transform.angle, transform.scale)
    return np.vstack([affine, [0.0, 0.0, 1.0]])


def _noise_rng(seed: int, source_name: str, key: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(f"{source_name}/{key}".encode())])


def apply(
    transform: Transform, image: np.ndarray, seed: int = 0, source_name: str = ""
) -> tuple[np.ndarray, np.ndarray]:
    """Transformed copy of a grey uint8 image and the homography from it to the copy.

    Parameters
    ----------
    transform : Transform
    image : (H, W) uint8
    seed : int
        Run seed; with ``source_name`` and ``transform.key`` it seeds the noise.
    source_name : str

    Returns
    -------
    warped : (H, W) uint8
    hom : (3, 3) float64
        ``x_warped ~ H @ x_source``.
    """
    h, w = image.shape[:2]
    hom = homography(transform, (h, w))
    out = image
    if transform.geometric:
        out = cv2.warpPerspective(
            out, hom, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
    if transform.blur_sigma > 0:
        out = cv2.GaussianBlur(out, (0, 0), transform.blur_sigma)
    if transform.noise_sigma > 0:
        noise = _noise_rng(seed, source_name, transform.key).normal(0.0, transform.noise_sigma, out.shape)
        out = np.clip(np.rint(out + noise), 0, 255).astype(np.uint8)
    if transform.gamma != 1.0 or transform.gain != 1.0:
        level = transform.gain * 255.0 * (np.arange(256) / 255.0) ** transform.gamma
        out = np.clip(np.rint(level), 0, 255).astype(np.uint8)[out]
    return np.ascontiguousarray(out), hom
