"""AHFD's extraction time now against an earlier commit's, and SIFT's, in one process.

The machine's load moves absolute times by 15 % or more between runs, so a
speed change is measured here as a ratio within one run: the ``ahfd`` package
of ``REV`` is extracted (``git archive``) into a temporary directory under
another name, and each image is processed by the current code, the old code
and OpenCV SIFT in turn, ``--repeat`` times in alternating order. The report
gives each method's median (best of the repeats per image) and the median of
the per-image ratio new / old.

    python benchmarks/speed_vs_commit.py REV [--repeat 3] [--threads N] [IMAGE_OR_FOLDER ...]

Without images it uses those of ../shared/data/homography/pairs.json (else a few
skimage.data photographs), as ``speed.py`` does.
"""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from speed import default_images, load  # noqa: E402

import ahfd  # noqa: E402


def old_package(rev: str, into: Path) -> object:
    """Import ``ahfd`` as it was at ``rev`` (it imports itself only relatively)."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "ahfd"], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    name = "ahfd_" + "".join(c if c.isalnum() else "_" for c in rev)
    (into / "ahfd").rename(into / name)
    sys.path.insert(0, str(into))
    return importlib.import_module(name)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rev", help="git revision to compare with, e.g. HEAD~3 or a commit hash")
    ap.add_argument("images", nargs="*")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, help="cv2.setNumThreads for every method")
    args = ap.parse_args(argv)
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    images = load(args.images) if args.images else default_images()
    with tempfile.TemporaryDirectory() as tmp:
        try:
            old = old_package(args.rev, Path(tmp))
        except subprocess.CalledProcessError as exc:
            sys.exit(f"cannot extract ahfd at {args.rev!r}: {exc.stderr.decode().strip()}")
        sift = cv2.SIFT_create()
        methods = {
            "now": ahfd.extract,
            args.rev: old.extract,
            "sift": lambda img: sift.detectAndCompute(img, None),
        }
        for fn in methods.values():  # warm up (imports, pools, first allocations)
            fn(images[0][1])
        best: dict[str, list[float]] = {k: [] for k in methods}
        for _, img in images:
            runs: dict[str, list[float]] = {k: [] for k in methods}
            for r in range(args.repeat):
                for k in list(methods) if r % 2 == 0 else list(methods)[::-1]:
                    t = time.perf_counter()
                    methods[k](img)
                    runs[k].append(time.perf_counter() - t)
            for k in methods:
                best[k].append(min(runs[k]))
    times = {k: np.array(v) for k, v in best.items()}
    sift_median = float(np.median(times["sift"]))
    print(f"{len(images)} images, best of {args.repeat} per image, cv2 threads {cv2.getNumThreads()}")
    for k, t in times.items():
        print(f"{k:>12s}: median {np.median(t) * 1e3:7.1f} ms, {np.median(t) / sift_median:.3f} x SIFT")
    print(f"now / {args.rev}, median of the per-image ratio: {np.median(times['now'] / times[args.rev]):.3f}")


if __name__ == "__main__":
    main()
