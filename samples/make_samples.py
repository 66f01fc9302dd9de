"""Make the embedded sample images from ``skimage.data`` (deterministic, license-clean).

Writes, next to this script (or into ``--out DIR``):

- ``pair/image1.png``, ``pair/image2.png`` and ``pair/H_1to2.json``: a detection and
  matching pair; image 2 is image 1 under a known homography (rotation, scale, mild
  perspective) with a gamma and gain change and a little Gaussian noise.
- ``panorama/panorama_1.png`` ... and ``panorama/truth.json``: overlapping crops of one
  photo, each under its own mild perspective warp and exposure gain, with the
  homography that maps each crop into the source photo.

Homographies follow OpenCV: ``x2 ~ H @ [x1, y1, 1]`` on (x, y) pixel coordinates whose
integer values are pixel centres, normalised so that ``H[2][2] == 1``.

Re-running the script rewrites byte-identical files (fixed seed, fixed PNG settings)::

    python samples/make_samples.py
"""

import argparse
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
import skimage
from skimage import data

#: Seed of the only random generator (the sensor noise).
SEED = 20250611
#: PNG settings: maximal zlib compression, default filter strategy (deterministic).
PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 9]
HERE = Path(__file__).resolve().parent

#: The detection pair: image 2 = photometric(warp(image 1)).
PAIR = {
    "source": "astronaut",
    "angle_deg": 20.0,
    "scale": 0.85,
    "perspective": (2.5e-4, -1.5e-4),
    "shift_px": (6.0, -4.0),
    "gamma": 0.8,
    "gain": 0.9,
    "noise_sigma": 2.0,
}


class Crop(NamedTuple):
    """One panorama image: a crop of the source and its own warp and exposure."""

    rect: tuple[int, int, int, int]  # x0, y0, width, height in the source
    angle_deg: float  # rotation about the crop's centre
    scale: float
    perspective: tuple[float, float]
    gain: float


#: The panorama: overlapping crops of one source photo.
PANORAMA = {
    "source": "coffee",
    "crops": [
        Crop((24, 36, 272, 328), angle_deg=-2.0, scale=1.00, perspective=(1.0e-4, 0.5e-4), gain=1.00),
        Crop((164, 30, 272, 328), angle_deg=1.5, scale=0.97, perspective=(-0.8e-4, 1.0e-4), gain=0.85),
        Crop((304, 38, 272, 328), angle_deg=2.5, scale=1.03, perspective=(0.6e-4, -0.8e-4), gain=1.10),
    ],
    "noise_sigma": 1.0,
}


def translation(tx: float, ty: float) -> np.ndarray:
    """3x3 homography of a translation by (tx, ty) pixels."""
    return np.array([[1.0, 0.0, tx], [0.0, 1.0, ty], [0.0, 0.0, 1.0]])


def warp_about(
    center: Sequence[float], angle_deg: float, scale: float, perspective: Sequence[float]
) -> np.ndarray:
    """Rotation, scale and perspective about ``center`` (x, y), as a normalised 3x3 homography.

    Parameters
    ----------
    center : (float, float)
        Fixed point of the rotation and scale, (x, y) pixels.
    angle_deg : float
        Counter-clockwise rotation on screen (y points down), degrees.
    scale : float
        Isotropic scale factor.
    perspective : (float, float)
        Bottom-row terms (per pixel from ``center``) of the perspective part.

    Returns
    -------
    H : (3, 3) float64
        With ``H[2, 2] == 1``.
    """
    a = math.radians(angle_deg)
    c, s = scale * math.cos(a), scale * math.sin(a)
    rs = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    p = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [perspective[0], perspective[1], 1.0]])
    h = translation(center[0], center[1]) @ p @ rs @ translation(-center[0], -center[1])
    return h / h[2, 2]


def photometric(
    image: np.ndarray, gain: float, gamma: float, noise_sigma: float, rng: np.random.Generator
) -> np.ndarray:
    """``255 * gain * (image / 255) ** gamma`` plus Gaussian noise, rounded to uint8.

    Parameters
    ----------
    image : ndarray, float32 in [0, 255]
    gain, gamma : float
    noise_sigma : float
        Standard deviation of the noise in 8-bit levels.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, uint8
    """
    out = 255.0 * gain * np.power(np.clip(image, 0.0, 255.0) / 255.0, gamma)
    out = out + rng.normal(0.0, noise_sigma, image.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def warp(image: np.ndarray, h: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` resampled so that output pixel ``x`` shows input pixel ``H^-1 x``.

    Parameters
    ----------
    image : ndarray
    h : (3, 3) homography from input to output pixels
    size : (width, height) of the output

    Returns
    -------
    ndarray, float32, black outside the input
    """
    return cv2.warpPerspective(
        image.astype(np.float32), h, size, flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT
    )


def source_gray(name: str) -> np.ndarray:
    """An RGB ``skimage.data`` photo as 8-bit grey (OpenCV's BT.601 weights).

    Grey keeps the PNG files a third of the colour size; AHFD works on grey anyway.
    """
    return cv2.cvtColor(getattr(data, name)(), cv2.COLOR_RGB2GRAY)


def matrix(h: np.ndarray) -> list[list[float]]:
    """A homography as nested lists with ``H[2][2] == 1`` (for JSON)."""
    h = h / h[2, 2]
    return [[float(v) for v in row] for row in h]


def write_png(path: Path, image: np.ndarray) -> None:
    """Write ``image`` as PNG with fixed settings, failing loudly."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image, PNG_PARAMS):
        raise OSError(f"could not write {path}")


#: A JSON list of numbers only, as ``json.dumps(indent=2)`` spreads it over lines.
_NUMBER_LIST = re.compile(r"\[\s+(-?[0-9][-+.0-9eE]*(?:,\s+-?[0-9][-+.0-9eE]*)*)\s+\]")


def write_json(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` as indented JSON, each list of numbers on one line."""
    text = json.dumps(payload, indent=2)
    text = _NUMBER_LIST.sub(lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + "\n", encoding="utf-8")


def make_pair(out: Path, rng: np.random.Generator) -> None:
    """Write ``pair/image1.png``, ``pair/image2.png`` and ``pair/H_1to2.json``."""
    p = PAIR
    image1 = source_gray(p["source"])
    hgt, wid = image1.shape[:2]
    center = ((wid - 1) / 2.0, (hgt - 1) / 2.0)
    h = translation(*p["shift_px"]) @ warp_about(center, p["angle_deg"], p["scale"], p["perspective"])
    h = h / h[2, 2]
    image2 = photometric(warp(image1, h, (wid, hgt)), p["gain"], p["gamma"], p["noise_sigma"], rng)
    write_png(out / "pair" / "image1.png", image1)
    write_png(out / "pair" / "image2.png", image2)
    write_json(
        out / "pair" / "H_1to2.json",
        {
            "H_1to2": matrix(h),
            "convention": "x2 ~ H_1to2 @ [x1, y1, 1]; (x, y) pixels, integer = pixel centre",
            "image1": "image1.png",
            "image2": "image2.png",
            "size": [wid, hgt],
            "made_by": "samples/make_samples.py",
            "source": f"skimage.data.{p['source']}() (scikit-image {skimage.__version__})",
            "transform": {k: v for k, v in p.items() if k != "source"},
        },
    )


def make_panorama(out: Path, rng: np.random.Generator) -> None:
    """Write ``panorama/panorama_<i>.png`` and ``panorama/truth.json``."""
    p = PANORAMA
    src = source_gray(p["source"])
    src_h, src_w = src.shape[:2]
    images = []
    for i, crop in enumerate(p["crops"], start=1):
        x0, y0, w, h = crop.rect
        center = (x0 + (w - 1) / 2.0, y0 + (h - 1) / 2.0)
        # source -> crop: warp about the crop's centre, then move the crop's origin to (0, 0).
        h_src_to_i = translation(-x0, -y0) @ warp_about(center, crop.angle_deg, crop.scale, crop.perspective)
        h_i_to_src = np.linalg.inv(h_src_to_i)
        corners = np.float64([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]]).reshape(-1, 1, 2)
        back = cv2.perspectiveTransform(corners, h_i_to_src).reshape(-1, 2)
        if not ((back >= 0).all() and (back[:, 0] <= src_w - 1).all() and (back[:, 1] <= src_h - 1).all()):
            raise ValueError(f"panorama_{i}: the warped crop leaves the source photo; shrink it")
        name = f"panorama_{i}.png"
        image = photometric(warp(src, h_src_to_i, (w, h)), crop.gain, 1.0, p["noise_sigma"], rng)
        write_png(out / "panorama" / name, image)
        images.append(
            {
                "image": name,
                "size": [w, h],
                "H_to_source": matrix(h_i_to_src),
                "crop": {"x0": x0, "y0": y0, "width": w, "height": h},
                **{k: v for k, v in crop._asdict().items() if k != "rect"},
            }
        )
    write_json(
        out / "panorama" / "truth.json",
        {
            "convention": "x_source ~ H_to_source @ [x, y, 1]; (x, y) pixels, integer = pixel centre",
            "pairwise": "x_j ~ inv(H_to_source[j]) @ H_to_source[i] @ x_i",
            "source": f"skimage.data.{p['source']}() (scikit-image {skimage.__version__})",
            "source_size": [src_w, src_h],
            "noise_sigma": p["noise_sigma"],
            "made_by": "samples/make_samples.py",
            "images": images,
        },
    )


def main(argv: Sequence[str] | None = None) -> None:
    """Write every sample under ``--out`` (default: this script's folder)."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=HERE, help="folder to write into (default: %(default)s)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(SEED)
    make_pair(args.out, rng)
    make_panorama(args.out, rng)


if __name__ == "__main__":
    main()
