"""What ``--rerun`` costs: the demo pair and the sample panorama with logging off, through
NULL_OBSERVER, and recorded.

Two workloads, as the CLI runs them (reading the files is left out):

- ``pair``: extract samples/pair/image1.png and image2.png, match, fit a homography
  (``pair.run.run_pair`` minus the reading), and log the match;
- ``stitch``: stitch samples/panorama/panorama_*.png with the default configuration
  (``ahfd stitch samples/panorama``: detection, pairs, cameras, warping, seams, blending,
  and with logging on, every ``detect/`` and ``stitch/`` entity of docs/rerun.md).

Four modes per workload, interleaved within every repetition (rotating which goes
first) so that the machine's drift hits them alike:

- ``off``: no observer argument at all;
- ``null``: ``observer=NULL_OBSERVER`` (and its scopes), as the CLI passes with ``--rerun off``;
- ``save``: what one command pays: a fresh ``save:PATH.rrd`` observer per run, opened
  (with the command's default blueprint), logged to and closed (flushed, renamed into
  place) inside the timing;
- ``log``: the logging alone: one ``save:`` observer open for the whole benchmark,
  each run logging to fresh entities (``run<k>/...``), so every run encodes and
  writes its own chunks as a command would.

The one-time costs of turning logging on (importing rerun, in a fresh interpreter)
and the cost of a disabled hook call are reported beside; ``--commands N`` also
times the whole ``ahfd stitch samples/panorama`` command (a fresh interpreter each,
imports included) N times per mode, interleaved.

    python benchmarks/rerun_overhead.py [--repeat 15] [--commands 0]
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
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
SAMPLES = ROOT / "samples"
sys.path.insert(0, str(ROOT))

import stitch as stitching  # noqa: E402
from ahfd import AHFDConfig, MatchConfig, extract, match  # noqa: E402
from ahfd.observe import NULL_OBSERVER, Observer, log_preprocessed  # noqa: E402
from infra.io import read_image  # noqa: E402
from infra.rerun_observer import make_observer  # noqa: E402
from pair.homography import HomographyConfig, estimate_homography  # noqa: E402
from pair.observe import log_match  # noqa: E402
from stitch.observe import stitch_blueprint  # noqa: E402

MODES = ("off", "null", "save", "log")


def pair_job(images: list[np.ndarray]) -> Callable[[Observer | None], None]:
    """The demo's work on the sample pair, logging to ``observer`` (None = no argument at all)."""
    config, match_config, homography = AHFDConfig(), MatchConfig(), HomographyConfig()

    def run(observer: Observer | None) -> None:
        if observer is None:
            f1, f2 = extract(images[0], config), extract(images[1], config)
        else:
            f1 = extract(images[0], config, observer=observer.scoped("detect/image1"))
            f2 = extract(images[1], config, observer=observer.scoped("detect/image2"))
        matches = match(f1, f2, match_config)
        fit = estimate_homography(f1, f2, matches, homography)
        if observer is not None:
            log_match(
                observer.scoped("match/pair"), (images[0], images[1]), (f1, f2), matches, fit.H, fit.inliers
            )

    return run


def stitch_job(images: list[np.ndarray], names: list[str]) -> Callable[[Observer | None], None]:
    """The stitch of the sample panorama, as ``ahfd stitch samples/panorama`` runs it."""
    stitcher = stitching.Stitcher(stitching.StitchConfig())

    def run(observer: Observer | None) -> None:
        if observer is None:
            stitcher.stitch(images, names=names)
        else:
            stitcher.stitch(images, names=names, observer=observer)

    return run


def timed(
    job: Callable[[Observer | None], None],
    mode: str,
    folder: Path,
    run: int,
    shared: Observer,
    layout: dict[str, Any],
) -> float:
    """Seconds of one run of ``job`` in ``mode``; ``save`` includes opening and closing the recording
    (with the ``layout`` options of :func:`infra.rerun_observer.open_observer`)."""
    start, cpu = time.perf_counter(), time.process_time()
    if mode == "off":
        job(None)
    elif mode == "null":
        job(NULL_OBSERVER)
    elif mode == "log":
        job(shared.scoped(f"run{run}"))
        shared.flush()  # the run's data encoded and written, as closing a recording waits for it
    else:
        with make_observer(f"save:{folder / f'run{run}.rrd'}", **layout) as observer:
            job(observer)
    return time.perf_counter() - start, time.process_time() - cpu


def command_seconds(mode: str, folder: Path, run: int) -> float:
    """Wall time of one ``ahfd stitch samples/panorama`` in a fresh interpreter (``save`` or off)."""
    argv = [str(Path(sys.executable).parent / "ahfd"), "stitch", str(SAMPLES / "panorama")]
    argv += ["-o", str(folder / f"cmd{run}.png"), "--force"]
    if mode == "save":
        argv += ["--rerun", f"save:{folder / f'cmd{run}.rrd'}"]
    start = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True)
    return time.perf_counter() - start


def import_seconds() -> float:
    """Time to import rerun (and its blueprint API) in a fresh interpreter."""
    code = (
        "import time; t = time.perf_counter(); import rerun, rerun.blueprint; print(time.perf_counter() - t)"
    )
    return float(
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    )


def hook_seconds(image: np.ndarray, n: int = 200_000) -> float:
    """Seconds per call of a hook on the disabled observer."""
    gray = image.astype(np.float32)
    start = time.perf_counter()
    for _ in range(n):
        log_preprocessed(NULL_OBSERVER, gray, None)  # type: ignore[arg-type]  # returns before using it
    return (time.perf_counter() - start) / n


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=15, help="interleaved repetitions per workload")
    ap.add_argument("--commands", type=int, default=0, help="whole `ahfd stitch` commands per mode")
    args = ap.parse_args(argv)
    pair = [read_image(SAMPLES / "pair" / f"image{k}.png") for k in (1, 2)]
    crops = sorted((SAMPLES / "panorama").glob("panorama_*.png"))
    names = [p.name for p in crops]
    jobs = {"pair": pair_job(pair), "stitch": stitch_job([read_image(p) for p in crops], names)}
    layouts: dict[str, dict[str, Any]] = {
        "pair": {"images": ("image1", "image2"), "pairs": ("pair",)},
        "stitch": {"images": names, "blueprint": functools.partial(stitch_blueprint, names)},
    }
    rerun_import = import_seconds()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        shared = make_observer(f"save:{folder / 'shared.rrd'}")
        for w, job in jobs.items():  # warm up: imports, thread pools, first allocations, rerun
            for mode in MODES:
                timed(job, mode, folder, -1, shared.scoped(f"warm-{w}"), layouts[w])
        times: dict[tuple[str, str], list[tuple[float, float]]] = {(w, m): [] for w in jobs for m in MODES}
        sizes = {}
        for r in range(args.repeat):
            for w, job in jobs.items():
                k = r % len(MODES)
                for m in MODES[k:] + MODES[:k]:
                    times[w, m].append(timed(job, m, folder, r, shared.scoped(w), layouts[w]))
                sizes[w] = (folder / f"run{r}.rrd").stat().st_size
                (folder / f"run{r}.rrd").unlink()
        shared.close()
        commands: dict[str, list[float]] = {"off": [], "save": []}
        for r in range(args.commands):
            for m in ("off", "save") if r % 2 == 0 else ("save", "off"):
                commands[m].append(command_seconds(m, folder, r))
    print(
        f"rerun overhead, {args.repeat} interleaved repetitions, cv2 threads {cv2.getNumThreads()}, "
        f"python {sys.version.split()[0]}, load average {os.getloadavg()[0]:.1f}"
    )
    print(
        f"{'workload':9s} {'mode':5s} {'median ms':>9s} {'min ms':>7s} {'median/off':>10s} {'min/off':>7s}"
        f" {'cpu ms':>7s} {'cpu/off':>7s} {'run/off':>7s}"
    )
    for w in jobs:
        wall = {m: [t for t, _ in times[w, m]] for m in MODES}
        cpu = {m: [c for _, c in times[w, m]] for m in MODES}
        off_med, off_min, off_cpu = (
            statistics.median(wall["off"]),
            min(wall["off"]),
            statistics.median(cpu["off"]),
        )
        for m in MODES:
            med, low, work = statistics.median(wall[m]), min(wall[m]), statistics.median(cpu[m])
            # the median of the per-repetition ratios: each against the off run beside it
            paired = statistics.median(t / o for t, o in zip(wall[m], wall["off"], strict=True))
            print(
                f"{w:9s} {m:5s} {med * 1e3:9.1f} {low * 1e3:7.1f} {med / off_med:10.3f} {low / off_min:7.3f}"
                f" {work * 1e3:7.1f} {work / off_cpu:7.3f} {paired:7.3f}"
            )
        print(f"{'':9s} recording size {sizes[w] / 1e6:.2f} MB")
    if args.commands:
        off, on = statistics.median(commands["off"]), statistics.median(commands["save"])
        print(
            f"`ahfd stitch samples/panorama`, {args.commands} runs per mode: off {off * 1e3:.0f} ms, "
            f"--rerun save: {on * 1e3:.0f} ms (x{on / off:.3f}, imports included)"
        )
    per_call = hook_seconds(pair[0])
    print(f"disabled hook call: {per_call * 1e9:.0f} ns (3 per extract)")
    print(f"one-time cost of logging on: import rerun {rerun_import * 1e3:.0f} ms (fresh interpreter)")


if __name__ == "__main__":
    main()
