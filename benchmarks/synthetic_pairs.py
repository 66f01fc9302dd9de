"""A tuning set independent of the evaluation pairs: random homographies on skimage.data photos.

Design decisions for AHFD are made on these pairs, and the public homography
pairs only validate them (see DEVELOPERS.md: no result tuned to the
evaluation pairs). Each pair warps a photo by a random rotation (+-60 deg),
scale (0.6-1.5), perspective and photometric change (gain, gamma, noise,
blur), seeded, so every run sees the same pairs.

    python benchmarks/synthetic_pairs.py [--pairs 40] [--methods ahfd,sift] [--ahfd label:key=value,...]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import skimage.data

sys.path.insert(0, str(Path(__file__).resolve().parent))
from homography_pairs import METHODS, register_variants

from bench.metrics import corner_error
from bench.transforms import TUNING_IMAGES, to_gray_u8

#: The tuning photographs (the benchmark's default evaluation leaves them out).
SOURCES = TUNING_IMAGES


def _gray(name: str) -> np.ndarray:
    return to_gray_u8(getattr(skimage.data, name)(), rgb=True)


def random_pair(rng: np.random.Generator, img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(image1, image2, H_1to2) for one random viewpoint and photometric change."""
    h, w = img.shape
    c = np.array([[1, 0, -w / 2], [0, 1, -h / 2], [0, 0, 1]], float)
    angle = np.radians(rng.uniform(-60, 60))
    scale = np.exp(rng.uniform(np.log(0.6), np.log(1.5)))
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    persp = np.eye(3)
    persp[2, :2] = rng.uniform(-4e-4, 4e-4, 2)
    hmat = np.linalg.inv(c) @ persp @ np.diag([scale, scale, 1]) @ rot @ c
    hmat /= hmat[2, 2]
    warped = cv2.warpPerspective(img, hmat, (w, h), flags=cv2.INTER_LINEAR).astype(np.float32) / 255
    gain, gamma = rng.uniform(0.6, 1.4), np.exp(rng.uniform(-0.5, 0.5))
    warped = np.clip(gain * warped, 0, 1) ** gamma
    blur = rng.uniform(0, 1.5)
    if blur > 0.3:
        warped = cv2.GaussianBlur(warped, (0, 0), blur)
    warped = warped + rng.normal(0, rng.uniform(0, 0.03), warped.shape)
    return img, np.clip(warped * 255, 0, 255).astype(np.uint8), hmat


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=36)
    ap.add_argument("--seed", type=int, default=20261212)
    ap.add_argument("--methods", default="ahfd,sift")
    ap.add_argument("--ahfd", action="append", help="extra AHFD variant, e.g. nocorner:corners=none")
    args = ap.parse_args(argv)
    names = args.methods.split(",") + register_variants(args.ahfd or [])
    rng = np.random.default_rng(args.seed)
    sources = [_gray(s) for s in SOURCES]
    pairs = [random_pair(rng, sources[i % len(sources)]) for i in range(args.pairs)]
    dets = {n: METHODS[n]() for n in names}
    errs = {n: [] for n in names}
    times = {n: [] for n in names}
    for img1, img2, hmat in pairs:
        for n in names:
            det = dets[n]
            t0 = time.perf_counter()
            k1, d1 = det.detectAndCompute(img1, None)
            k2, d2 = det.detectAndCompute(img2, None)
            times[n].append((time.perf_counter() - t0) / 2)
            err = float("inf")
            if d1 is not None and d2 is not None and len(k1) >= 2 and len(k2) >= 2:
                knn = cv2.BFMatcher(det.defaultNorm()).knnMatch(d1, d2, k=2)
                good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
                if len(good) >= 4:
                    src = np.float32([k1[g.queryIdx].pt for g in good])
                    dst = np.float32([k2[g.trainIdx].pt for g in good])
                    h_est, _ = cv2.findHomography(src, dst, cv2.RANSAC, 3.0, maxIters=10000)
                    if h_est is not None:
                        err = corner_error(h_est, hmat, img1.shape)
            errs[n].append(err)
    print(f"{len(pairs)} synthetic pairs, seed {args.seed}")
    print(f"{'method':14s} {'@1px':>5s} {'@3px':>5s} {'@5px':>5s} {'median err':>10s} {'s/img':>7s}")
    for n in names:
        e = np.array(errs[n])
        print(
            f"{n:14s} {np.mean(e <= 1):5.2f} {np.mean(e <= 3):5.2f} {np.mean(e <= 5):5.2f} "
            f"{np.median(e):10.2f} {np.median(times[n]):7.4f}"
        )
    print(json.dumps({n: [round(x, 2) for x in errs[n]] for n in names}), file=sys.stderr)


if __name__ == "__main__":
    main()
