"""Registration on ``registration/pairs.json`` beside OpenCV SIFT + RANSAC, in one run.

Success (issue 5): median TRE <= 5 px for retina and remote sensing, median rTRE <= 1.5 %
for histology. Prints one row per pair and a table per kind; ``--json`` keeps every row.

    python benchmarks/registration_pairs.py [--manifest PATH] [--only retina] [--json out.json]
        [--repeat N] [--against REV [--with-detector]] [--perturb noise,shift]

The machine's load moves absolute times between runs, so speed is compared as ratios within
one run (the summary also gives the CPU time of the whole process, every thread, which the
host's load moves less): ``--repeat N`` registers each pair N times (alternating the order of the methods)
and keeps the median time per pair; ``--against REV`` also registers each pair with the
``register`` package of an earlier commit (``git archive``, imported under another name)
and reports the median per-pair time ratio now / REV and every pair whose status changed or
whose TRE moved by more than 0.5 px. The old ``register`` runs on this checkout's ``ahfd``
unless ``--with-detector`` also takes the ``ahfd`` of REV (its imports rewritten to it).

``--perturb noise,shift`` (issue 16, item 4) registers each pair again with its moving image
perturbed below the noise (``bench.perturb``: +-1 grey level, seeded by the pair's name, or shifted
by 0.25 px with its points) and lists every pair whose status changed or whose median TRE moved by
more than 1 px.
"""

from __future__ import annotations

import argparse
import importlib
import json
import re
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import register
from bench.perturb import PERTURBATIONS, perturb
from infra.io import read_image
from register.io import read_points
from register.metrics import tre

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT.parent / "shared/data/registration/pairs.json"
#: A TRE that moves by more than this (px) between two versions is listed.
TRE_MOVED = 0.5
#: A perturbation below the noise may move the median TRE by at most this (px; issue 16).
STABLE_PX = 1.0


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


#: ``import ahfd`` / ``from ahfd...`` at the start of a line (the package's absolute imports of the detector).
_AHFD_IMPORT = re.compile(r"^(\s*)(import ahfd\b|from ahfd(?=[. ]))", re.MULTILINE)


def old_register(rev: str, into: Path, detector: bool = False) -> Callable[..., Any]:
    """``register.register`` as it was at ``rev`` (the package imports itself only relatively).

    With ``detector``, on the ``ahfd`` package of ``rev`` too (imported as ``ahfd_<rev>``: the old
    register's imports of ``ahfd`` are rewritten to it), so that a change of the detector is
    measured in the same process; else on this checkout's ``ahfd``.
    """
    packages = ["register", "ahfd"] if detector else ["register"]
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, *packages], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    suffix = "_" + "".join(c if c.isalnum() else "_" for c in rev)
    if detector:
        for module in (into / "register").rglob("*.py"):
            text = module.read_text()
            module.write_text(
                _AHFD_IMPORT.sub(
                    lambda m: (
                        f"{m[1]}import ahfd{suffix} as ahfd"
                        if m[2].startswith("import")
                        else f"{m[1]}from ahfd{suffix}"
                    ),
                    text,
                )
            )
        (into / "ahfd").rename(into / f"ahfd{suffix}")
    (into / "register").rename(into / f"register{suffix}")
    sys.path.insert(0, str(into))
    return importlib.import_module(f"register{suffix}").register


def _ours(fn: Callable[..., Any], fixed: np.ndarray, moving: np.ndarray, pts: Any) -> dict[str, Any]:
    r = fn(fixed, moving, points=pts)
    return {
        "status": r.status,
        "model": r.model,
        "hypothesis": r.hypothesis,
        "inliers": r.inliers,
        "local": r.local_warp is not None,
        "tre": r.tre.median,
        "rtre": r.tre.rtre,
    }


def _sift(fixed: np.ndarray, moving: np.ndarray, pts: Any) -> dict[str, Any]:
    h = sift_ransac(fixed, moving)
    e = tre(h, pts[0], pts[1], fixed.shape[:2]) if h is not None else None
    return {"tre": e.median if e else float("inf"), "rtre": e.rtre if e else float("inf")}


def run_pair(
    methods: dict[str, Callable[..., dict[str, Any]]],
    fixed: np.ndarray,
    moving: np.ndarray,
    pts: Any,
    repeat: int,
) -> dict[str, dict[str, Any]]:
    """Each method ``repeat`` times, in alternating order: its result and its median time.

    A result that differs between repeats is marked ``deterministic: False``.
    """
    out: dict[str, dict[str, Any]] = {}
    times: dict[str, list[float]] = {k: [] for k in methods}
    cpu: dict[str, list[float]] = {k: [] for k in methods}
    for i in range(repeat):
        for k in list(methods) if i % 2 == 0 else list(methods)[::-1]:
            t, c = time.perf_counter(), time.process_time()
            res = methods[k](fixed, moving, pts)
            times[k].append(time.perf_counter() - t)
            cpu[k].append(time.process_time() - c)
            if k in out and res != {a: b for a, b in out[k].items() if a != "deterministic"}:
                out[k]["deterministic"] = False
            out.setdefault(k, {**res, "deterministic": True})
    for k, v in times.items():
        out[k]["time"] = float(np.median(v))
        out[k]["cpu"] = float(np.median(cpu[k]))
    return out


def _print_row(name: str, kind: str, res: dict[str, dict[str, Any]]) -> None:
    o = res["now"]
    ok = success(kind, o["tre"], o["rtre"])
    line = (
        f"{name:24s} {o['status']:15s} {o['model']:11s}{'+tps' if o['local'] else '    '} "
        f"{o['hypothesis']:9s} inl {o['inliers']:5d} "
        f"TRE {o['tre']:8.2f} rTRE {100 * o['rtre']:6.2f}% {'OK ' if ok else 'bad'} {o['time']:5.2f}s"
    )
    if "old" in res:
        b = res["old"]
        line += f" | old {b['status']:15s} TRE {b['tre']:8.2f} {b['time']:5.2f}s"
    if "sift" in res:
        line += f" | SIFT TRE {res['sift']['tre']:8.2f} {res['sift']['time']:5.2f}s"
    if not all(r["deterministic"] for r in res.values()):
        line += " | NOT DETERMINISTIC"
    print(line, flush=True)


def _table(rows: list[dict[str, Any]], key: str, label: str) -> None:
    """The per-kind table of method ``key`` (``now`` or ``old``) beside SIFT + RANSAC."""
    print(
        f"\n{label}\n| kind | pairs | ours: success | ours: median TRE (px) | ours: median time (s) "
        "| SIFT+RANSAC: success | SIFT: median TRE (px) | SIFT: median time (s) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for kind in sorted({r["kind"] for r in rows}):
        rs = [r for r in rows if r["kind"] == kind]
        ours = sum(success(kind, r[key]["tre"], r[key]["rtre"]) for r in rs)
        line = (
            f"| {kind} | {len(rs)} | {ours} ({100 * ours / len(rs):.0f}%) "
            f"| {np.median([r[key]['tre'] for r in rs]):.2f} "
            f"| {np.median([r[key]['time'] for r in rs]):.2f} |"
        )
        if "sift" in rs[0]:
            s = sum(success(kind, r["sift"]["tre"], r["sift"]["rtre"]) for r in rs)
            line += (
                f" {s} ({100 * s / len(rs):.0f}%) | {np.median([r['sift']['tre'] for r in rs]):.2f} "
                f"| {np.median([r['sift']['time'] for r in rs]):.2f} |"
            )
        print(line)
    t = np.array([r[key]["time"] for r in rows])
    line = f"all {len(rows)} pairs: median time {np.median(t):.2f} s"
    if "sift" in rows[0]:
        st = np.array([r["sift"]["time"] for r in rows])
        line += f", SIFT + RANSAC {np.median(st):.2f} s: {np.median(t) / np.median(st):.2f}x"
        # CPU seconds of the whole process (every thread): less moved by the host's load than the
        # wall time, as both methods run on more than one core.
        c, sc = (float(np.median([r[m]["cpu"] for r in rows])) for m in (key, "sift"))
        line += f" (CPU time {c:.2f} s against {sc:.2f} s: {c / sc:.2f}x)"
    print(line)


def _compare(rows: list[dict[str, Any]], rev: str) -> None:
    """Per-pair time ratio now / ``rev`` and the pairs whose status or TRE changed."""
    ratio = np.array([r["now"]["time"] / r["old"]["time"] for r in rows])
    print(f"\nnow / {rev}: median per-pair time ratio {np.median(ratio):.3f}")
    for r in rows:
        a, b = r["now"], r["old"]
        if a["status"] != b["status"] or abs(a["tre"] - b["tre"]) > TRE_MOVED:
            print(
                f"changed: {r['name']}: {b['status']} TRE {b['tre']:.2f} -> {a['status']} TRE {a['tre']:.2f}"
            )


def _perturbed(
    names: list[str], fixed: np.ndarray, moving: np.ndarray, pts: Any, seed: int
) -> dict[str, dict[str, Any]]:
    """Ours on the moving image under each perturbation (its points moved with it)."""
    out = {}
    for name in names:
        changed, moved = perturb(name, moving, pts[1], seed)
        out[name] = _ours(register.register, fixed, changed, (pts[0], moved))
    return out


def held_changes(rows: list[dict[str, Any]], name: str) -> np.ndarray:
    """|TRE change| under perturbation ``name`` of the pairs whose status held and did not fail
    (a flip's change says nothing of how far a result moves)."""
    return np.array(
        [
            abs(r["now"]["tre"] - r["perturbed"][name]["tre"])
            for r in rows
            if r["now"]["status"] == r["perturbed"][name]["status"] != "failed"
        ]
    )


def _stability(rows: list[dict[str, Any]], names: list[str]) -> None:
    """Pairs whose status changed, or whose median TRE moved by more than STABLE_PX, per perturbation."""
    print(f"\nunder perturbations below the noise (status the same, TRE within {STABLE_PX:g} px):")
    for name in names:
        moved = []
        for r in rows:
            a, b = r["now"], r["perturbed"][name]
            if a["status"] != b["status"] or abs(a["tre"] - b["tre"]) > STABLE_PX:
                moved.append(f"{r['name']} ({a['status']} {a['tre']:.2f} -> {b['status']} {b['tre']:.2f} px)")
        shifts = np.array([abs(r["now"]["tre"] - r["perturbed"][name]["tre"]) for r in rows])
        held = held_changes(rows, name)
        print(
            f"{name} ({PERTURBATIONS[name].description}): {len(rows) - len(moved)}/{len(rows)} hold; "
            f"median |TRE change| {np.median(shifts):.3f} px; over the {len(held)} pairs whose status "
            f"held: {np.count_nonzero(held > TRE_MOVED)} moved by more than {TRE_MOVED:g} px, 90th "
            f"percentile of the change {np.percentile(held, 90) if len(held) else 0.0:.3f} px"
        )
        for line in moved:
            print(f"  moved: {line}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--manifest", type=Path, default=DEFAULT)
    ap.add_argument("--only", default="", help="Run pairs whose name starts with this.")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-sift", action="store_true")
    ap.add_argument("--repeat", type=int, default=1, help="Runs per pair and method (median time).")
    ap.add_argument("--against", metavar="REV", help="Also run the register package of this git revision.")
    ap.add_argument(
        "--with-detector",
        action="store_true",
        help="With --against: the ahfd package of REV too (to measure a change of the detector).",
    )
    ap.add_argument("--perturb", default="", help=f"Also register under these: {', '.join(PERTURBATIONS)}.")
    args = ap.parse_args()
    if args.with_detector and not args.against:
        ap.error("--with-detector needs --against REV")
    names = [n for n in args.perturb.split(",") if n]
    unknown = [n for n in names if n not in PERTURBATIONS]
    if unknown:
        ap.error(f"--perturb {','.join(unknown)}: choose from {', '.join(PERTURBATIONS)}")
    root = args.manifest.parent
    methods: dict[str, Callable[..., dict[str, Any]]] = {
        "now": lambda f, m, p: _ours(register.register, f, m, p)
    }
    with tempfile.TemporaryDirectory() as tmp:
        if args.against:
            old = old_register(args.against, Path(tmp), args.with_detector)
            methods["old"] = lambda f, m, p: _ours(old, f, m, p)
        if not args.no_sift:
            methods["sift"] = _sift
        rows: list[dict[str, Any]] = []
        for p in json.loads(args.manifest.read_text()):
            if not p["name"].startswith(args.only):
                continue
            fixed, moving = read_image(root / p["fixed"]), read_image(root / p["moving"])
            pts = (read_points(root / p["points_fixed"]), read_points(root / p["points_moving"]))
            res = run_pair(methods, fixed, moving, pts, args.repeat)
            _print_row(p["name"], p["kind"], res)
            row: dict[str, Any] = {"name": p["name"], "kind": p["kind"], **res}
            if names:
                # Seeded by the pair's name: its noise is the same whichever pairs the run holds.
                row["perturbed"] = _perturbed(names, fixed, moving, pts, seed=zlib.crc32(p["name"].encode()))
            rows.append(row)
    _table(rows, "now", "now")
    if args.against:
        _table(rows, "old", args.against)
        _compare(rows, args.against)
    if names:
        _stability(rows, names)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
