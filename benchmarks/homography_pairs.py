"""Issue 2's protocol on a manifest of homography pairs, every method in one run.

Protocol: detect+describe both images, ratio test 0.8 with the method's norm,
``cv2.findHomography`` RANSAC 3 px with 10000 iterations; a pair is correct
when the mean error of the 4 warped image corners against the ground truth is
<= 3 px. Also reports the share of pairs correct at 1 and 5 px, the
localisation error of the correct matches (the distance between ``H_true(x1)``
and ``x2`` for RANSAC inliers within 3 px of the truth: median over all such
matches of the method, and for AHFD per branch of the image-1 keypoint),
repeatability and matching accuracy at 3 px and the keypoints per image.
``--rev REV`` adds ``ahfd@REV``, the ``ahfd`` package of an earlier commit, to
the same run (before/after in one process).

``--views`` measures instead what ``ahfd match`` does (:func:`pair.run.run_pair`: AHFD, the
adaptive ratio test, MAGSAC and the verification) with and without the view-synthesis retry
(:mod:`ahfd.views`), both in one process, interleaved per pair in alternating order, ``--repeat``
times: the corner error of each, whether the retry ran and which views verified, and the time
ratio with/without per pair (pairs verified at once run the same code both ways, so their
ratio is the machine's noise).

    python benchmarks/homography_pairs.py [--manifest PATH] [--methods ahfd,sift,...] [--rev REV]
        [--repeat N] [--json OUT]
    python benchmarks/homography_pairs.py --views [--repeat N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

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


def timed(det, img, repeat):
    """Keypoints, descriptors and the median time of ``repeat`` detect+describe calls."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        k, d = det.detectAndCompute(img, None)
        times.append(time.perf_counter() - t)
    return k, d, float(np.median(times))


def run_method(det, img1, img2, repeat=1):
    k1, d1, t1 = timed(det, img1, repeat)
    k2, d2, t2 = timed(det, img2, repeat)
    xy1 = np.asarray(cv2.KeyPoint_convert(list(k1)), np.float32).reshape(-1, 2)
    xy2 = np.asarray(cv2.KeyPoint_convert(list(k2)), np.float32).reshape(-1, 2)
    branch1 = np.array([k.class_id for k in k1], np.int64)
    return xy1, d1, xy2, d2, (t1, t2), branch1


def shuffled_errors(src, dst, h_true, shape, shuffles):
    """Corner errors of RANSAC on ``shuffles`` random orders of the same matches.

    RANSAC's result moves with the order of its input (OpenCV seeds it the same
    way each call), so one run of a pair can flip at a threshold by chance: the
    share over several orders is the expected share.
    """
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(shuffles):
        order = rng.permutation(len(src))
        h_est, _ = cv2.findHomography(src[order], dst[order], cv2.RANSAC, 3.0, maxIters=10000)
        errors.append(corner_error(h_est, h_true, shape) if h_est is not None else float("inf"))
    return errors


def evaluate(name, det, entry, root, repeat=1, shuffles=0):
    img1 = cv2.imread(str(root / entry["image1"]), cv2.IMREAD_COLOR)
    img2 = cv2.imread(str(root / entry["image2"]), cv2.IMREAD_COLOR)
    h_true = np.array(entry["H_1to2"], np.float64)
    xy1, d1, xy2, d2, times, branch1 = run_method(det, img1, img2, repeat)
    good = []
    if d1 is not None and d2 is not None and len(d1) >= 2 and len(d2) >= 2:
        knn = cv2.BFMatcher(det.defaultNorm()).knnMatch(d1, d2, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    err, inliers = float("inf"), 0
    src = np.float32([xy1[g.queryIdx] for g in good]).reshape(-1, 2)
    dst = np.float32([xy2[g.trainIdx] for g in good]).reshape(-1, 2)
    src_branch = np.array([branch1[g.queryIdx] for g in good], np.int64)
    truth = np.linalg.norm(project(src, h_true) - dst, axis=1) if len(good) else np.zeros(0)
    inlier = np.zeros(len(good), bool)
    if len(good) >= 4:
        h_est, inl = cv2.findHomography(src, dst, cv2.RANSAC, 3.0, maxIters=10000)
        if h_est is not None:
            err = corner_error(h_est, h_true, img1.shape[:2])
            inliers = int(inl.sum())
            inlier = inl.ravel().astype(bool)
    shuffled = shuffled_errors(src, dst, h_true, img1.shape[:2], shuffles) if len(good) >= 4 else []
    shuffled += [float("inf")] * (shuffles - len(shuffled))
    correct_matches = int(np.count_nonzero(truth <= 3.0))
    # Localisation: RANSAC inliers that are correct matches (within 3 px of the truth).
    located = inlier & (truth <= 3.0)
    return {
        "method": name,
        "pair": entry["name"],
        "kind": entry["kind"],
        "keypoints": [len(xy1), len(xy2)],
        "matches": len(good),
        "inliers": inliers,
        "corner_error_px": err,
        "correct": bool(err <= 3.0),
        "corner_error_shuffled_px": shuffled,
        "localisation_px": truth[located].tolist(),
        "localisation_branch": src_branch[located].tolist(),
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
    ap.add_argument("--rev", help="also run the ahfd package of this git revision, as ahfd@REV")
    ap.add_argument("--repeat", type=int, default=1, help="time each detect+describe N times (median)")
    ap.add_argument(
        "--shuffles",
        type=int,
        default=0,
        help="also RANSAC on N random orders of the matches (expected shares)",
    )
    ap.add_argument(
        "--views",
        action="store_true",
        help="ahfd match's path with and without the view-synthesis retry (interleaved, --repeat times)",
    )
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args(argv)
    if not args.manifest.exists():
        sys.exit(f"manifest {args.manifest} not found; pass --manifest PATH")
    entries = json.loads(args.manifest.read_text())
    root = args.manifest.parent
    if args.views:
        view_rows = run_views(entries, root, args.repeat)
        summarise_views(view_rows, args.manifest)
        if args.json:
            args.json.write_text(json.dumps(view_rows, indent=1))
        return
    names = args.methods.split(",") + register_variants(args.ahfd or [])
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        sys.exit(f"unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    with tempfile.TemporaryDirectory() as tmp:
        if args.rev:
            from speed_vs_commit import old_package  # imports this module: not at the top

            old = old_package(args.rev, Path(tmp))
            METHODS[f"ahfd@{args.rev}"] = old.AHFD
            names.insert(1, f"ahfd@{args.rev}")
        rows = run_all(names, entries, root, args.repeat, args.verbose, args.shuffles)
    summarise(names, entries, rows, args.manifest)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


def run_all(names, entries, root, repeat, verbose, shuffles=0):
    dets = {n: METHODS[n]() for n in names}
    warm = cv2.imread(str(root / entries[0]["image1"]), cv2.IMREAD_COLOR)
    for det in dets.values():  # compiled kernels, pools and first allocations before timing
        det.detectAndCompute(warm, None)
    rows = []
    # Interleave methods per pair (alternating order) so that machine noise hits all methods alike.
    for i, entry in enumerate(entries):
        for n in names if i % 2 == 0 else names[::-1]:
            r = evaluate(n, dets[n], entry, root, repeat, shuffles)
            rows.append(r)
            if verbose:
                print(
                    f"{n:14s} {r['pair']:26s} kp {r['keypoints']} m {r['matches']:5d} "
                    f"err {r['corner_error_px']:8.2f} acc {r['matching_accuracy']:.2f} "
                    f"rep {r['repeatability']:.2f}"
                )
    return rows


def summarise(names, entries, rows, manifest):
    print(f"\n{len(entries)} pairs from {manifest}")
    print(
        f"{'method':16s} {'correct':>9s} {'@1px':>5s} {'@3px':>5s} {'@5px':>5s} {'loc med':>7s} "
        f"{'median s/img':>12s} {'kp/img':>7s} {'rep@3px':>8s} {'acc@3px':>8s}"
    )
    for n in names:
        rs = [r for r in rows if r["method"] == n]
        ok = sum(r["correct"] for r in rs)
        err = np.array([r["corner_error_px"] for r in rs])
        loc = np.concatenate([r["localisation_px"] for r in rs] + [np.zeros(0)])
        t = float(np.median([x for r in rs for x in r["time_per_image_s"]]))
        shares = [np.mean(err <= px) for px in (1.0, 3.0, 5.0)]
        print(
            f"{n:16s} {ok:4d}/{len(rs):<4d} {shares[0]:5.2f} {shares[1]:5.2f} {shares[2]:5.2f} "
            f"{np.median(loc) if loc.size else float('nan'):7.3f} {t:12.4f} "
            f"{np.mean([np.mean(r['keypoints']) for r in rs]):7.0f} "
            f"{np.mean([r['repeatability'] for r in rs]):8.3f} "
            f"{np.mean([r['matching_accuracy'] for r in rs]):8.3f}"
        )
    if rows and rows[0]["corner_error_shuffled_px"]:
        k = len(rows[0]["corner_error_shuffled_px"])
        print(f"expected share correct over {k} orders of the matches: @1px @3px @5px (mean corner error)")
        for n in names:
            e = np.array([r["corner_error_shuffled_px"] for r in rows if r["method"] == n])
            print(f"  {n:16s} " + " ".join(f"{np.mean(e <= px):5.3f}" for px in (1.0, 3.0, 5.0)))
    print("localisation of correct inlier matches (px), median [quartiles] (n)")
    for n in names:
        rs = [r for r in rows if r["method"] == n]
        loc = np.concatenate([r["localisation_px"] for r in rs] + [np.zeros(0)])
        br = np.concatenate([r["localisation_branch"] for r in rs] + [np.zeros(0, np.int64)])
        parts = [("all", loc)]
        if n != "sift" and n != "orb":
            parts += [("corners", loc[br == ahfd.types.CORNER]), ("blobs", loc[br == ahfd.types.BLOB])]
        cells = [
            f"{label} {np.median(v):.3f} [{np.quantile(v, 0.25):.3f}, {np.quantile(v, 0.75):.3f}] ({v.size})"
            for label, v in parts
            if v.size
        ]
        print(f"  {n:16s} " + "; ".join(cells))
    if "sift" in names:
        ts = np.array([x for r in rows if r["method"] == "sift" for x in r["time_per_image_s"]])
        for n in names:
            t = np.array([x for r in rows if r["method"] == n for x in r["time_per_image_s"]])
            print(
                f"time ratio {n} / sift: {np.median(t) / np.median(ts):.2f} "
                f"(median of per-image ratios {np.median(t / ts):.2f})"
            )


def run_views(entries, root, repeat):
    """Each pair through ``run_pair`` without and with view synthesis, ``repeat`` times each."""
    from ahfd.views import ViewConfig
    from pair.run import run_pair
    from pair.views import views_payload

    modes = {"plain": None, "views": ViewConfig()}
    run_pair((root / entries[0]["image1"], root / entries[0]["image2"]), views=None)  # warm-up
    rows = []
    for i, entry in enumerate(entries):
        paths = (root / entry["image1"], root / entry["image2"])
        h_true = np.array(entry["H_1to2"], np.float64)
        row = {"pair": entry["name"], "kind": entry["kind"]}
        times = {m: [] for m in modes}
        for r in range(repeat):
            order = list(modes) if (i + r) % 2 == 0 else list(modes)[::-1]
            for mode in order:
                t = time.perf_counter()
                result = run_pair(paths, views=modes[mode])
                times[mode].append(time.perf_counter() - t)
                err = corner_error(result.fit.H, h_true, result.images[0].shape[:2])
                row[mode] = {
                    "corner_error_px": err,
                    "verified": bool(result.fit.verified),
                    "inliers": int(result.fit.inliers.sum()),
                    "matches": len(result.matches),
                    "views": views_payload(result.views),
                }
        for mode in modes:
            row[mode]["seconds"] = times[mode]
            row[mode]["median_s"] = float(np.median(times[mode]))
        row["ratio"] = row["views"]["median_s"] / row["plain"]["median_s"]
        # The fastest of the repeats is the least disturbed by the machine's other load.
        row["ratio_min"] = min(times["views"]) / min(times["plain"])
        rows.append(row)
        v = row["views"]["views"]
        used = f"views {v['step']} {v['view1']} {v['view2']} in {v['seconds']} s" if v["used"] else ""
        print(
            f"{entry['name']:26s} plain {row['plain']['corner_error_px']:9.2f} px "
            f"views {row['views']['corner_error_px']:9.2f} px  time ratio {row['ratio']:.3f} {used}",
            flush=True,
        )
    return rows


def summarise_views(rows, manifest):
    print(f"\n{len(rows)} pairs from {manifest}: ahfd match's path without / with view synthesis")
    for px in (3.0, 5.0):
        counts = [sum(r[m]["corner_error_px"] <= px for r in rows) for m in ("plain", "views")]
        print(f"correct @{px:g} px: {counts[0]}/{len(rows)} without, {counts[1]}/{len(rows)} with")
    worse = [r["pair"] for r in rows if r["plain"]["corner_error_px"] <= 3 < r["views"]["corner_error_px"]]
    print(f"correct without, wrong with (@3 px): {worse or 'none'}")
    easy = [r for r in rows if not r["views"]["views"]["used"]]
    ratios = np.array([r["ratio"] for r in easy])
    if easy:
        total = sum(r["views"]["median_s"] for r in easy) / sum(r["plain"]["median_s"] for r in easy)
        fastest = np.array([r["ratio_min"] for r in easy])
        print(
            f"{len(easy)} pairs where no retry ran: time with/without (medians of the repeats) "
            f"median {np.median(ratios):.3f}, range {ratios.min():.3f}..{ratios.max():.3f}, "
            f"total {total:.3f}; "
            f"(fastest of the repeats) median {np.median(fastest):.3f}, "
            f"range {fastest.min():.3f}..{fastest.max():.3f}"
        )
    for r in rows:
        v = r["views"]["views"]
        if v["used"]:
            print(
                f"  retried {r['pair']:24s} {'verified' if v['verified'] else 'not verified'} in step "
                f"{v['step']} views {v['view1']} {v['view2']}, {v['tried']} view pairs, "
                f"retry {v['seconds']} s; "
                f"pair {r['plain']['median_s']:.2f} s -> {r['views']['median_s']:.2f} s, "
                f"error {r['plain']['corner_error_px']:.2f} -> {r['views']['corner_error_px']:.2f} px"
            )


if __name__ == "__main__":
    main()
