"""Stitch the real sets of ``/work/shared/data/panorama/sets.json`` with this project and
with ``cv2.Stitcher`` in one run; print images used, times, time ratio and reprojection error.

Usage::

    python benchmarks/stitch_vs_opencv.py [--data DIR] [--previews out/stitch_previews] [--sets boat,barcode]
                                          [--repeat 3]
    python benchmarks/stitch_vs_opencv.py --large 12000 [--previews ...]

Each set is stitched in the mode its manifest gives (panorama or scans; cv2.Stitcher in
PANORAMA or SCANS mode), both at full compositing resolution, with the manifest's masks
(barcode). Downscaled previews (longest side 1200 px) of every result are written to the
previews folder. ``--repeat N`` stitches each set N times with each, alternating, and keeps
the fastest time of each (the machine is shared: timings are noisy, the ratio less so).

``--large SIDE`` instead writes two synthetic SIDE x SIDE/2 scans (JPEG, overlapping by a
quarter of their height) to a temporary folder and stitches them with both, each in its own
process, printing time, peak resident memory and the output size.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from infra.io import read_image  # noqa: E402
from stitch import StitchConfig, Stitcher, StitchError, to_bgr8  # noqa: E402

#: Where the sets live unless --data is given.
DATA = Path("/work/shared/data/panorama")
#: Longest side of a preview.
PREVIEW_SIDE = 1200


def preview(image: np.ndarray) -> np.ndarray:
    """``image`` scaled so that its longest side is at most :data:`PREVIEW_SIDE`."""
    scale = min(1.0, PREVIEW_SIDE / max(image.shape[:2]))
    return cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else image


def run_ours(paths: list[Path], masks: list[Path] | None, mode: str) -> tuple[np.ndarray | None, dict]:
    """Stitch with this project; the report as a dict (or the error)."""
    t0 = time.perf_counter()
    try:
        pano, report = Stitcher(StitchConfig(mode=mode)).stitch(paths, masks)
    except StitchError as exc:
        return None, {"used": 0, "time": time.perf_counter() - t0, "error": str(exc), "reproj": float("nan")}
    return pano, {
        "used": len(report.images_used),
        "time": time.perf_counter() - t0,
        "reproj": report.reprojection_error_px,
        "dropped": [d.image for d in report.images_dropped],
    }


def run_opencv(paths: list[Path], masks: list[Path] | None, mode: str) -> tuple[np.ndarray | None, dict]:
    """Stitch with ``cv2.Stitcher``; images used from ``component()``."""
    t0 = time.perf_counter()
    images = [to_bgr8(read_image(p)) for p in paths]
    stitcher = cv2.Stitcher.create(cv2.Stitcher_PANORAMA if mode == "panorama" else cv2.Stitcher_SCANS)
    if masks:
        status, pano = stitcher.stitch(images, [read_image(m) for m in masks])
    else:
        status, pano = stitcher.stitch(images)
    elapsed = time.perf_counter() - t0
    if status != cv2.Stitcher_OK:
        return None, {"used": 0, "time": elapsed, "error": f"status {status}", "reproj": float("nan")}
    used = len(stitcher.component())
    return pano, {"used": used, "time": elapsed, "reproj": float("nan")}


def texture(h: int, w: int) -> np.ndarray:
    """Deterministic grey blobs at four scales, as BGR."""
    rng = np.random.default_rng(0)
    out = np.zeros((h, w), np.float32)
    for cell in (211, 97, 23, 6):
        small = rng.random((h // cell + 2, w // cell + 2)).astype(np.float32)
        out += cv2.resize(small, None, fx=cell, fy=cell, interpolation=cv2.INTER_CUBIC)[:h, :w] * cell**0.5
    out = (out - out.min()) * (255.0 / (out.max() - out.min()))
    return cv2.cvtColor(out.astype(np.uint8), cv2.COLOR_GRAY2BGR)


#: Child process of ``--large``: stitch the files with one method, print a JSON line.
CHILD = """
import json, sys, time
sys.path.insert(0, {root!r})
import cv2
from stitch import StitchConfig, Stitcher
paths = sys.argv[2:]
t0 = time.perf_counter()
if sys.argv[1] == "ours":
    pano, report = Stitcher(StitchConfig(mode="scans")).stitch(paths)
    ok, used = report.status, len(report.images_used)
else:
    st = cv2.Stitcher.create(cv2.Stitcher_SCANS)
    status, pano = st.stitch([cv2.imread(p) for p in paths])
    ok = "ok" if status == cv2.Stitcher_OK else f"status {{status}}"
    used = len(st.component()) if status == cv2.Stitcher_OK else 0
shape = None if pano is None else list(pano.shape[:2])
print(json.dumps({{"status": ok, "used": used, "time": time.perf_counter() - t0, "size": shape}}))
"""


def run_large(side: int) -> int:
    """Stitch two synthetic ``side``-wide scans with both methods, one process each."""
    with tempfile.TemporaryDirectory() as tmp:
        height = side // 2
        source = texture(height + height // 2, side)
        paths = [Path(tmp) / "top.jpg", Path(tmp) / "bottom.jpg"]
        cv2.imwrite(str(paths[0]), source[:height])
        cv2.imwrite(str(paths[1]), source[height // 2 :])
        del source
        print(f"two {side} x {height} scans, overlap {height // 2} rows")
        for method in ("ours", "cv2"):
            code = CHILD.format(root=str(ROOT))
            proc = subprocess.Popen(
                [sys.executable, "-c", code, method, *map(str, paths)], stdout=subprocess.PIPE, text=True
            )
            out = proc.stdout.read() if proc.stdout else ""
            _, status, usage = os.wait4(proc.pid, 0)
            peak_gb = usage.ru_maxrss / 2**20  # kilobytes on Linux
            line = out.strip().splitlines()[-1] if out.strip() else f'{{"status": "exit {status}"}}'
            print(f"  {method:<5} peak RSS {peak_gb:5.2f} GB  {line}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--previews", type=Path, default=Path("out/stitch_previews"))
    parser.add_argument("--sets", default="", help="Comma-separated set names (default: all).")
    parser.add_argument("--large", type=int, default=0, help="Side of the synthetic large scans instead.")
    parser.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="Stitch each set this many times, alternating; keep the fastest.",
    )
    args = parser.parse_args(argv)
    if args.large:
        return run_large(args.large)
    sets = json.loads((args.data / "sets.json").read_text())
    wanted = {s for s in args.sets.split(",") if s}
    args.previews.mkdir(parents=True, exist_ok=True)
    header = (
        f"{'set':<10} {'mode':<9} {'n':>2} {'ours':>4} {'cv2':>4} "
        f"{'ours s':>7} {'cv2 s':>7} {'ratio':>6} {'reproj px':>9}"
    )
    print(header)
    print("-" * len(header))
    totals = [0.0, 0.0]
    for entry in sets:
        if wanted and entry["name"] not in wanted:
            continue
        paths = [args.data / p for p in entry["images"]]
        masks = [args.data / p for p in entry["masks"]] if entry.get("masks") else None
        mode = entry["mode"]
        ours = cv = {"time": float("inf")}
        for _ in range(max(1, args.repeat)):  # alternating, so that both see the same machine load
            pano, res = run_ours(paths, masks, mode)
            if res["time"] < ours["time"]:
                ours_pano, ours = pano, res
            pano, res = run_opencv(paths, masks, mode)
            if res["time"] < cv["time"]:
                cv_pano, cv = pano, res
        totals[0] += ours["time"]
        totals[1] += cv["time"]
        for tag, pano in (("ahfd", ours_pano), ("opencv", cv_pano)):
            if pano is not None:
                cv2.imwrite(str(args.previews / f"{entry['name']}_{tag}.png"), preview(pano))
        ratio = ours["time"] / cv["time"] if cv["time"] > 0 else float("nan")
        print(
            f"{entry['name']:<10} {mode:<9} {len(paths):>2} {ours['used']:>4} {cv['used']:>4} "
            f"{ours['time']:>7.2f} {cv['time']:>7.2f} {ratio:>6.2f} {ours['reproj']:>9.2f}"
        )
        for tag, res in (("ours", ours), ("cv2", cv)):
            if "error" in res:
                print(f"  {tag}: {res['error']}")
            elif res.get("dropped"):
                print(f"  {tag} dropped: {', '.join(res['dropped'])}")
    print("-" * len(header))
    print(f"{'total':<27} {totals[0]:>7.2f} {totals[1]:>7.2f} {totals[0] / totals[1]:>6.2f}")
    print(f"previews in {args.previews}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
