"""Do keypoints follow a sub-pixel shift of the image? AHFD per branch beside SIFT, in one run.

Each image is shifted by ``s`` px in x and y (bilinear, as ``registration_pairs.py --perturb
shift`` does) and the detector runs on both. A keypoint is found again when the shifted image
has one of the same method (and branch) within 1 px of where it went, at a scale within 10 %.
For those, the report gives the mean displacement (``s`` for a detector that follows the image;
0 for one locked to the pixel grid) and the median distance from where the keypoint went.
Issue 16, items 1 and 4: a detector that does not follow the image localises worse and makes
the registration move when its input moves by less than a pixel.

    python benchmarks/subpixel_shift.py [IMAGE ...] [--shifts 0.25,0.5] [--registration]

Without images it uses the moving images of ../shared/data/registration/pairs.json when
present, else four skimage.data photographs. ``--registration`` runs AHFD with the
registration's detector settings (``RegisterConfig().features``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

import ahfd
from ahfd.types import BLOB, CORNER
from register.config import RegisterConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from registration_pairs import DEFAULT as MANIFEST

#: Keypoints of a grey uint8 image by method (and branch): ((N, 2) xy, (N,) scale).
Keypoints = dict[str, tuple[np.ndarray, np.ndarray]]


def _images(paths: list[str]) -> list[tuple[str, np.ndarray]]:
    if paths:
        return [(p, cv2.imread(p, cv2.IMREAD_GRAYSCALE)) for p in paths]
    if MANIFEST.exists():
        root = MANIFEST.parent
        return [
            (e["name"], cv2.imread(str(root / e["moving"]), cv2.IMREAD_GRAYSCALE))
            for e in json.loads(MANIFEST.read_text())
        ]
    import skimage.data

    return [
        (name, cv2.cvtColor(getattr(skimage.data, name)(), cv2.COLOR_RGB2GRAY))
        for name in ("astronaut", "coffee", "chelsea", "rocket")
    ]


def _ahfd(gray: np.ndarray, config: ahfd.AHFDConfig) -> Keypoints:
    f = ahfd.extract(gray, config)
    return {
        name: (f.xy[f.branch == branch], f.scale[f.branch == branch])
        for name, branch in (("ahfd corners", CORNER), ("ahfd blobs", BLOB))
    }


def _sift(gray: np.ndarray) -> Keypoints:
    kps = cv2.SIFT_create().detect(gray, None)
    xy = np.float32([k.pt for k in kps]).reshape(-1, 2)
    return {"sift": (xy, np.float32([k.size for k in kps]))}


def followed(
    before: tuple[np.ndarray, np.ndarray], after: tuple[np.ndarray, np.ndarray], shift: float
) -> tuple[int, np.ndarray]:
    """(keypoints before, displacements (K, 2) of those found again after the shift)."""
    (xy0, s0), (xy1, s1) = before, after
    if not len(xy0) or not len(xy1):
        return len(xy0), np.zeros((0, 2))
    d, j = cKDTree(xy1 - shift).query(xy0)
    same = (d < 1.0) & (np.abs(np.log(s0 / s1[j])) < np.log(1.1))
    return len(xy0), xy1[j[same]] - xy0[same]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("images", nargs="*")
    ap.add_argument("--shifts", default="0.25,0.5")
    ap.add_argument("--registration", action="store_true", help="AHFD with RegisterConfig().features")
    args = ap.parse_args()
    config = RegisterConfig().features if args.registration else ahfd.AHFDConfig()
    shifts = [float(s) for s in args.shifts.split(",")]
    counts: dict[tuple[str, float], int] = {}
    found: dict[tuple[str, float], list[np.ndarray]] = {}
    images = _images(args.images)
    for _, gray in images:
        h, w = gray.shape
        plain = {**_ahfd(gray, config), **_sift(gray)}
        for s in shifts:
            shift = np.float64([[1, 0, s], [0, 1, s]])
            moved = cv2.warpAffine(
                gray, shift, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )
            after = {**_ahfd(moved, config), **_sift(moved)}
            for method in plain:
                n, disp = followed(plain[method], after[method], s)
                counts[method, s] = counts.get((method, s), 0) + n
                found.setdefault((method, s), []).append(disp)
    print(f"{len(images)} images; AHFD settings: {'registration' if args.registration else 'default'}")
    print(
        "| method | shift (px) | keypoints | found again | mean displacement x, y (px) | median error (px) |"
    )
    print("|---|---|---|---|---|---|")
    for (method, s), n in counts.items():
        disp = np.concatenate(found[method, s])
        err = np.linalg.norm(disp - s, axis=1)
        print(
            f"| {method} | {s:g} | {n} | {len(disp) / max(n, 1):.3f} | "
            f"{disp[:, 0].mean():.3f}, {disp[:, 1].mean():.3f} | {np.median(err):.3f} |"
        )


if __name__ == "__main__":
    main()
