"""Registration on ``registration/pairs.json`` beside OpenCV SIFT + RANSAC, in one run.

Success (issue 5): median TRE <= 5 px for retina and remote sensing, median rTRE <= 1.5 %
for histology. Prints one row per pair and a table per kind; ``--json`` keeps every row.

    python benchmarks/registration_pairs.py [--manifest PATH] [--only retina] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import register
from infra.io import read_image
from register.io import read_points
from register.metrics import tre

DEFAULT = Path(__file__).resolve().parents[2] / "shared/data/registration/pairs.json"


def success(kind: str, median: float, rtre: float) -> bool:
    """The issue's criterion: rTRE for histology, TRE in pixels for the rest."""
    return bool(rtre <= 0.015) if kind.startswith("histology") else bool(median <= 5.0)


def sift_ransac(fixed: np.ndarray, moving: np.ndarray) -> np.ndarray | None:
    """OpenCV SIFT, ratio 0.8, RANSAC homography (5 px): the anchor of the issue."""
    sift = cv2.SIFT_create()
    gray = [cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) if im.ndim == 3 else im for im in (fixed, moving)]
    gray = [cv2.normalize(g, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8) for g in gray]
    kf, df = sift.detectAndCompute(gray[0], None)
    km, dm = sift.detectAndCompute(gray[1], None)
    if df is None or dm is None or len(kf) < 2 or len(km) < 2:
        return None
    good = [
        m[0]
        for m in cv2.BFMatcher().knnMatch(dm, df, k=2)
        if len(m) == 2 and m[0].distance < 0.8 * m[1].distance
    ]
    if len(good) < 4:
        return None
    src = np.float32([km[m.queryIdx].pt for m in good])
    dst = np.float32([kf[m.trainIdx].pt for m in good])
    h, _ = cv2.findHomography(src, dst, cv2.RANSAC, 5.0)
    return h


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--manifest", type=Path, default=DEFAULT)
    ap.add_argument("--only", default="", help="Run pairs whose name starts with this.")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-sift", action="store_true")
    args = ap.parse_args()
    root = args.manifest.parent
    rows = []
    for p in json.loads(args.manifest.read_text()):
        if not p["name"].startswith(args.only):
            continue
        fixed, moving = read_image(root / p["fixed"]), read_image(root / p["moving"])
        pts = (read_points(root / p["points_fixed"]), read_points(root / p["points_moving"]))
        t = time.perf_counter()
        r = register.register(fixed, moving, points=pts)
        t_ours = time.perf_counter() - t
        row = {
            "name": p["name"],
            "kind": p["kind"],
            "status": r.status,
            "model": r.model,
            "hypothesis": r.hypothesis,
            "inliers": r.inliers,
            "local": r.local_warp is not None,
            "tre": r.tre.median,
            "rtre": r.tre.rtre,
            "time": t_ours,
        }
        if not args.no_sift:
            t = time.perf_counter()
            h = sift_ransac(fixed, moving)
            row["sift_time"] = time.perf_counter() - t
            e = tre(h, *pts, fixed.shape[:2]) if h is not None else None
            row["sift_tre"] = e.median if e else float("inf")
            row["sift_rtre"] = e.rtre if e else float("inf")
        rows.append(row)
        ok = success(p["kind"], row["tre"], row["rtre"])
        print(
            f"{p['name']:24s} {r.status:15s} {r.model:11s}{'+tps' if row['local'] else '    '} "
            f"{r.hypothesis:9s} inl {r.inliers:5d} "
            f"TRE {row['tre']:8.2f} rTRE {100 * row['rtre']:6.2f}% {'OK ' if ok else 'bad'} {t_ours:5.2f}s"
            + (f" | SIFT TRE {row['sift_tre']:8.2f} {row['sift_time']:5.2f}s" if "sift_tre" in row else ""),
            flush=True,
        )
    print(
        "\n| kind | pairs | ours: success | ours: median TRE (px) | ours: median time (s) "
        "| SIFT+RANSAC: success | SIFT: median TRE (px) | SIFT: median time (s) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for kind in sorted({r["kind"] for r in rows}):
        rs = [r for r in rows if r["kind"] == kind]
        ours = sum(success(kind, r["tre"], r["rtre"]) for r in rs)
        line = (
            f"| {kind} | {len(rs)} | {ours} ({100 * ours / len(rs):.0f}%) "
            f"| {np.median([r['tre'] for r in rs]):.2f} "
            f"| {np.median([r['time'] for r in rs]):.2f} |"
        )
        if "sift_tre" in rs[0]:
            s = sum(success(kind, r["sift_tre"], r["sift_rtre"]) for r in rs)
            line += (
                f" {s} ({100 * s / len(rs):.0f}%) | {np.median([r['sift_tre'] for r in rs]):.2f} "
                f"| {np.median([r['sift_time'] for r in rs]):.2f} |"
            )
        print(line)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
