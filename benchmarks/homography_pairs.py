"""Issue 2's protocol on a manifest of homography pairs, every method in one run.

Protocol: detect+describe both images, ratio test 0.8 with the method's norm,
``cv2.findHomography`` RANSAC 3 px with 10000 iterations; a pair is correct
when the mean error of the 4 warped image corners against the ground truth is
<= 3 px. Also reports repeatability and matching accuracy at 3 px and the
keypoints per image.

    python benchmarks/homography_pairs.py [--manifest PATH] [--methods ahfd,sift,...] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ahfd  # noqa: E402
from bench.metrics import corner_error  # noqa: E402

DEFAULT_MANIFEST = ROOT.parent / "shared" / "data" / "homography" / "pairs.json"

METHODS = {
    "ahfd": lambda: ahfd.AHFD(),
    "ahfd-binary": lambda: ahfd.AHFD(descriptor="binary"),
    "sift": lambda: cv2.SIFT_create(),
    "surf(project)": lambda: ahfd.SURF(),
    "orb": lambda: cv2.ORB_create(5000),
}


def register_variants(specs: list[str]) -> list[str]:
    """Register AHFD variants given as ``label:key=value,key=value`` (for ablations); return labels."""
    labels = []
    for spec in specs:
        label, _, opts = spec.partition(":")
        kw = {}
        for item in filter(None, opts.split(",")):
            k, _, v = item.partition("=")
            try:
                kw[k] = json.loads(v)
            except json.JSONDecodeError:
                kw[k] = v
        METHODS[label] = lambda kw=kw: ahfd.AHFD(**kw)
        labels.append(label)
    return labels


def project(xy: np.ndarray, h: np.ndarray) -> np.ndarray:
    if len(xy) == 0:
        return xy.reshape(0, 2)
    return cv2.perspectiveTransform(xy.reshape(-1, 1, 2).astype(np.float64), h).reshape(-1, 2)


def repeatability(xy1, xy2, h, shape1, shape2, px=3.0):
    """Repeatability at ``px``: mutual nearest keypoint pairs within px (after projecting
    image 1 into image 2), over the smaller of the two common-area counts. At most 1."""
    from scipy.spatial import cKDTree

    p = project(xy1, h)
    in1 = (p[:, 0] >= 0) & (p[:, 0] < shape2[1]) & (p[:, 1] >= 0) & (p[:, 1] < shape2[0])
    q = project(xy2, np.linalg.inv(h))
    in2 = (q[:, 0] >= 0) & (q[:, 0] < shape1[1]) & (q[:, 1] >= 0) & (q[:, 1] < shape1[0])
    a, b = p[in1], xy2[in2]
    if len(a) == 0 or len(b) == 0:
        return 0.0
    d12, j = cKDTree(b).query(a, k=1)
    _, i = cKDTree(a).query(b, k=1)
    mutual = (i[j] == np.arange(len(a))) & (d12 <= px)
    return float(np.count_nonzero(mutual) / min(len(a), len(b)))


def run_method(det, img1, img2):
    t0 = time.perf_counter()
    k1, d1 = det.detectAndCompute(img1, None)
    t1 = time.perf_counter()
    k2, d2 = det.detectAndCompute(img2, None)
    t2 = time.perf_counter()
    xy1 = np.asarray(cv2.KeyPoint_convert(list(k1)), np.float32).reshape(-1, 2)
    xy2 = np.asarray(cv2.KeyPoint_convert(list(k2)), np.float32).reshape(-1, 2)
    return xy1, d1, xy2, d2, (t1 - t0, t2 - t1)


def evaluate(name, det, entry, root):
    img1 = cv2.imread(str(root / entry["image1"]), cv2.IMREAD_COLOR)
    img2 = cv2.imread(str(root / entry["image2"]), cv2.IMREAD_COLOR)
    h_true = np.array(entry["H_1to2"], np.float64)
    xy1, d1, xy2, d2, times = run_method(det, img1, img2)
    good = []
    if d1 is not None and d2 is not None and len(d1) >= 2 and len(d2) >= 2:
        knn = cv2.BFMatcher(det.defaultNorm()).knnMatch(d1, d2, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    err, inliers = float("inf"), 0
    src = np.float32([xy1[g.queryIdx] for g in good]).reshape(-1, 2)
    dst = np.float32([xy2[g.trainIdx] for g in good]).reshape(-1, 2)
    if len(good) >= 4:
        h_est, inl = cv2.findHomography(src, dst, cv2.RANSAC, 3.0, maxIters=10000)
        if h_est is not None:
            err = corner_error(h_est, h_true, img1.shape[:2])
            inliers = int(inl.sum())
    correct_matches = 0
    if len(good):
        correct_matches = int(np.count_nonzero(np.linalg.norm(project(src, h_true) - dst, axis=1) <= 3.0))
    return {
        "method": name,
        "pair": entry["name"],
        "kind": entry["kind"],
        "keypoints": [len(xy1), len(xy2)],
        "matches": len(good),
        "inliers": inliers,
        "corner_error_px": err,
        "correct": bool(err <= 3.0),
        "matching_accuracy": correct_matches / len(good) if good else 0.0,
        "repeatability": repeatability(xy1, xy2, h_true, img1.shape[:2], img2.shape[:2]),
        "time_per_image_s": list(times),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--manifest", type=Path, default=DEFAULT_MANIFEST)
    ap.add_argument("--methods", default="ahfd,sift")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--ahfd", action="append", help="extra AHFD variant, e.g. nocorner:corners=none")
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args(argv)
    if not args.manifest.exists():
        sys.exit(f"manifest {args.manifest} not found; pass --manifest PATH")
    entries = json.loads(args.manifest.read_text())
    root = args.manifest.parent
    names = args.methods.split(",") + register_variants(args.ahfd or [])
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        sys.exit(f"unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    dets = {n: METHODS[n]() for n in names}
    rows = []
    # Interleave methods per pair so that machine noise hits all methods alike.
    for entry in entries:
        for n in names:
            r = evaluate(n, dets[n], entry, root)
            rows.append(r)
            if args.verbose:
                print(
                    f"{n:14s} {r['pair']:26s} kp {r['keypoints']} m {r['matches']:5d} "
                    f"err {r['corner_error_px']:8.2f} acc {r['matching_accuracy']:.2f} "
                    f"rep {r['repeatability']:.2f}"
                )
    print(f"\n{len(entries)} pairs from {args.manifest}")
    print(
        f"{'method':14s} {'correct':>9s} {'share':>6s} {'median s/img':>12s} {'kp/img':>7s} "
        f"{'rep@3px':>8s} {'acc@3px':>8s}"
    )
    base = None
    for n in names:
        rs = [r for r in rows if r["method"] == n]
        ok = sum(r["correct"] for r in rs)
        t = float(np.median([x for r in rs for x in r["time_per_image_s"]]))
        base = base or t
        print(
            f"{n:14s} {ok:4d}/{len(rs):<4d} {ok / len(rs):6.2f} {t:12.4f} "
            f"{np.mean([np.mean(r['keypoints']) for r in rs]):7.0f} "
            f"{np.mean([r['repeatability'] for r in rs]):8.3f} "
            f"{np.mean([r['matching_accuracy'] for r in rs]):8.3f}"
        )
    if "sift" in names:
        ts = float(np.median([x for r in rows if r["method"] == "sift" for x in r["time_per_image_s"]]))
        for n in names:
            t = float(np.median([x for r in rows if r["method"] == n for x in r["time_per_image_s"]]))
            print(f"time ratio {n} / sift: {t / ts:.2f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
