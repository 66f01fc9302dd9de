"""Issue 13's figures: metadata and transforms checked with the other tools themselves.

Every step runs the ``ahfd`` command line in its own process, as a user would, and reads
the results back with rasterio, SimpleITK, tifffile and Hugin's ``nona``:

- ``geotiff``: a public remote-sensing pair written as GeoTIFFs (UTM, 10 m pixels; the
  moving image's georeference off by a known amount) registers to an output whose CRS and
  geotransform, read back by rasterio, are the fixed image's; the report's shift in metres
  against the shift the pair's ground-truth points give.
- ``points``: ``register-batch`` over the registration pairs, then ``ahfd transform points``
  on each pair's moving points against the TRE that report.json holds.
- ``itk``: for the pairs with a global affine-family model, ``ahfd transform export`` to
  ``.tfm``, read by ``SimpleITK.ReadTransform`` (fixed -> moving points against our inverse)
  and used by ``SimpleITK.Resample`` (against ``ahfd transform apply``).
- ``rescale``: a pair of the boat panorama (3888 x 2592 photos) registered at full size and
  at 25 %; the 25 % transform applied with ``ahfd transform apply`` to the full-size image.
- ``pto``: the sample panorama stitched with ``--pto``, rendered by ``nona``.
- ``ome``: OME-TIFFs with a pixel size (0.5 µm) registered and stitched, the outputs' pixel
  size read back by tifffile.

Usage::

    python benchmarks/formats_transforms.py [--data ../shared/data] [--only geotiff,points,...]
                                            [--work DIR] [--workers 2]
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
AFFINE_FAMILY = ("translation", "rigid", "similarity", "affine")


def ahfd(*args: Any, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run ``ahfd ARGS`` in a new process (exit 1, a warning status, is not a failure)."""
    done = subprocess.run(
        [sys.executable, "-m", "ahfd", *map(str, args)], capture_output=True, text=True, cwd=ROOT
    )
    if check and done.returncode not in (0, 1):
        raise SystemExit(f"ahfd {' '.join(map(str, args))} failed ({done.returncode}):\n{done.stderr}")
    return done


def read_csv(path: Path) -> np.ndarray:
    with path.open(newline="", encoding="utf-8-sig") as fh:
        return np.array([(float(r["x"]), float(r["y"])) for r in csv.DictReader(fh)], np.float64)


def write_csv(path: Path, xy: np.ndarray) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["x", "y"])
        w.writerows(xy.tolist())


def pairs(data: Path) -> list[dict[str, Any]]:
    return json.loads((data / "registration" / "pairs.json").read_text(encoding="utf-8"))


# ------------------------------------------------------------------------------- geotiff


def georef_pair(data: Path, work: Path, name: str) -> dict[str, Any]:
    import rasterio
    from rasterio.transform import from_origin

    entry = next(e for e in pairs(data) if e["name"] == name)
    base = data / "registration"
    fixed, moving = (cv2.imread(str(base / entry[k])) for k in ("fixed", "moving"))
    crs, pixel = "EPSG:32633", 10.0
    fixed_gt = from_origin(500000.0, 5300000.0, pixel, pixel)
    moving_gt = from_origin(500000.0 + 37.0, 5300000.0 - 21.0, pixel, pixel)  # a georeference off by metres
    paths = {}
    for key, image, gt in (("fixed", fixed, fixed_gt), ("moving", moving, moving_gt)):
        paths[key] = work / f"geo_{key}.tif"
        rgb = image[:, :, ::-1].transpose(2, 0, 1)
        with rasterio.open(
            paths[key],
            "w",
            driver="GTiff",
            width=image.shape[1],
            height=image.shape[0],
            count=3,
            dtype="uint8",
            crs=crs,
            transform=gt,
        ) as dst:
            dst.write(rgb)
    out, report = work / "geo_warped.tif", work / "geo_report.json"
    done = ahfd("register", paths["fixed"], paths["moving"], "-o", out, "--report", report, "-f")
    with rasterio.open(out) as src, rasterio.open(paths["fixed"]) as ref:
        same_crs = src.crs == ref.crs
        same_gt = src.transform.almost_equals(ref.transform, precision=1e-9)
        shape_ok = (src.height, src.width) == (ref.height, ref.width)
    rep = json.loads(report.read_text(encoding="utf-8"))
    # The truth: the moving centre through a homography fitted to the ground-truth points.
    pf, pm = read_csv(base / entry["points_fixed"]), read_csv(base / entry["points_moving"])
    h_true, _ = cv2.findHomography(pm, pf, 0)
    c = np.array([[(moving.shape[1] - 1) / 2, (moving.shape[0] - 1) / 2]])
    t = cv2.perspectiveTransform(c[None], h_true)[0]
    to_map = lambda gt, xy: np.array(gt * (xy[0, 0] + 0.5, xy[0, 1] + 0.5))  # noqa: E731
    truth = to_map(fixed_gt, t) - to_map(moving_gt, c)
    shift = rep.get("shift") or {}
    return {
        "pair": name,
        "status": rep["status"],
        "crs_equal": bool(same_crs),
        "geotransform_equal": bool(same_gt),
        "grid_equal": bool(shape_ok),
        "libtiff_warnings": done.stderr.count("Unknown field"),
        "shift": shift,
        "true_shift_map": truth.round(3).tolist(),
    }


# -------------------------------------------------------------------------------- points


def batch(data: Path, work: Path, workers: int) -> Path:
    out = work / "batch"
    if not (out / "summary.json").is_file():
        ahfd("register-batch", data / "registration" / "pairs.json", "--out", out, "--workers", workers, "-q")
    return out


def points_check(data: Path, work: Path, workers: int) -> dict[str, Any]:
    out = batch(data, work, workers)
    base = data / "registration"
    worst, counted, failed = 0.0, 0, []
    for entry in pairs(data):
        folder = out / entry["name"]
        report = json.loads((folder / "report.json").read_text(encoding="utf-8"))
        if not report.get("tre"):
            failed.append(entry["name"])
            continue
        mapped = work / "mapped.csv"
        ahfd(
            "transform",
            "points",
            folder / "transform.json",
            base / entry["points_moving"],
            "-o",
            mapped,
            "-f",
        )
        got = np.linalg.norm(read_csv(mapped) - read_csv(base / entry["points_fixed"]), axis=1)
        worst = max(worst, float(np.abs(got - np.asarray(report["tre"]["errors_px"])).max()))
        counted += 1
    return {"pairs": counted, "without_tre": failed, "max_abs_difference_px": round(worst, 6)}


# ----------------------------------------------------------------------------------- itk


def itk_check(data: Path, work: Path, workers: int) -> dict[str, Any]:
    import SimpleITK as sitk  # noqa: N813 (the name its documentation uses)

    out = batch(data, work, workers)
    base = data / "registration"
    rows = []
    for entry in pairs(data):
        folder = out / entry["name"]
        t = json.loads((folder / "transform.json").read_text(encoding="utf-8"))
        if t["model"] not in AFFINE_FAMILY or t.get("local"):
            continue
        tfm = work / "t.tfm"
        ahfd("transform", "export", folder / "transform.json", "-o", tfm, "-f")
        itk = sitk.ReadTransform(str(tfm))
        fixed_points = read_csv(base / entry["points_fixed"])
        write_csv(work / "fixed.csv", fixed_points)
        ahfd(
            "transform",
            "points",
            folder / "transform.json",
            work / "fixed.csv",
            "-o",
            work / "back.csv",
            "--inverse",
            "-f",
        )
        ours = read_csv(work / "back.csv")
        theirs = np.array([itk.TransformPoint(tuple(p)) for p in fixed_points])
        point_err = float(np.abs(theirs - ours).max())
        moving = cv2.imread(str(base / entry["moving"]), cv2.IMREAD_GRAYSCALE)
        fixed = cv2.imread(str(base / entry["fixed"]), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(work / "moving.png"), moving)
        ahfd(
            "transform",
            "apply",
            folder / "transform.json",
            work / "moving.png",
            "-o",
            work / "ours.png",
            "-f",
        )
        ours_img = cv2.imread(str(work / "ours.png"), cv2.IMREAD_UNCHANGED).astype(np.int32)
        ref = sitk.GetImageFromArray(np.zeros_like(fixed))
        res = sitk.Resample(sitk.GetImageFromArray(moving), ref, itk, sitk.sitkLinear, 0.0, sitk.sitkUInt8)
        theirs_img = sitk.GetArrayFromImage(res).astype(np.int32)
        close = np.abs(theirs_img - ours_img) <= 1
        rows.append((entry["name"], t["model"], point_err, float(close.mean())))
    return {
        "pairs": len(rows),
        "max_point_difference_px": round(max(r[2] for r in rows), 6),
        "min_fraction_within_1_grey_level": round(min(r[3] for r in rows), 6),
        "median_fraction": round(float(np.median([r[3] for r in rows])), 6),
        "rows": [[n, m, round(p, 6), round(f, 6)] for n, m, p, f in rows],
    }


# ------------------------------------------------------------------------------- rescale


def rescale_check(data: Path, work: Path) -> dict[str, Any]:
    sys.path.insert(0, str(ROOT))
    from register.transform import Transform

    folder = data / "panorama" / "boat"
    fixed_path, moving_path = folder / "boat2.jpg", folder / "boat1.jpg"
    full = work / "full.json"
    ahfd("register", fixed_path, moving_path, "--transform", full, "-f", "-q")
    small = {}
    for key, path in (("fixed", fixed_path), ("moving", moving_path)):
        image = cv2.imread(str(path))
        small[key] = work / f"small_{key}.png"
        cv2.imwrite(str(small[key]), cv2.resize(image, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA))
    quarter = work / "quarter.json"
    ahfd("register", small["fixed"], small["moving"], "--transform", quarter, "-f", "-q")
    started = time.perf_counter()
    ahfd(
        "transform",
        "apply",
        quarter,
        moving_path,
        "-o",
        work / "applied_quarter.png",
        "--like",
        fixed_path,
        "-f",
    )
    apply_s = time.perf_counter() - started
    ahfd("transform", "apply", full, moving_path, "-o", work / "applied_full.png", "--like", fixed_path, "-f")
    a, b = Transform.load(full), Transform.load(quarter)
    h, w = a.fixed_size
    grid = np.stack(np.meshgrid(np.linspace(0, w - 1, 40), np.linspace(0, h - 1, 27)), -1).reshape(-1, 2)
    ma = a.inverse_points(grid)
    fx = w / b.fixed_size[1], h / b.fixed_size[0]
    mx = a.moving_size[1] / b.moving_size[1], a.moving_size[0] / b.moving_size[0]
    mb = b.rescaled(mx, fx).inverse_points(grid)
    inside = (ma[:, 0] >= 0) & (ma[:, 0] < w) & (ma[:, 1] >= 0) & (ma[:, 1] < h)
    d = np.linalg.norm(ma - mb, axis=1)[inside]
    ia = cv2.imread(str(work / "applied_full.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    ib = cv2.imread(str(work / "applied_quarter.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    both = (ia > 0) & (ib > 0)
    ys, xs = np.nonzero(both)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    shift, _ = cv2.phaseCorrelate(ia[y0:y1, x0:x1], ib[y0:y1, x0:x1])
    return {
        "pair": "boat1 -> boat2",
        "full_model": a.model,
        "quarter_model": b.model,
        "grid_points_in_overlap": int(inside.sum()),
        "median_difference_px": round(float(np.median(d)), 4),
        "max_difference_px": round(float(d.max()), 4),
        "image_shift_px": [round(float(s), 4) for s in shift],
        "apply_seconds": round(apply_s, 2),
    }


# ----------------------------------------------------------------------------------- pto


def pto_check(work: Path) -> dict[str, Any]:
    if shutil.which("nona") is None:
        return {"skipped": "nona not installed (apt-get install hugin-tools)"}
    images = sorted((ROOT / "samples" / "panorama").glob("panorama_*.png"))
    ours, pto = work / "pano.png", work / "pano.pto"
    ahfd("stitch", *images, "-o", ours, "--pto", pto, "-f", "-q")
    started = time.perf_counter()
    subprocess.run(
        ["nona", "-o", str(work / "nona"), "-m", "TIFF", str(pto)], check=True, capture_output=True
    )
    nona_s = time.perf_counter() - started
    theirs = cv2.imread(str(work / "nona.tif"), cv2.IMREAD_UNCHANGED)
    mine = cv2.imread(str(ours), cv2.IMREAD_UNCHANGED)
    if theirs.shape[:2] != mine.shape[:2]:
        theirs = cv2.resize(theirs, (mine.shape[1], mine.shape[0]), interpolation=cv2.INTER_AREA)

    def gray(x: np.ndarray) -> np.ndarray:
        g = x if x.ndim == 2 else cv2.cvtColor(x[:, :, :3], cv2.COLOR_BGR2GRAY)
        return g.astype(np.float64)

    a, b = gray(mine), gray(theirs)
    mask = (a > 0) & (b > 0)
    if theirs.ndim == 3 and theirs.shape[2] in (2, 4):  # nona's alpha: where it drew
        mask &= theirs[:, :, -1] > 0
    va, vb = a[mask] - a[mask].mean(), b[mask] - b[mask].mean()
    ncc = float(va @ vb / np.sqrt((va @ va) * (vb @ vb)))
    nona_size = cv2.imread(str(work / "nona.tif"), cv2.IMREAD_UNCHANGED).shape[:2]
    return {
        "ours_hw": list(mine.shape[:2]),
        "nona_hw": list(nona_size),
        "size_ratio": [round(nona_size[i] / mine.shape[i], 4) for i in (0, 1)],
        "overlap_fraction": round(float(mask.mean()), 4),
        "ncc": round(ncc, 4),
        "nona_seconds": round(nona_s, 2),
    }


# ----------------------------------------------------------------------------------- ome


def ome_check(work: Path) -> dict[str, Any]:
    import tifffile
    from skimage import data as skdata

    size = 0.5
    image = cv2.cvtColor(skdata.immunohistochemistry(), cv2.COLOR_RGB2BGR)  # 512 x 512, public domain
    big = cv2.resize(image, (1024, 1024), interpolation=cv2.INTER_CUBIC)
    a = np.array([[0.98, -0.06, 14.0], [0.05, 0.99, -9.0]])
    moving = cv2.warpAffine(big, a, (1024, 1024), borderMode=cv2.BORDER_REFLECT)

    def write(path: Path, bgr: np.ndarray) -> None:
        meta = {
            "axes": "YXS",
            "PhysicalSizeX": size,
            "PhysicalSizeY": size,
            "PhysicalSizeXUnit": "µm",
            "PhysicalSizeYUnit": "µm",
        }
        tifffile.imwrite(path, bgr[:, :, ::-1], photometric="rgb", metadata=meta)

    def pixel_size(path: Path) -> list[float] | None:
        with tifffile.TiffFile(path) as tif:
            if not tif.ome_metadata:
                return None
            from xml.etree import ElementTree

            pixels = next(
                e for e in ElementTree.fromstring(tif.ome_metadata).iter() if e.tag.endswith("Pixels")
            )
            return [float(pixels.get("PhysicalSizeX", "nan")), float(pixels.get("PhysicalSizeY", "nan"))]

    write(work / "fixed.ome.tif", big)
    write(work / "moving.ome.tif", moving)
    ahfd(
        "register", work / "fixed.ome.tif", work / "moving.ome.tif", "-o", work / "warped.ome.tif", "-f", "-q"
    )
    tiles = [big[:, :640], big[:, 384:]]
    for i, tile in enumerate(tiles):
        write(work / f"tile{i}.ome.tif", tile)
    ahfd(
        "stitch",
        work / "tile0.ome.tif",
        work / "tile1.ome.tif",
        "--mode",
        "scans",
        "-o",
        work / "mosaic.ome.tif",
        "-f",
        "-q",
    )
    return {
        "input_um": [size, size],
        "registered_um": pixel_size(work / "warped.ome.tif"),
        "stitched_um": pixel_size(work / "mosaic.ome.tif"),
    }


CHECKS: dict[str, Callable[[argparse.Namespace, Path], dict[str, Any]]] = {
    "geotiff": lambda a, w: georef_pair(a.data, w, a.geo_pair),
    "points": lambda a, w: points_check(a.data, w, a.workers),
    "itk": lambda a, w: itk_check(a.data, w, a.workers),
    "rescale": lambda a, w: rescale_check(a.data, w),
    "pto": lambda a, w: pto_check(w),
    "ome": lambda a, w: ome_check(w),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--only", default=",".join(CHECKS))
    parser.add_argument(
        "--work", type=Path, default=None, help="Keep the files here (default: a temporary folder)."
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--geo-pair", default="remote_sensing/41")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="ahfd-formats-"))
    work.mkdir(parents=True, exist_ok=True)
    results = {}
    for name in args.only.split(","):
        started = time.perf_counter()
        results[name] = CHECKS[name](args, work)
        results[name]["seconds"] = round(time.perf_counter() - started, 1)
        print(f"{name}: {json.dumps(results[name])}", flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
