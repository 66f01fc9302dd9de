"""How fast the ``ahfd`` command starts and stitches, as processes, against its yardsticks.

Usage (from any folder; ``--repeat 3`` for a quicker look)::

    python benchmarks/cli_startup.py [--repeat 7] [--data ../shared/data/panorama] [--sets boat,barcode]
                                     [--help-only] [--no-breakdown]

(a) ``ahfd --help`` against ``python -c "import typer, numpy, cv2"``;
(b) ``ahfd stitch`` of the sample panorama (``samples/panorama``) and of each set of
``../shared/data/panorama/sets.json`` (its mode and masks), as a process that reads the
images and writes the panorama, against a five-line ``cv2.Stitcher`` script that does the
same (read, stitch in the set's mode with the set's masks, write).

Every pair of processes runs ``--repeat`` times, alternating which goes first (the machine
is shared: each pair sees the same load); each side's median is reported, with the ratio of
the medians, the median of the paired ratios, and for (b) the ratio of the totals over the
sets. For (b), one more instrumented ``ahfd stitch`` per set splits its time into the
interpreter's start (``python -c pass``), the imports of the command, the loading of the
compiled kernels (a first ``ahfd.extract`` of a 64 x 64 image minus a second one) and the
work (the command itself, run in the same process once the kernels are in).

The ``ahfd`` process is the console script of this interpreter's environment with this
checkout first on ``PYTHONPATH`` (or ``python -c "from cli import main; main()"`` when the
script is missing).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The public panorama sets, beside the checkout.
DATA = ROOT.parent / "shared" / "data" / "panorama"
#: The yardstick of ``ahfd --help``.
IMPORTS = [sys.executable, "-c", "import typer, numpy, cv2"]
#: The yardstick of ``ahfd stitch``: read, stitch in the set's mode (with its masks), write.
OPENCV_STITCH = """\
import sys, cv2
mode, out, images, masks = sys.argv[1], sys.argv[2], sys.argv[3].split(","), sys.argv[4:]
stitcher = cv2.Stitcher.create(cv2.Stitcher_PANORAMA if mode == "panorama" else cv2.Stitcher_SCANS)
inputs = [[cv2.imread(p) for p in images]] + ([[cv2.imread(m, 0) for m in masks]] if masks else [])
status, pano = stitcher.stitch(*inputs)
sys.exit(status) if status != cv2.Stitcher_OK else cv2.imwrite(out, pano)
"""
#: ``ahfd stitch`` in one process, run with ``-X importtime``, phases marked on stderr.
BREAKDOWN = """\
import sys, time
def mark(phase):
    sys.stderr.write(f"@@ {phase} {time.perf_counter()}\\n")
    sys.stderr.flush()
mark("import")
import cli.commands.stitch
mark("kernels")
import numpy as np
import ahfd
tiny = (np.random.default_rng(0).random((64, 64)) * 255).astype(np.uint8)
ahfd.extract(tiny)
mark("tiny")
ahfd.extract(tiny)
mark("work")
import cli
code = cli.app(sys.argv[1:], prog_name="ahfd", standalone_mode=False)
mark("end")
sys.exit(code)
"""


@dataclass(frozen=True)
class StitchSet:
    """One set to stitch: its images (in order), mode and masks (one per image, or none)."""

    name: str
    mode: str
    images: tuple[Path, ...]
    masks: tuple[Path, ...] = ()


def environment() -> dict[str, str]:
    """This process's environment with the checkout first on ``PYTHONPATH``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


def ahfd_command() -> list[str]:
    """How a user starts ``ahfd``: the console script of this environment."""
    script = Path(sys.executable).parent / "ahfd"
    return [str(script)] if script.is_file() else [sys.executable, "-c", "from cli import main; main()"]


def run(argv: Sequence[str], env: dict[str, str]) -> float:
    """Wall time of one process (seconds); raises with its stderr when it fails."""
    start = time.perf_counter()
    done = subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(
            f"{' '.join(map(str, argv[:4]))} ... exited {done.returncode}: {done.stderr[-800:]}"
        )
    return elapsed


@dataclass(frozen=True)
class Paired:
    """Paired process times of ``ours`` and of its ``yardstick``."""

    ours: tuple[float, ...]
    yardstick: tuple[float, ...]

    @property
    def ratio(self) -> float:
        """Ratio of the medians."""
        return statistics.median(self.ours) / statistics.median(self.yardstick)

    @property
    def paired_ratio(self) -> float:
        """Median of the per-pair ratios."""
        return statistics.median(a / b for a, b in zip(self.ours, self.yardstick, strict=True))


def paired(ours: Sequence[str], yardstick: Sequence[str], repeat: int, env: dict[str, str]) -> Paired:
    """``repeat`` alternating pairs of runs (one warm-up pair first, not counted)."""
    run(ours, env), run(yardstick, env)  # disk cache and compiled-kernel cache
    a: list[float] = []
    b: list[float] = []
    for i in range(repeat):
        if i % 2 == 0:
            a.append(run(ours, env))
            b.append(run(yardstick, env))
        else:
            b.append(run(yardstick, env))
            a.append(run(ours, env))
    return Paired(tuple(a), tuple(b))


def stitch_sets(data: Path, names: Sequence[str] | None) -> list[StitchSet]:
    """The sample panorama, then every set of ``data/sets.json`` (those of ``names`` if given)."""
    sample = sorted((ROOT / "samples" / "panorama").glob("panorama_*.png"))
    found = [StitchSet("samples/panorama", "panorama", tuple(sample))]
    manifest = data / "sets.json"
    if manifest.is_file():
        for entry in json.loads(manifest.read_text(encoding="utf-8")):
            found.append(
                StitchSet(
                    entry["name"],
                    entry.get("mode", "panorama"),
                    tuple(data / p for p in entry["images"]),
                    tuple(data / p for p in entry.get("masks", [])),
                )
            )
    else:
        print(f"({manifest} not found: the sample panorama only)", file=sys.stderr)
    return [s for s in found if names is None or s.name in names]


def stitch_commands(entry: StitchSet, folder: Path, script: Path) -> tuple[list[str], list[str], list[str]]:
    """``ahfd stitch`` (as a user types it), its breakdown arguments, and the OpenCV script's command."""
    suffix = entry.images[0].suffix
    ours = [*map(str, entry.images), "--mode", entry.mode, "-o", str(folder / f"ours{suffix}"), "--force"]
    ours += [a for m in entry.masks for a in ("--mask", str(m))]
    theirs = [sys.executable, str(script), entry.mode, str(folder / f"opencv{suffix}")]
    theirs += [",".join(map(str, entry.images)), *map(str, entry.masks)]
    return [*ahfd_command(), "stitch", *ours], ["stitch", *ours], theirs


def phases(stderr: str) -> dict[str, float]:
    """Seconds per phase of a :data:`BREAKDOWN` run, and the top-level imports within each."""
    marks: dict[str, float] = {}
    imports: dict[str, float] = {}
    phase = "start"
    for line in stderr.splitlines():
        if line.startswith("@@ "):
            _, phase, at = line.split()
            marks[phase] = float(at)
        elif line.startswith("import time:") and "|" in line:
            _, cumulative, name = line.split("|")
            if not name[1:2].isspace() and cumulative.strip().isdigit():  # top level only
                imports[phase] = imports.get(phase, 0.0) + int(cumulative) / 1e6
    lazy = imports.get("work", 0.0)
    tiny = marks["work"] - marks["tiny"]
    return {
        "import": marks["kernels"] - marks["import"] + lazy,
        "kernels": marks["tiny"] - marks["kernels"] - tiny,
        "work": marks["end"] - marks["work"] - lazy,
    }


def breakdown(args: Sequence[str], env: dict[str, str], runs: int) -> dict[str, float]:
    """Median over ``runs`` instrumented ``ahfd stitch`` runs: imports, kernel load and work, in seconds.

    Imports are those before the command and those the command makes on its way (timed by
    ``-X importtime``); the kernel load is a first ``ahfd.extract`` of a 64 x 64 image less a
    second one (numba's import included); the work is the command less its imports.
    """
    found = []
    for _ in range(runs):
        argv = [sys.executable, "-X", "importtime", "-c", BREAKDOWN, *args]
        done = subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"the breakdown of ahfd {' '.join(args[:2])} ... exited {done.returncode}")
        found.append(phases(done.stderr))
    return {k: statistics.median(f[k] for f in found) for k in found[0]}


def report_help(repeat: int, env: dict[str, str]) -> None:
    result = paired([*ahfd_command(), "--help"], IMPORTS, repeat, env)
    print(f"(a) ahfd --help vs python -c 'import typer, numpy, cv2' (median of {repeat}, paired)")
    ours, theirs = statistics.median(result.ours), statistics.median(result.yardstick)
    print(
        f"    ahfd --help {ours:.3f} s, imports {theirs:.3f} s: ratio {result.ratio:.2f}x "
        f"(median of paired ratios {result.paired_ratio:.2f}x; target <= 1.5x)"
    )


def report_stitch(sets: Sequence[StitchSet], repeat: int, env: dict[str, str], split: bool) -> None:
    start = statistics.median(run([sys.executable, "-c", "pass"], env) for _ in range(5))
    print(f"(b) ahfd stitch vs a five-line cv2.Stitcher script, as processes (median of {repeat}, paired)")
    header = f"    {'set':18} {'images':>6} {'mode':9} {'ahfd s':>8} {'cv2 s':>8} {'ratio':>6} {'paired':>6}"
    if split:
        header += f" | {'start':>5} {'import':>6} {'kernels':>7} {'work':>6} {'rest':>5}"
    print(header)
    totals = [0.0, 0.0]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        script = folder / "opencv_stitch.py"
        script.write_text(OPENCV_STITCH)
        for entry in sets:
            ours, args, theirs = stitch_commands(entry, folder, script)
            result = paired(ours, theirs, repeat, env)
            a, b = statistics.median(result.ours), statistics.median(result.yardstick)
            totals[0] += a
            totals[1] += b
            line = (
                f"    {entry.name:18} {len(entry.images):>6} {entry.mode:9} {a:8.2f} {b:8.2f} "
                f"{result.ratio:5.2f}x {result.paired_ratio:5.2f}x"
            )
            if split:
                parts = breakdown(args, env, max(1, min(3, repeat)))
                rest = a - start - parts["import"] - parts["kernels"] - parts["work"]
                split_s = (start, parts["import"], parts["kernels"], parts["work"], rest)
                line += " | " + " ".join(f"{v:{w}.2f}" for v, w in zip(split_s, (5, 6, 7, 6, 5), strict=True))
            print(line, flush=True)
    ratio = totals[0] / totals[1]
    print(f"    total over the sets: ahfd {totals[0]:.2f} s, cv2 {totals[1]:.2f} s: {ratio:.2f}x")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="Pairs of runs per comparison (median).")
    parser.add_argument("--data", type=Path, default=DATA, help="Folder of sets.json.")
    parser.add_argument("--sets", help="Comma-separated set names (samples/panorama is the sample).")
    parser.add_argument("--help-only", action="store_true", help="Only (a), ahfd --help.")
    parser.add_argument("--no-breakdown", action="store_true", help="Skip the import/kernels/work split.")
    args = parser.parse_args()
    env = environment()
    report_help(args.repeat, env)
    if not args.help_only:
        names = args.sets.split(",") if args.sets else None
        report_stitch(stitch_sets(args.data, names), args.repeat, env, not args.no_breakdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
