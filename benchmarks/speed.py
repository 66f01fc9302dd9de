"""Detect+describe time of AHFD beside SIFT and ORB, on the same images, in one run.

Each image is processed by every method in turn, several times, so that the
machine's noise hits all methods alike; the report gives the median time per
image for each method and its ratio to SIFT (and the minimum, less noisy).

    python benchmarks/speed.py [IMAGE_OR_FOLDER ...] [--repeat 3] [--methods ahfd,ahfd-binary,sift,orb]
                               [--threads N]

``--threads N`` sets ``cv2.setNumThreads(N)`` for every method (AHFD's pool follows it);
``--threads 1`` compares the work each method does, without its parallel scaling.

Without arguments it uses the images of ../shared/data/homography/pairs.json
when present, else a few skimage.data photographs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from homography_pairs import DEFAULT_MANIFEST, METHODS

EXTENSIONS = {".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".tif", ".tiff", ".bmp"}


def default_images() -> list[tuple[str, np.ndarray]]:
    if DEFAULT_MANIFEST.exists():
        root = DEFAULT_MANIFEST.parent
        paths = sorted(
            {root / e[k] for e in json.loads(DEFAULT_MANIFEST.read_text()) for k in ("image1", "image2")}
        )
        return [(str(p.relative_to(root)), cv2.imread(str(p), cv2.IMREAD_COLOR)) for p in paths]
    import skimage.data

    names = ("astronaut", "coffee", "chelsea", "rocket", "camera")
    return [(n, np.ascontiguousarray(getattr(skimage.data, n)()[..., ::-1])) for n in names]


def load(args: list[str]) -> list[tuple[str, np.ndarray]]:
    paths: list[Path] = []
    for a in args:
        p = Path(a)
        paths += sorted(q for q in p.iterdir() if q.suffix.lower() in EXTENSIONS) if p.is_dir() else [p]
    images = []
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            sys.exit(f"{p}: not a readable image")
        images.append((str(p), img))
    return images


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("images", nargs="*")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", default="ahfd,ahfd-binary,sift,orb")
    ap.add_argument("--threads", type=int, help="cv2.setNumThreads for all methods (default: OpenCV's)")
    args = ap.parse_args(argv)
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    names = args.methods.split(",")
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        sys.exit(f"unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    images = load(args.images) if args.images else default_images()
    dets = {n: METHODS[n]() for n in names}
    for det in dets.values():  # warm up (imports, thread pools, first allocations)
        det.detectAndCompute(images[0][1], None)
    best = {n: [] for n in names}
    counts = {n: [] for n in names}
    for _, img in images:
        runs = {n: [] for n in names}
        for r in range(args.repeat):
            # Alternate the order so that no method always runs right after another one.
            for n in names if r % 2 == 0 else names[::-1]:
                t = time.perf_counter()
                kps, _ = dets[n].detectAndCompute(img, None)
                runs[n].append(time.perf_counter() - t)
                counts[n].append(len(kps))
        for n in names:
            best[n].append(min(runs[n]))  # the least disturbed of the repeats
    print(f"{len(images)} images, best of {args.repeat} per image, cv2 threads {cv2.getNumThreads()}")
    print(f"{'method':14s} {'median ms':>10s} {'mean ms':>9s} {'kp/img':>7s} {'ratio to sift':>14s}")
    sift = np.median(best["sift"]) if "sift" in best else None
    for n in names:
        med = float(np.median(best[n]))
        ratio = f"{med / sift:14.2f}" if sift else f"{'-':>14s}"
        print(f"{n:14s} {med * 1e3:10.1f} {np.mean(best[n]) * 1e3:9.1f} {np.mean(counts[n]):7.0f} {ratio}")
    if sift:
        per_image = np.array(best["ahfd"]) / np.array(best["sift"]) if "ahfd" in best else None
        if per_image is not None:
            worst = int(np.argmax(per_image))
            print(
                f"ahfd/sift per image: median {np.median(per_image):.2f}, "
                f"worst {per_image[worst]:.2f} ({images[worst][0]}: {best['ahfd'][worst] * 1e3:.1f} ms "
                f"against {best['sift'][worst] * 1e3:.1f} ms)"
            )


if __name__ == "__main__":
    main()
