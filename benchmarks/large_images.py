"""Issue 14's data: images bigger than memory, made synthetically and tile by tile.

``make --out DIR [--side 40000]`` writes, streaming tiles through :func:`infra.tiled_writer.write_tiled`
(never holding an image):

- ``fixed.ome.tif``: a deterministic procedural texture with detail at every scale (octaves of
  value noise of 4 px to 16,384 px cells, plus sharp-edged blobs of 24, 160 and 1,200 px cells),
  ``side x side`` grey (or BGR with ``--rgb``) uint8, pyramidal OME-TIFF, 0.5 µm pixels;
- ``moving.ome.tif``: the same texture sampled at ``T(x) = H x + d(x)``: a known homography ``H``
  (rotation, scale, shear, perspective, shift) plus a smooth sinusoidal field ``d`` of a few
  pixels, so that ``moving(p) = fixed(T(p))``;
- ``points.csv``: ``fixed_x, fixed_y, moving_x, moving_y`` of corresponding points (a jittered grid
  of moving points, ``fixed = T(moving)``, kept where both lie inside), and the same points as
  ``fixed_points.csv`` / ``moving_points.csv`` (``x,y``, for ``ahfd transform points``);
- ``truth.json``: ``H``, the field's parameters, the sizes, the seed;
- ``tiles/`` (unless ``--no-tiles``): ``rows x cols`` overlapping tiles (default 5 x 6 of 8,000 px,
  15 % overlap, offsets jittered by up to 40 px) cut from another texture, as tiled TIFFs, with
  ``tiles/tiles.csv`` giving each tile's top-left in the panorama; the panorama they cover is at
  least 1 gigapixel at the defaults (42,000 x 35,200 = 1.48 Gpx).

It prints each file's time and the process's peak memory. Conventions are OpenCV's: ``(x, y)``,
``(0, 0)`` the centre of the top-left pixel.

``register --data DIR`` then runs ``ahfd register`` on the pair in its own process (tile by
tile: ``--tiled auto`` takes that path above 100 MP), with the known points, and prints its
time, the peak resident memory (``ru_maxrss`` of the waited children: the largest process, as
``/usr/bin/time`` reports it, and the peak of the whole process tree's summed RSS, Dask workers
included, sampled with psutil), the median and largest error
at level 0 and the levels of the output as tifffile reads them.

``stitch --data DIR`` runs ``ahfd stitch --mode scans`` on the tiles (``DIR/tiles/*.tif``, a
canvas beyond the in-memory limits, so composed tile by tile: ``--tiled auto``) in its own
process, writing ``OUT/panorama.tif`` (a tiled, pyramidal BigTIFF), and prints its time, peak
resident memory (as for ``register``), the output's levels as tifffile reads them, and where the
tiles were placed: the median and largest distance of each tile's four placed corners (through
the report's cameras and canvas) from the truth of ``tiles.csv``, after the best common shift.
``--keep`` keeps the panorama (about 1.5 GB), else it is deleted.

Usage::

    python benchmarks/large_images.py make --out DIR [--side 40000] [--rgb] [--workers 2]
        [--seed 14] [--no-tiles] [--tile-side 8000] [--grid 5x6] [--overlap 0.15]
    python benchmarks/large_images.py register --data DIR [--out DIR/registered] [--workers N]
    python benchmarks/large_images.py stitch --data DIR [--out DIR/stitched] [--keep]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import resource
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from infra.meta import ImageMeta  # noqa: E402
from infra.tiled_writer import write_tiled  # noqa: E402

#: Pixel size of the made OME-TIFFs.
PIXEL_UM = 0.5
#: Value-noise cells (px) of the octaves, 4x apart from 4 px up: detail at every level of the pyramid.
CELLS = (4.0, 16.0, 64.0, 256.0, 1024.0, 4096.0, 16384.0)
#: Sharp-edged blobs (corners for a detector at every scale): octaves of these cells through tanh.
BLOB_CELLS, BLOB_STEEPNESS = (24.0, 160.0, 1200.0), 5.0
#: Octaves of cells from this size are sampled every COARSE_STEP px and interpolated (speed).
COARSE_CELL, COARSE_STEP = 64.0, 8
#: Margin (px) of the texture rendered around a moving tile's footprint, for the cubic remap.
REMAP_MARGIN = 4


# ------------------------------------------------------------------ the texture


def _hash01(i: np.ndarray, j: np.ndarray, salt: int) -> np.ndarray:
    """A uniform value in [-1, 1] per integer lattice point (splitmix64 of the coordinates)."""
    z = i.astype(np.int64).view(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    z ^= j.astype(np.int64).view(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
    z ^= np.uint64(salt * 0x165667B19E3779F9 % 2**64)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z ^= z >> np.uint64(31)
    return (z >> np.uint64(40)).astype(np.float32) / np.float32(2**23) - np.float32(1.0)


def _octave(x0: int, y0: int, w: int, h: int, cell: float, salt: int, step: int = 1) -> np.ndarray:
    """Value noise of lattice spacing ``cell`` at the pixels ``(x0 + step u, y0 + step v)``,
    ``u < ceil(w / step) (+ 1 when step > 1)``: lattice values at ``(i cell, j cell)``, interpolated
    bicubically by ``cv2.warpAffine``."""
    cols = w if step == 1 else -(-w // step) + 1
    rows = h if step == 1 else -(-h // step) + 1
    i0, j0 = math.floor(x0 / cell) - 2, math.floor(y0 / cell) - 2
    i1, j1 = math.floor((x0 + step * cols) / cell) + 3, math.floor((y0 + step * rows) / cell) + 3
    jj, ii = np.mgrid[j0:j1, i0:i1]
    lattice = _hash01(ii, jj, salt)
    m = np.array([[step / cell, 0, x0 / cell - i0], [0, step / cell, y0 / cell - j0]], np.float64)
    return cv2.warpAffine(
        lattice,
        m,
        (cols, rows),
        flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )


def _upsample(small: np.ndarray, w: int, h: int, step: int) -> np.ndarray:
    """``(h, w)`` from samples every ``step`` px (bilinear; for octaves of cells >> ``step``)."""
    m = np.array([[1 / step, 0, 0], [0, 1 / step, 0]], np.float64)
    return cv2.warpAffine(small, m, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def texture(x0: int, y0: int, w: int, h: int, seed: int) -> np.ndarray:
    """The procedural texture on ``[x0, x0 + w) x [y0, y0 + h)``: ``(h, w)`` float32, about 0..255.

    Deterministic in ``seed`` and the same wherever a window is cut (each pixel depends on its own
    coordinates, but octaves of cells of 64 px and more are sampled every 8 px from the window's
    corner and interpolated: two windows agree within half a grey level), so tiles join.
    """
    noise = np.zeros((h, w), np.float32)
    coarse = np.zeros((-(-h // COARSE_STEP) + 1, -(-w // COARSE_STEP) + 1), np.float32)
    for k, cell in enumerate(CELLS):
        if cell >= COARSE_CELL:
            coarse += _octave(x0, y0, w, h, cell, seed * 64 + k, COARSE_STEP)
        else:
            noise += _octave(x0, y0, w, h, cell, seed * 64 + k)
    noise += _upsample(coarse, w, h, COARSE_STEP)
    out = np.float32(128) + np.float32(34 / math.sqrt(len(CELLS))) * noise
    for k, cell in enumerate(BLOB_CELLS):
        salt = seed * 64 + 32 + k
        if cell >= COARSE_CELL:
            blob = _upsample(_octave(x0, y0, w, h, cell, salt, COARSE_STEP), w, h, COARSE_STEP)
        else:
            blob = _octave(x0, y0, w, h, cell, salt)
        out += np.float32(24) * np.tanh(np.float32(BLOB_STEEPNESS) * blob)
    return out


def to_pixels(values: np.ndarray, rgb: bool) -> np.ndarray:
    """Texture values -> uint8 grey ``(h, w)`` or BGR ``(h, w, 3)`` (a colour map, for stitching)."""
    grey = np.clip(values + 0.5, 0, 255).astype(np.uint8)
    return cv2.applyColorMap(grey, cv2.COLORMAP_TWILIGHT_SHIFTED) if rgb else grey


# ------------------------------------------------------------------ the transform


@dataclass(frozen=True)
class Truth:
    """``T(p) = H p + d(p)``, moving pixel -> fixed pixel; ``d`` a sum of two sinusoids per axis."""

    side: int
    homography: np.ndarray  # (3, 3) float64
    amplitude: float  # px
    wavelength: float  # px
    phase: tuple[float, float]

    @classmethod
    def make(cls, side: int, seed: int) -> Truth:
        rng = np.random.default_rng(seed)
        angle, scale = math.radians(2.5), 1.015
        c = side / 2
        rot = np.array(
            [
                [scale * math.cos(angle), -scale * math.sin(angle), 0],
                [scale * math.sin(angle), scale * math.cos(angle), 0],
                [0, 0, 1],
            ]
        )
        shear = np.array([[1, 0.01, 0], [0, 1, 0], [0, 0, 1]])
        persp = np.array([[1, 0, 0], [0, 1, 0], [0.004 / side, -0.003 / side, 1]])
        centre, back = (
            np.array([[1, 0, -c], [0, 1, -c], [0, 0, 1]]),
            np.array([[1, 0, c], [0, 1, c], [0, 0, 1]]),
        )
        shift = np.array([[1, 0, 0.006 * side], [0, 1, -0.004 * side], [0, 0, 1]])
        h = shift @ back @ persp @ rot @ shear @ centre
        return cls(side, h / h[2, 2], 3.0, side / 2.7, tuple(rng.uniform(0, 2 * math.pi, 2).tolist()))

    def __call__(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fixed ``(x, y)`` (float64) of moving pixels ``(x, y)``."""
        hm = self.homography
        w = hm[2, 0] * x + hm[2, 1] * y + hm[2, 2]
        fx = (hm[0, 0] * x + hm[0, 1] * y + hm[0, 2]) / w
        fy = (hm[1, 0] * x + hm[1, 1] * y + hm[1, 2]) / w
        k = 2 * math.pi / self.wavelength
        fx = fx + self.amplitude * np.sin(k * y + self.phase[0]) * np.cos(0.7 * k * x)
        fy = fy + self.amplitude * np.sin(k * x + self.phase[1]) * np.cos(0.6 * k * y)
        return fx, fy

    def as_dict(self) -> dict[str, object]:
        return {
            "maps": "moving pixel (x, y) -> fixed pixel: T(p) = H p + d(p), OpenCV pixel centres",
            "H": self.homography.tolist(),
            "d": "dx = A sin(k y + phase0) cos(0.7 k x), dy = A sin(k x + phase1) cos(0.6 k y), "
            "k = 2 pi / wavelength",
            "amplitude_px": self.amplitude,
            "wavelength_px": self.wavelength,
            "phase": list(self.phase),
        }


def moving_tile(truth: Truth, seed: int, rgb: bool) -> Callable[[tuple[int, int, int, int]], np.ndarray]:
    """The tile function of the moving image: the texture rendered on the tile's footprint in the
    fixed image and resampled at ``T`` of each pixel (bicubic)."""

    def tile_fn(window: tuple[int, int, int, int]) -> np.ndarray:
        y0, y1, x0, x1 = window
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        fx, fy = truth(xx, yy)
        bx, by = math.floor(fx.min()) - REMAP_MARGIN, math.floor(fy.min()) - REMAP_MARGIN
        bw, bh = math.ceil(fx.max()) + REMAP_MARGIN - bx, math.ceil(fy.max()) + REMAP_MARGIN - by
        patch = texture(bx, by, bw, bh, seed)
        mx, my = (fx - bx).astype(np.float32), (fy - by).astype(np.float32)
        return to_pixels(cv2.remap(patch, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT), rgb)

    return tile_fn


def fixed_tile(
    seed: int, rgb: bool, dx: int = 0, dy: int = 0
) -> Callable[[tuple[int, int, int, int]], np.ndarray]:
    """The tile function of the texture itself, shifted by ``(dx, dy)``."""

    def tile_fn(window: tuple[int, int, int, int]) -> np.ndarray:
        y0, y1, x0, x1 = window
        return to_pixels(texture(x0 + dx, y0 + dy, x1 - x0, y1 - y0, seed), rgb)

    return tile_fn


def points(truth: Truth, seed: int, count: int = 400) -> np.ndarray:
    """``(N, 4)`` fixed x, y, moving x, y: a jittered grid of moving points mapped by ``T``."""
    rng = np.random.default_rng(seed + 1)
    n = math.ceil(math.sqrt(count))
    g = (np.arange(n) + 0.5) / n * (truth.side - 1)
    my, mx = (v.ravel() for v in np.meshgrid(g, g, indexing="ij"))
    mx = mx + rng.uniform(-0.3, 0.3, mx.shape) * truth.side / n
    my = my + rng.uniform(-0.3, 0.3, my.shape) * truth.side / n
    fx, fy = truth(mx, my)
    inside = (fx >= 0) & (fy >= 0) & (fx <= truth.side - 1) & (fy <= truth.side - 1)
    inside &= (mx >= 0) & (my >= 0) & (mx <= truth.side - 1) & (my <= truth.side - 1)
    return np.stack([fx, fy, mx, my], axis=1)[inside]


# ------------------------------------------------------------------ making the files


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


TileFn = Callable[[tuple[int, int, int, int]], np.ndarray]


def _write(
    path: Path, side_hw: tuple[int, int], tile_fn: TileFn, channels: int, pool: ThreadPoolExecutor
) -> None:
    start = time.perf_counter()
    last = [0.0]

    def progress(done: int, total: int) -> None:
        now = time.perf_counter()
        if now - last[0] > 30 or done == total:
            last[0] = now
            print(f"  {path.name}: {done}/{total} tiles, {now - start:.0f} s", flush=True)

    meta = ImageMeta(pixel_size=(PIXEL_UM, PIXEL_UM), unit="µm")
    write_tiled(path, side_hw, np.uint8, channels, tile_fn, meta, progress=progress, executor=pool)
    print(
        f"{path.name}: {side_hw[1]}x{side_hw[0]} in {time.perf_counter() - start:.1f} s, "
        f"{path.stat().st_size / 1e9:.2f} GB, peak memory so far {_peak_mb():.0f} MB",
        flush=True,
    )


def _write_points(out: Path, rows: np.ndarray) -> None:
    with open(out / "points.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["fixed_x", "fixed_y", "moving_x", "moving_y"])
        writer.writerows([[f"{v:.4f}" for v in row] for row in rows])
    for name, cols in (("fixed_points.csv", (0, 1)), ("moving_points.csv", (2, 3))):
        with open(out / name, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["x", "y"])
            writer.writerows([[f"{row[cols[0]]:.4f}", f"{row[cols[1]]:.4f}"] for row in rows])


def make_pair(out: Path, side: int, seed: int, rgb: bool, pool: ThreadPoolExecutor) -> None:
    truth = Truth.make(side, seed)
    channels = 3 if rgb else 1
    rows = points(truth, seed)
    _write_points(out, rows)
    (out / "truth.json").write_text(
        json.dumps(
            {
                "side": side,
                "seed": seed,
                "rgb": rgb,
                "pixel_um": PIXEL_UM,
                "points": len(rows),
                "transform": truth.as_dict(),
            },
            indent=1,
        )
        + "\n"
    )
    print(f"points.csv: {len(rows)} corresponding points", flush=True)
    _write(out / "fixed.ome.tif", (side, side), fixed_tile(seed, rgb), channels, pool)
    _write(out / "moving.ome.tif", (side, side), moving_tile(truth, seed, rgb), channels, pool)


def make_tiles(
    out: Path,
    grid: tuple[int, int],
    tile_side: int,
    overlap: float,
    seed: int,
    rgb: bool,
    pool: ThreadPoolExecutor,
) -> None:
    folder = out / "tiles"
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed + 2)
    step = round(tile_side * (1 - overlap))
    rows, cols = grid
    width, height = tile_side + (cols - 1) * step, tile_side + (rows - 1) * step
    print(
        f"tiles: {rows} x {cols} of {tile_side} px, "
        f"panorama {width}x{height} = {width * height / 1e9:.2f} Gpx",
        flush=True,
    )
    records = []
    for r in range(rows):
        for c in range(cols):
            jx, jy = (int(v) for v in rng.integers(-40, 41, 2))
            x0, y0 = max(0, c * step + jx), max(0, r * step + jy)
            name = f"tile_r{r}_c{c}.tif"
            records.append((name, x0, y0))
            _write(
                folder / name,
                (tile_side, tile_side),
                fixed_tile(seed + 100, rgb, x0, y0),
                3 if rgb else 1,
                pool,
            )
    with open(folder / "tiles.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["file", "x", "y", "width", "height"])
        writer.writerows([[n, x, y, tile_side, tile_side] for n, x, y in records])


def run_measured(args: list[object]) -> tuple[float, int, int]:
    """Run a command as a child process: its wall time (s), the children's peak RSS (kB, the
    largest process so far, as ``/usr/bin/time`` reports it) and the peak of the summed RSS of
    the child and all its descendants (kB, sampled every 0.1 s with psutil; Dask workers
    included; 0 without psutil); stop on an exit status other than 0 or 1."""
    import subprocess

    start = time.perf_counter()
    child = subprocess.Popen(
        [str(a) for a in args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
    )
    tree = 0
    with ThreadPoolExecutor(1) as pool:
        output = pool.submit(child.communicate)
        while not output.done():
            tree = max(tree, _tree_rss_kb(child.pid))
            time.sleep(0.1)
        _, stderr = output.result()
    seconds = time.perf_counter() - start
    if child.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(map(str, args[2:4]))} failed ({child.returncode}): {stderr}")
    return seconds, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, tree


def _tree_rss_kb(pid: int) -> int:
    """Summed resident memory (kB) of process ``pid`` and its descendants (0 without psutil)."""
    try:
        import psutil
    except ImportError:
        return 0
    try:
        root = psutil.Process(pid)
        procs = [root, *root.children(recursive=True)]
    except psutil.Error:
        return 0
    total = 0
    for proc in procs:
        try:
            total += proc.memory_info().rss
        except psutil.Error:
            continue
    return total // 1024


def register_pair(data: Path, out: Path, workers: int = 1) -> dict[str, object]:
    """``ahfd register`` on the made pair in a child process (the warp's tiles on ``workers``
    Dask processes when more than 1): time, peak memory, errors, output levels."""

    import tifffile

    out.mkdir(parents=True, exist_ok=True)
    args = [sys.executable, "-m", "ahfd", "register", data / "fixed.ome.tif", data / "moving.ome.tif"]
    args += ["-o", out / "warped.ome.tif", "--transform", out / "transform.json"]
    args += ["--report", out / "report.json"]
    args += ["--points-fixed", data / "fixed_points.csv", "--points-moving", data / "moving_points.csv", "-f"]
    args += ["--workers", workers]
    seconds, peak, tree = run_measured(args)
    report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    with tifffile.TiffFile(out / "warped.ome.tif") as tif:
        levels = [list(level.shape[:2]) for level in tif.series[0].levels]
    tre = report["tre"]
    return {
        "status": report["status"],
        "points": tre["points"],
        "median_error_px": round(tre["median_px"], 3),
        "max_error_px": round(tre["max_px"], 3),
        "coarse_alone_median_px": round(report["coarse_to_fine"]["coarse_tre"]["median_px"], 3),
        "seconds": round(seconds, 1),
        "peak_mb": round(peak / 1024),
        "tree_peak_mb": round(tree / 1024),
        "workers": workers,
        "output_levels": levels,
    }


def placement_errors(report: dict[str, object], truth: Path) -> dict[str, float]:
    """Distances (px) of the tiles' placed corners from their true ones, after the best common shift."""
    canvas = report["canvas"]
    assert isinstance(canvas, dict)
    warper = cv2.PyRotationWarper(str(report["warper"]), float(canvas["scale"]))
    with open(truth, newline="") as f:
        rows = {r["file"]: r for r in csv.DictReader(f)}
    placed, true = [], []
    cameras = report["cameras"]
    assert isinstance(cameras, list)
    for cam in cameras:
        row = rows[cam["image"]]
        f, (cx, cy), aspect = cam["focal_px"], cam["principal_point"], cam["aspect"]
        kmat = np.array([[f, 0, cx], [0, f * aspect, cy], [0, 0, 1]], np.float32)
        rot = np.array(cam["rotation"], np.float32)
        w, h = int(row["width"]), int(row["height"])
        for px, py in ((0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1)):
            u, v = warper.warpPoint((float(px), float(py)), kmat, rot)
            placed.append((u - canvas["corner"][0], v - canvas["corner"][1]))
            true.append((int(row["x"]) + px, int(row["y"]) + py))
    delta = np.array(placed) - np.array(true)
    error = np.hypot(*(delta - np.median(delta, axis=0)).T)
    return {"median_px": round(float(np.median(error)), 3), "max_px": round(float(error.max()), 3)}


def stitch_tiles(data: Path, out: Path, keep: bool) -> dict[str, object]:
    """``ahfd stitch --mode scans`` on the made tiles in a child process: time, peak memory,
    output levels, placement errors."""

    import tifffile

    out.mkdir(parents=True, exist_ok=True)
    tiles = sorted((data / "tiles").glob("*.tif"))
    panorama, report_path = out / "panorama.tif", out / "report.json"
    args = [sys.executable, "-m", "ahfd", "stitch", *tiles, "--mode", "scans", "-o", panorama]
    args += ["--report", report_path, "-f"]
    seconds, peak, tree = run_measured(args)
    report = json.loads(report_path.read_text(encoding="utf-8"))
    with tifffile.TiffFile(panorama) as tif:
        levels = [list(level.shape) for level in tif.series[0].levels]
        tile = list(tif.pages[0].tile or ())
    result = {
        "status": report["status"],
        "images": f"{len(report['images_used'])}/{len(tiles)}",
        "size": report["size"],
        "seconds": round(seconds, 1),
        "blend_s": report["timings_s"].get("blend"),
        "peak_mb": round(peak / 1024),
        "tree_peak_mb": round(tree / 1024),
        "output_levels": levels,
        "tiff_tile": tile,
        "output_gb": round(panorama.stat().st_size / 1e9, 2),
        "placement": placement_errors(report, data / "tiles" / "tiles.csv"),
    }
    if not keep:
        panorama.unlink()
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    make = sub.add_parser("make", help="write the pair, its points and the tiles")
    make.add_argument("--out", type=Path, required=True)
    make.add_argument("--side", type=int, default=40000)
    make.add_argument("--rgb", action="store_true", help="BGR (a colour map of the texture) instead of grey")
    make.add_argument("--seed", type=int, default=14)
    make.add_argument("--workers", type=int, default=2, help="threads computing tiles")
    make.add_argument("--no-tiles", action="store_true", help="only the pair")
    make.add_argument("--no-pair", action="store_true", help="only the tiles")
    make.add_argument("--tile-side", type=int, default=8000)
    make.add_argument("--grid", default="5x6", help="ROWSxCOLS of the tiles")
    make.add_argument("--overlap", type=float, default=0.15)
    reg = sub.add_parser("register", help="ahfd register on the made pair: time, memory, errors")
    reg.add_argument("--data", type=Path, required=True)
    reg.add_argument("--out", type=Path, default=None)
    reg.add_argument("--workers", type=int, default=1, help="Dask worker processes for the warp's tiles")
    sti = sub.add_parser("stitch", help="ahfd stitch on the made tiles: time, memory, levels, placement")
    sti.add_argument("--data", type=Path, required=True)
    sti.add_argument("--out", type=Path, default=None)
    sti.add_argument("--keep", action="store_true", help="keep the panorama (else deleted)")
    args = parser.parse_args(argv)
    if args.command == "stitch":
        print(json.dumps(stitch_tiles(args.data, args.out or args.data / "stitched", args.keep)))
        return 0
    if args.command == "register":
        print(json.dumps(register_pair(args.data, args.out or args.data / "registered", args.workers)))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with ThreadPoolExecutor(args.workers) as pool:
        if not args.no_pair:
            make_pair(args.out, args.side, args.seed, args.rgb, pool)
        if not args.no_tiles:
            rows, cols = (int(v) for v in args.grid.lower().split("x"))
            make_tiles(args.out, (rows, cols), args.tile_side, args.overlap, args.seed, args.rgb, pool)
    print(f"made in {time.perf_counter() - start:.1f} s, peak memory {_peak_mb():.0f} MB (ru_maxrss)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
