"""What ``--rerun`` costs: the demo pipeline with logging off, through NULL_OBSERVER, and recorded.

Two workloads, as the CLI runs them (reading the files is left out):

- ``pair``: extract samples/pair/image1.png and image2.png, match, fit a homography
  (``cli.run_pair`` minus the reading), and log the match;
- ``panorama``: extract each of samples/panorama/panorama_*.png (detection only:
  stitching does not exist yet).

Four modes per workload, interleaved within every repetition (rotating which goes
first) so that the machine's drift hits them alike:

- ``off``: ``ahfd.extract(image, config)``, no observer argument;
- ``null``: ``observer=NULL_OBSERVER.scoped(...)`` and the match hook, as the CLI
  calls them with ``--rerun off``;
- ``save``: what one command pays: a fresh ``save:PATH.rrd`` observer per run, opened
  (with the default blueprint), logged to and closed (flushed, renamed into place)
  inside the timing;
- ``log``: the logging alone: one ``save:`` observer open for the whole benchmark,
  each run logging to fresh entities (``run<k>/...``), so every run encodes and
  writes its own chunks as a command would.

The one-time costs of turning logging on (importing rerun, in a fresh interpreter)
and the cost of a disabled hook call are reported beside.

    python benchmarks/rerun_overhead.py [--repeat 15]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cli  # noqa: E402
from ahfd import AHFDConfig, MatchConfig, extract, match  # noqa: E402
from ahfd.observe import NULL_OBSERVER, Observer, log_match, log_preprocessed  # noqa: E402
from ahfd.rerun_observer import make_observer  # noqa: E402

MODES = ("off", "null", "save", "log")


def pair_job(images: list[np.ndarray]) -> Callable[[Observer | None], None]:
    """The demo's work on the sample pair, logging to ``observer`` (None = no argument at all)."""
    config, match_config, homography = AHFDConfig(), MatchConfig(), cli.HomographyConfig()

    def run(observer: Observer | None) -> None:
        if observer is None:
            f1, f2 = extract(images[0], config), extract(images[1], config)
        else:
            f1 = extract(images[0], config, observer=observer.scoped("detect/image1"))
            f2 = extract(images[1], config, observer=observer.scoped("detect/image2"))
        matches = match(f1, f2, match_config)
        fit = cli.estimate_homography(f1, f2, matches, homography)
        if observer is not None:
            log_match(
                observer.scoped("match/pair"), (images[0], images[1]), (f1, f2), matches, fit.H, fit.inliers
            )

    return run


def panorama_job(images: list[np.ndarray]) -> Callable[[Observer | None], None]:
    """Detection on every panorama image."""
    config = AHFDConfig()

    def run(observer: Observer | None) -> None:
        for k, image in enumerate(images, 1):
            if observer is None:
                extract(image, config)
            else:
                extract(image, config, observer=observer.scoped(f"detect/panorama_{k}"))

    return run


def timed(
    job: Callable[[Observer | None], None], mode: str, folder: Path, run: int, shared: Observer
) -> float:
    """Seconds of one run of ``job`` in ``mode``; ``save`` includes opening and closing the recording."""
    start = time.perf_counter()
    if mode == "off":
        job(None)
    elif mode == "null":
        job(NULL_OBSERVER)
    elif mode == "log":
        job(shared.scoped(f"run{run}"))
    else:
        with make_observer(f"save:{folder / f'run{run}.rrd'}") as observer:
            job(observer)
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
    args = ap.parse_args(argv)
    pair = [cli.read_image(cli.SAMPLES / "pair" / f"image{k}.png") for k in (1, 2)]
    panorama = [cli.read_image(p) for p in sorted((cli.SAMPLES / "panorama").glob("panorama_*.png"))]
    jobs = {"pair": pair_job(pair), "panorama": panorama_job(panorama)}
    rerun_import = import_seconds()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        shared = make_observer(f"save:{folder / 'shared.rrd'}")
        for w, job in jobs.items():  # warm up: imports, thread pools, first allocations, rerun
            for mode in MODES:
                timed(job, mode, folder, -1, shared.scoped(f"warm-{w}"))
        times = {(w, m): [] for w in jobs for m in MODES}
        sizes = {}
        for r in range(args.repeat):
            for w, job in jobs.items():
                k = r % len(MODES)
                for m in MODES[k:] + MODES[:k]:
                    times[w, m].append(timed(job, m, folder, r, shared.scoped(w)))
                sizes[w] = (folder / f"run{r}.rrd").stat().st_size
                (folder / f"run{r}.rrd").unlink()
        shared.close()
    print(
        f"rerun overhead, {args.repeat} interleaved repetitions, cv2 threads {cv2.getNumThreads()}, "
        f"python {sys.version.split()[0]}"
    )
    print(
        f"{'workload':10s} {'mode':5s} {'median ms':>10s} {'min ms':>8s} {'median/off':>11s} {'min/off':>8s}"
    )
    for w in jobs:
        off_med, off_min = statistics.median(times[w, "off"]), min(times[w, "off"])
        for m in MODES:
            med, low = statistics.median(times[w, m]), min(times[w, m])
            ratios = f"{med / off_med:11.3f} {low / off_min:8.3f}"
            print(f"{w:10s} {m:5s} {med * 1e3:10.1f} {low * 1e3:8.1f} {ratios}")
        print(f"{'':10s} recording size {sizes[w] / 1e6:.2f} MB")
    per_call = hook_seconds(pair[0])
    print(f"disabled hook call: {per_call * 1e9:.0f} ns (3 per extract)")
    print(f"one-time cost of logging on: import rerun {rerun_import * 1e3:.0f} ms (fresh interpreter)")


if __name__ == "__main__":
    main()
