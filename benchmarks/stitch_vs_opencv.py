"""Stitch the real sets of ``/work/shared/data/panorama/sets.json`` with this project and
with ``cv2.Stitcher`` in one run; print images used, times, time ratio and reprojection error.

Usage::

    python benchmarks/stitch_vs_opencv.py [--data DIR] [--previews out/stitch_previews] [--sets boat,barcode]

Each set is stitched in the mode its manifest gives (panorama or scans; cv2.Stitcher in
PANORAMA or SCANS mode), both at full compositing resolution. Downscaled previews
(longest side 1200 px) of every result are written to the previews folder.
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
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from ahfd.io import read_image  # noqa: E402
from stitch import StitchConfig, Stitcher, StitchError  # noqa: E402
from stitch.pipeline import to_bgr8  # noqa: E402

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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--previews", type=Path, default=Path("out/stitch_previews"))
    parser.add_argument("--sets", default="", help="Comma-separated set names (default: all).")
    args = parser.parse_args(argv)
    sets = json.loads((args.data / "sets.json").read_text())
    wanted = {s for s in args.sets.split(",") if s}
    args.previews.mkdir(parents=True, exist_ok=True)
    header = (
        f"{'set':<10} {'mode':<9} {'n':>2} {'ours':>4} {'cv2':>4} "
        f"{'ours s':>7} {'cv2 s':>7} {'ratio':>6} {'reproj px':>9}"
    )
    print(header)
    print("-" * len(header))
    for entry in sets:
        if wanted and entry["name"] not in wanted:
            continue
        paths = [args.data / p for p in entry["images"]]
        masks = [args.data / p for p in entry["masks"]] if entry.get("masks") else None
        mode = entry["mode"]
        ours_pano, ours = run_ours(paths, masks, mode)
        cv_pano, cv = run_opencv(paths, masks, mode)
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
    print(f"previews in {args.previews}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
