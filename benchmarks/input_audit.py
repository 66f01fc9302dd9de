"""Every bad or unusual input, tried as a new user would: one ``ahfd`` process per case, classified.

Usage (from any folder)::

    python benchmarks/input_audit.py [--jobs 2] [--only KIND,...] [--json OUT.json] [--show crash,unclear]

The cases (a few hundred) cover the kinds of issue 15: missing, empty, truncated and
mislabelled files; every dtype and layout; odd sizes; odd paths and names; outputs that
cannot be written or that name an input; invalid option values (NaN, infinities, negative,
zero, huge, text) and choices not in their table; manifests and points files in odd
encodings and layouts; resumed batches; kills mid-run (SIGTERM, SIGINT). Each runs as
``python -m ahfd ARGS`` (this checkout first on ``PYTHONPATH``) in a folder of its own, and
gets one outcome, the first that applies:

- ``crash``: a traceback on stdout or stderr, an exit code outside the documented ones
  (0, 1, 2, 130, 143), or a death by signal;
- ``leftovers``: a file in the folder that is neither an input nor a declared output (an
  error exit, 2, may leave no declared output either), or an input changed;
- ``unclear``: a failing exit without exactly one ``ahfd: error:`` line, or one that does not
  name what the case expects (the option as typed, the file as typed);
- ``wrong``: the case's own check of the result failed (silently wrong where checkable);
- ``unexpected``: a valid input refused, or a bad one accepted;
- ``ok`` (a valid input worked) or ``error`` (a bad one got one clear error).

The table gives each kind's count and outcomes; ``--json`` writes every case with its
command, exit code, outcome and the reason.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import stat
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import skimage.data
import tifffile

#: The checkout whose ``ahfd`` is tried (``--root``; this one by default).
ROOT = Path(__file__).resolve().parents[1]
#: Exit codes the command line documents (cli.console.EXIT_CODES).
DOCUMENTED = (0, 1, 2, 130, 143)
TRACEBACK = re.compile(r"Traceback \(most recent call last\)|^\s*File \".*\", line \d+|╭─+ Traceback", re.M)
#: Outcomes in the table's order.
OUTCOMES = ("ok", "error", "unexpected", "wrong", "unclear", "leftovers", "crash")
BAD = ("unexpected", "wrong", "unclear", "leftovers", "crash")

Setup = Callable[[Path], None]


@dataclass
class Case:
    """One command line to try.

    Attributes
    ----------
    kind : str
        The kind of input (the table's rows).
    name : str
        What this case tries.
    args : list of str
        ``ahfd`` arguments, relative to the case's folder.
    expect : {"ok", "error", "either"}
        Whether the input is valid (exit 0 or 1 expected), bad (exit 2), or either is right.
    setup : callable
        Writes the case's inputs into its folder.
    outputs : tuple of str
        Declared outputs (relative paths or folder names); anything else new is a leftover.
    names : tuple of str
        Words the error line must hold (the option or the file as typed).
    check : callable, optional
        ``check(folder, stdout, stderr) -> reason or None`` on a success: a silently wrong result.
    kill : (signal, seconds), optional
        Send this signal after this delay.
    codes : tuple of int, optional
        The exit codes that are right (default: from ``expect``).
    """

    kind: str
    name: str
    args: list[str]
    expect: str
    setup: Setup
    outputs: tuple[str, ...] = ()
    names: tuple[str, ...] = ()
    check: Callable[[Path, str, str], str | None] | None = None
    kill: tuple[int, float] | None = None
    codes: tuple[int, ...] | None = None


@dataclass
class Outcome:
    case: Case
    code: int
    outcome: str
    reason: str
    stdout: str = ""
    stderr: str = ""
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------ images


def _resize(image: np.ndarray, w: int, h: int) -> np.ndarray:
    return cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)


CAMERA = _resize(skimage.data.camera(), 128, 128)
SHIFTED = np.roll(CAMERA, (4, 6), (0, 1))
ASTRO = cv2.cvtColor(_resize(skimage.data.astronaut(), 128, 128), cv2.COLOR_RGB2BGR)
PANORAMA = [ROOT / "samples" / "panorama" / f"panorama_{k}.png" for k in (1, 2, 3)]


def _png(path: Path, image: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise RuntimeError(f"cannot write {path}")


def _tif(path: Path, image: np.ndarray, **kw: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tifffile.imwrite(path, image, **kw)


def files(**made: Callable[[Path], None]) -> Setup:
    """A setup writing ``{name: writer(path)}`` (``__`` in a keyword stands for ``.``)."""

    def setup(folder: Path) -> None:
        for name, write in made.items():
            write(folder / name.replace("__", "."))

    return setup


def both(*setups: Setup) -> Setup:
    def setup(folder: Path) -> None:
        for s in setups:
            s(folder)

    return setup


def image(array: np.ndarray) -> Callable[[Path], None]:
    return lambda p: _png(p, array)


def tif(array: np.ndarray, **kw: object) -> Callable[[Path], None]:
    return lambda p: _tif(p, array, **kw)


def raw(data: bytes) -> Callable[[Path], None]:
    def write(p: Path) -> None:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)

    return write


def text(content: str, encoding: str = "utf-8") -> Callable[[Path], None]:
    return raw(content.encode(encoding))


def copy(source: Path) -> Callable[[Path], None]:
    return raw(source.read_bytes())


PAIR = files(a__png=image(CAMERA), b__png=image(SHIFTED))
PNG_BYTES = cv2.imencode(".png", CAMERA)[1].tobytes()
JPG_BYTES = cv2.imencode(".jpg", CAMERA)[1].tobytes()
_buf = Path(tempfile.mkdtemp()) / "t.tif"
tifffile.imwrite(_buf, CAMERA)
TIF_BYTES = _buf.read_bytes()


def transform_json(folder: Path) -> None:
    """A translation transform.json for 128 x 128 images, as ``ahfd register --transform`` writes it."""
    doc = {
        "ahfd_version": "0.1.0",
        "schema_version": 1,
        "model": "translation",
        "matrix": [[1.0, 0.0, 3.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]],
        "fixed_size": [128, 128],
        "moving_size": [128, 128],
    }
    (folder / "t.json").write_text(json.dumps(doc))


# ------------------------------------------------------------------------------ checks


def keypoints_at_least(n: int) -> Callable[[Path, str, str], str | None]:
    def check(folder: Path, out: str, err: str) -> str | None:
        found = re.search(r"(\d+) keypoints", out)
        if found is None:
            return "no keypoint count in the summary"
        return None if int(found.group(1)) >= n else f"{found.group(1)} keypoints (expected >= {n})"

    return check


def image_like(name: str, dtype: str | None = None, channels: int | None = None) -> Callable[..., str | None]:
    def check(folder: Path, out: str, err: str) -> str | None:
        path = folder / name
        if not path.is_file():
            return f"{name} not written"
        data = tifffile.imread(path) if path.suffix in (".tif", ".tiff") else cv2.imread(str(path), -1)
        if data is None:
            return f"{name} does not read back"
        if dtype is not None and data.dtype != np.dtype(dtype):
            return f"{name} is {data.dtype}, expected {dtype}"
        if channels is not None and (1 if data.ndim == 2 else data.shape[2]) != channels:
            return f"{name} has {data.shape} channels, expected {channels}"
        return None

    return check


def says(word: str) -> Callable[[Path, str, str], str | None]:
    def check(folder: Path, out: str, err: str) -> str | None:
        return None if word in out + err else f"the output does not say {word!r}"

    return check


# ------------------------------------------------------------------------------ the cases

BAD_NUMBERS = ("nan", "inf", "-1", "0", "1e308", "abc")


def option_cases() -> list[Case]:
    """Every numeric option of every command with values that are not numbers a user means."""
    cases: list[Case] = []
    numeric = {
        ("detect", "a.png"): [
            "--max-keypoints",
            "--sigma",
            "--entropy-threshold",
            "--block-size",
            "--fast-threshold",
            "--hessian-threshold",
            "--octaves",
            "--threads",
        ],
        ("match", "a.png", "b.png"): [
            "--ratio",
            "--max-ratio",
            "--min-matches",
            "--reproj-threshold",
            "--min-inliers",
        ],
        ("stitch", "a.png", "b.png", "-o", "p.png"): [
            "--work-megapix",
            "--compose-megapix",
            "--range-width",
            "--blend-strength",
        ],
        ("register", "a.png", "b.png"): [
            "--channel",
            "--match-megapix",
            "--ransac-threshold",
            "--min-inliers",
            "--confident-inliers",
            "--seed",
            "--level",
        ],
    }
    for base, flags in numeric.items():
        for flag in flags:
            for value in BAD_NUMBERS:
                # 0 and huge values are valid for some flags: either answer is right, but never a
                # crash, an unclear message or a file left behind
                expect = "either" if value in ("0", "1e308") else "error"
                outputs = ("p.png",) if base[0] == "stitch" else ()
                cases.append(
                    Case(
                        "option values",
                        f"{base[0]} {flag} {value!r}",
                        [*base, flag, value],
                        expect,
                        PAIR,
                        outputs=outputs,
                        names=(flag,) if expect == "error" else (),
                    )
                )
    huge = {
        ("detect", "a.png"): [
            "--sigma 1e6",
            "--entropy-threshold 1e300",
            "--hessian-threshold 1e300",
            "--threads 100000",
            "--block-size 100000000",
            "--max-keypoints 99999999999999999999",
        ],
        ("register", "a.png", "b.png"): ["--seed 99999999999999999999999", "--seed 4294967296"],
        ("transform", "export", "t.json", "-o", "e.tfm"): ["--field-step 0", "--field-step 1e3"],
    }
    for base, extras in huge.items():
        for extra in extras:
            flag = extra.split()[0]
            setup = both(PAIR, transform_json)
            cases.append(
                Case(
                    "option values",
                    f"{base[0]} {extra}",
                    [*base, *extra.split()],
                    "either",
                    setup,
                    outputs=("e.tfm",),
                    names=(flag,),
                    check=keypoints_at_least(1) if base[0] == "detect" else None,
                )
            )
    return cases


CHOICES = {
    "detect": ["--corners", "--descriptor", "--contrast"],
    "match": ["--estimator"],
    "stitch": ["--mode", "--warper", "--exposure", "--seam-finder", "--blender", "--tiled"],
    "register": ["--model", "--modality", "--refine", "--local", "--tiled"],
}


def choice_cases() -> list[Case]:
    base = {
        "detect": ["a.png"],
        "match": ["a.png", "b.png"],
        "stitch": ["a.png", "b.png", "-o", "p.png"],
        "register": ["a.png", "b.png"],
    }
    cases = []
    for command, flags in CHOICES.items():
        for flag in flags:
            for value in ("bogus", "", "SPHERICAL" if command == "stitch" else "FAST"):
                cases.append(
                    Case(
                        "choices",
                        f"{command} {flag} {value!r}",
                        [command, *base[command], flag, value],
                        "error",
                        PAIR,
                        names=(flag,),
                    )
                )
    cases.append(
        Case(
            "choices",
            "bench --methods bogus",
            ["bench", "--methods", "bogus", "--quick", "-o", "bb"],
            "either",
            PAIR,
            outputs=("bb",),
        )
    )
    cases.append(
        Case(
            "choices",
            "--rerun bogus",
            ["detect", "a.png", "--rerun", "bogus"],
            "error",
            PAIR,
            names=("--rerun",),
        )
    )
    cases.append(
        Case(
            "choices",
            "--rerun save:x.txt",
            ["detect", "a.png", "--rerun", "save:x.txt"],
            "error",
            PAIR,
            names=("--rerun",),
        )
    )
    cases.append(Case("choices", "unknown command", ["detcet", "a.png"], "error", PAIR, names=("detect",)))
    cases.append(
        Case(
            "choices",
            "unknown option",
            ["detect", "a.png", "--sigmaa", "1"],
            "error",
            PAIR,
            names=("--sigmaa",),
        )
    )
    return cases


#: How each command takes one image (``{}``: the image's path), its declared outputs.
IMAGE_COMMANDS: dict[str, tuple[list[str], tuple[str, ...]]] = {
    "detect": (["detect", "{}", "-o", "k.json"], ("k.json",)),
    "match": (["match", "{}", "a.png", "-o", "m.json"], ("m.json",)),
    "register": (["register", "a.png", "{}", "-o", "w.tif", "--report", "r.json"], ("w.tif", "r.json")),
    "stitch": (["stitch", "a.png", "{}", "-o", "p.png"], ("p.png",)),
    "apply": (["transform", "apply", "t.json", "{}", "-o", "w.png"], ("w.png",)),
}


def _per_command(
    kind: str,
    name: str,
    file: str,
    write: Callable[[Path], None],
    expect: str,
    commands: Sequence[str] = tuple(IMAGE_COMMANDS),
    check_by: dict | None = None,
) -> list[Case]:
    cases = []
    for command in commands:
        template, outputs = IMAGE_COMMANDS[command]
        args = [a.replace("{}", file) for a in template]
        setup = both(PAIR, transform_json, files(**{file.replace(".", "__"): write}))
        cases.append(
            Case(
                kind,
                f"{command}: {name}",
                args,
                expect,
                setup,
                outputs=outputs,
                names=(file,),
                check=(check_by or {}).get(command),
            )
        )
    return cases


def file_cases() -> list[Case]:
    cases: list[Case] = []
    for command in IMAGE_COMMANDS:
        template, outputs = IMAGE_COMMANDS[command]
        args = [a.replace("{}", "missing.png") for a in template]
        cases.append(
            Case(
                "missing files",
                f"{command}: no such file",
                args,
                "error",
                both(PAIR, transform_json),
                outputs=outputs,
                names=("missing.png",),
            )
        )
        args = [a.replace("{}", "folder") for a in template]
        cases.append(
            Case(
                "missing files",
                f"{command}: a folder",
                args,
                "either" if command == "stitch" else "error",
                both(PAIR, transform_json, lambda f: (f / "folder").mkdir()),
                outputs=outputs,
                names=("folder",),
            )
        )
    more = [
        (["register", "a.png", "b.png", "--fixed-mask", "missing.png"], "missing.png"),
        (["register", "a.png", "b.png", "--points-fixed", "nf.csv", "--points-moving", "nm.csv"], "nf.csv"),
        (
            ["stitch", "a.png", "b.png", "-o", "p.png", "--mask", "missing.png", "--mask", "a.png"],
            "missing.png",
        ),
        (["stitch", "a.png", "b.png", "-o", "p.png", "--mask", "a.png=missing.png"], "missing.png"),
        (["stitch", "nofolder", "-o", "p.png"], "nofolder"),
        (["register-batch", "missing.json", "-o", "out"], "missing.json"),
        (["transform", "apply", "missing.json", "a.png", "-o", "w.png"], "missing.json"),
        (["transform", "points", "t.json", "missing.csv", "-o", "p.csv"], "missing.csv"),
        (["transform", "export", "missing.json", "-o", "e.tfm"], "missing.json"),
        (["transform", "apply", "t.json", "a.png", "-o", "w.png", "--like", "missing.png"], "missing.png"),
        (["bench", "--quick", "--images", "nofolder", "-o", "bb"], "nofolder"),
        (["bench", "--quick", "--manifest", "missing.json", "-o", "bb"], "missing.json"),
    ]
    for args, name in more:
        cases.append(
            Case(
                "missing files",
                " ".join([*args[:1], name]),
                args,
                "error",
                both(PAIR, transform_json),
                names=(name,),
            )
        )
    # Empty, truncated and mislabelled files.
    for suffix in (".png", ".jpg", ".tif"):
        cases += _per_command("empty files", f"empty {suffix}", f"empty{suffix}", raw(b""), "error")
    for suffix, data in ((".png", PNG_BYTES), (".jpg", JPG_BYTES), (".tif", TIF_BYTES)):
        cases += _per_command(
            "truncated files",
            f"{suffix} cut at half",
            f"cut{suffix}",
            raw(data[: len(data) // 2]),
            "either" if suffix == ".jpg" else "error",
            commands=("detect", "register", "stitch"),
        )
        cases += _per_command(
            "truncated files",
            f"{suffix} header only",
            f"head{suffix}",
            raw(data[:40]),
            "error",
            commands=("detect", "register"),
        )
    mislabelled = [
        ("png named .jpg", "x.jpg", raw(PNG_BYTES), "ok"),
        ("jpeg named .png", "x.png", raw(JPG_BYTES), "ok"),
        ("tiff named .png", "x.png", raw(TIF_BYTES), "ok"),
        ("text named .png", "x.png", text("hello\n"), "error"),
        ("json named .tif", "x.tif", text('{"a": 1}'), "error"),
        ("zeros named .png", "x.png", raw(bytes(5000)), "error"),
    ]
    for name, file, write, expect in mislabelled:
        cases += _per_command("mislabelled files", name, file, write, expect, commands=("detect", "register"))
    cases += [
        Case(
            "mislabelled files",
            "image as transform.json",
            ["transform", "apply", "a.png", "b.png", "-o", "w.png"],
            "error",
            PAIR,
            names=("a.png",),
        ),
        Case(
            "mislabelled files",
            "image as manifest",
            ["register-batch", "a.png", "-o", "out"],
            "error",
            PAIR,
            names=("a.png",),
        ),
        Case(
            "mislabelled files",
            "json list as transform",
            ["transform", "export", "l.json", "-o", "e.tfm"],
            "error",
            both(PAIR, files(l__json=text("[1, 2]"))),
            names=("l.json",),
        ),
        Case(
            "mislabelled files",
            "transform without matrix",
            ["transform", "export", "l.json", "-o", "e.tfm"],
            "error",
            both(PAIR, files(l__json=text('{"model": "affine"}'))),
            names=("l.json",),
        ),
        Case(
            "mislabelled files",
            "transform with NaN matrix",
            ["transform", "export", "l.json", "-o", "e.tfm"],
            "error",
            both(
                PAIR,
                files(
                    l__json=text(
                        '{"model": "affine", "matrix": [[NaN,0,0],[0,1,0],[0,0,1]], "fixed_size": [9,9], '
                        '"moving_size": [9,9]}'
                    )
                ),
            ),
            names=("l.json",),
        ),
    ]
    return cases


def _u16(a: np.ndarray) -> np.ndarray:
    return a.astype(np.uint16) * 257


def dtype_cases() -> list[Case]:
    gray, bgr = CAMERA, ASTRO
    bgra = np.dstack([bgr, np.full(bgr.shape[:2], 255, np.uint8)])
    layouts = [
        ("uint8 grey png", "i.png", image(gray), "ok"),
        ("uint8 BGR png", "i.png", image(bgr), "ok"),
        ("uint8 BGRA png", "i.png", image(bgra), "ok"),
        ("uint16 grey png", "i.png", image(_u16(gray)), "ok"),
        ("uint16 holding 0..255", "i.png", image(gray.astype(np.uint16)), "ok"),
        ("uint16 BGR tif", "i.tif", tif(_u16(bgr)), "ok"),
        ("float32 [0,1] tif", "i.tif", tif(gray.astype(np.float32) / 255), "ok"),
        ("float32 0..255 tif", "i.tif", tif(gray.astype(np.float32)), "ok"),
        ("float64 tif", "i.tif", tif(gray.astype(np.float64) / 255), "ok"),
        (
            "float32 with NaN",
            "i.tif",
            tif(np.where(gray > 250, np.nan, gray / 255.0).astype(np.float32)),
            "error",
        ),
        (
            "float32 with inf",
            "i.tif",
            tif(np.where(gray > 250, np.inf, gray / 255.0).astype(np.float32)),
            "error",
        ),
        ("int16 tif", "i.tif", tif(gray.astype(np.int16) - 100), "either"),
        ("int32 tif", "i.tif", tif(gray.astype(np.int32)), "either"),
        ("uint32 tif", "i.tif", tif(gray.astype(np.uint32)), "either"),
        ("int8 tif", "i.tif", tif((gray // 2).astype(np.int8)), "either"),
        ("bool tif", "i.tif", tif(gray > 128), "either"),
        ("float16 tif", "i.tif", tif(gray.astype(np.float16) / 255), "either"),
        ("complex tif", "i.tif", tif(gray.astype(np.complex64)), "error"),
        (
            "2-channel tif",
            "i.tif",
            tif(np.dstack([gray, gray]), photometric="minisblack", planarconfig="contig"),
            "either",
        ),
        (
            "5-channel tif",
            "i.tif",
            tif(np.dstack([gray] * 5), photometric="minisblack", planarconfig="contig"),
            "either",
        ),
        (
            "planar RGB tif",
            "i.tif",
            tif(np.moveaxis(bgr, 2, 0), photometric="rgb", planarconfig="separate"),
            "ok",
        ),
        ("3-page stack tif", "i.tif", tif(np.stack([gray] * 3), photometric="minisblack"), "either"),
        ("all-black png", "i.png", image(np.zeros_like(gray)), "either"),
        ("constant 16-bit", "i.png", image(np.full_like(_u16(gray), 4000)), "either"),
        (
            "1-bit png (palette)",
            "i.png",
            raw(
                cv2.imencode(".png", (gray > 128).astype(np.uint8) * 255, [cv2.IMWRITE_PNG_BILEVEL, 1])[
                    1
                ].tobytes()
            ),
            "ok",
        ),
        ("grey jpeg", "i.jpg", image(gray), "ok"),
        ("webp", "i.webp", image(bgr), "ok"),
        ("bmp", "i.bmp", image(bgr), "ok"),
    ]
    cases = []
    for name, file, write, expect in layouts:
        checks = {"detect": keypoints_at_least(20)} if expect == "ok" and "black" not in name else {}
        cases += _per_command(
            "dtypes and layouts", name, file, write, expect, commands=("detect", "register"), check_by=checks
        )
    # The value range comes from the data: 16-bit holding 8-bit values gives an 8-bit image's keypoints.
    cases.append(
        Case(
            "dtypes and layouts",
            "detect: 10-bit values in uint16",
            ["detect", "i.png"],
            "ok",
            files(i__png=image(gray.astype(np.uint16) * 4)),
            check=keypoints_at_least(60),
        )
    )
    cases.append(
        Case(
            "dtypes and layouts",
            "register keeps uint16",
            ["register", "a.png", "i.png", "-o", "w.png"],
            "either",
            both(PAIR, files(i__png=image(_u16(SHIFTED)))),
            outputs=("w.png",),
            check=image_like("w.png", "uint16"),
        )
    )
    cases.append(
        Case(
            "dtypes and layouts",
            "register float to png refused",
            ["register", "a.png", "i.tif", "-o", "w.png"],
            "error",
            both(PAIR, files(i__tif=tif(SHIFTED.astype(np.float32) / 255))),
            names=("w.png",),
        )
    )
    cases.append(
        Case(
            "dtypes and layouts",
            "stitch RGBA keeps alpha",
            ["stitch", "p1.png", "p2.png", "p3.png", "-o", "p.png"],
            "either",
            files(
                **{
                    f"p{k}__png": image(np.dstack([cv2.imread(str(PANORAMA[k - 1])), _alpha_with_a_hole()]))
                    for k in (1, 2, 3)
                }
            ),
            outputs=("p.png",),
            check=image_like("p.png", channels=4),
        )
    )
    cases.append(
        Case(
            "dtypes and layouts",
            "stitch 16-bit to jpg warns",
            ["stitch", "p1.png", "p2.png", "p3.png", "-o", "p.jpg"],
            "either",
            files(**{f"p{k}__png": image(_u16(cv2.imread(str(PANORAMA[k - 1])))) for k in (1, 2, 3)}),
            outputs=("p.jpg",),
            check=says("8-bit"),
        )
    )
    return cases


def size_cases() -> list[Case]:
    sizes = [(1, 1), (8, 8), (15, 15), (16, 16), (1, 500), (500, 1), (16, 2000), (2000, 16), (17, 17)]
    cases = []
    for w, h in sizes:
        img = _resize(CAMERA, w, h) if min(w, h) > 1 else np.full((h, w), 128, np.uint8)
        expect = "error" if min(w, h) < 16 else "either"
        cases += _per_command(
            "odd sizes",
            f"{w}x{h} px",
            f"s{w}x{h}.png",
            image(img),
            expect,
            commands=("detect", "match", "register", "stitch"),
        )
    big = _resize(CAMERA, 3000, 3000)
    cases.append(
        Case(
            "odd sizes",
            "detect 3000x3000",
            ["detect", "big.png"],
            "ok",
            files(big__png=image(big)),
            check=keypoints_at_least(100),
        )
    )
    return cases


ODD_NAMES = [
    "with space.png",
    "ünïcödé.png",
    "日本語.png",
    "-leading-dash.png",
    "--looks-like-flag.png",
    "a=b.png",
    "semi;colon.png",
    "quote'd.png",
    "dollar$HOME.png",
    "x" * 240 + ".png",
    ".hidden.png",
    "UPPER.PNG",
    "no_suffix",
    "emoji😀.png",
]


def path_cases() -> list[Case]:
    cases = []
    for name in ODD_NAMES:
        dashed = name.startswith("-")
        for command in ("detect", "register"):
            template, outputs = IMAGE_COMMANDS[command]
            if dashed:  # a leading '-' is an option to any parser: the user writes ./-name or -- -name
                args = [a.replace("{}", "./" + name) for a in template]
            else:
                args = [a.replace("{}", name) for a in template]
            setup = both(
                PAIR,
                files(_=raw(cv2.imencode(".png", SHIFTED)[1].tobytes())),
                lambda f, n=name: (f / "_").rename(f / n),
            )
            cases.append(Case("odd paths", f"{command}: {name[:30]}", args, "ok", setup, outputs=outputs))
        cases.append(
            Case(
                "odd paths",
                f"output named {name[:30]}.json",
                ["detect", "a.png", "-o", f"./{name}.json" if dashed else f"{name}.json"],
                "ok",
                PAIR,
                outputs=(f"{name}.json",),
            )
        )
    cases.append(
        Case(
            "odd paths",
            "bare leading dash",
            ["detect", "-leading.png"],
            "error",
            both(PAIR, files(**{"-leading__png": image(CAMERA)})),
            names=("-leading.png",),
        )
    )
    cases.append(
        Case(
            "odd paths", "name over 255 bytes", ["detect", "y" * 300 + ".png"], "error", PAIR, names=("yyyy",)
        )
    )
    cases.append(
        Case(
            "odd paths",
            "newline in name",
            ["detect", "a\nb.png"],
            "either",
            both(PAIR, lambda f: (f / "a\nb.png").write_bytes(PNG_BYTES)),
        )
    )
    return cases


def _symlink(target: str, link: str) -> Setup:
    return lambda f: os.symlink(target, f / link)


def _hardlink(target: str, link: str) -> Setup:
    return lambda f: os.link(f / target, f / link)


def _device(name: str) -> Setup:
    """A character device like /dev/full, made in the case's folder (never the system's own)."""
    return lambda f: os.mknod(f / name, 0o666 | stat.S_IFCHR, os.makedev(1, 7))


def _fifo(name: str) -> Setup:
    return lambda f: os.mkfifo(f / name)


def _alpha_with_a_hole() -> np.ndarray:
    """Opaque alpha of a panorama sample with a transparent square (the panorama then carries alpha)."""
    alpha = np.full((328, 272), 255, np.uint8)
    alpha[:40, :40] = 0
    return alpha


def _readonly(folder: str) -> Setup:
    def setup(f: Path) -> None:
        if os.geteuid() == 0:
            raise PermissionError("root writes into read-only folders: nothing to try")
        (f / folder).mkdir()
        os.chmod(f / folder, 0o555)

    return setup


def output_cases() -> list[Case]:
    cases = []
    same = [
        ("output is the input", ["detect", "a.png", "--draw", "a.png"], "a.png", PAIR),
        (
            "output is an input via ..",
            ["detect", "a.png", "--draw", "sub/../a.png"],
            "a.png",
            both(PAIR, lambda f: (f / "sub").mkdir()),
        ),
        (
            "output is a symlink to input",
            ["detect", "a.png", "--draw", "l.png", "--force"],
            "l.png",
            both(PAIR, _symlink("a.png", "l.png")),
        ),
        (
            "output is a hard link to input",
            ["detect", "a.png", "--draw", "h.png", "--force"],
            "h.png",
            both(PAIR, _hardlink("a.png", "h.png")),
        ),
        ("register output is fixed", ["register", "a.png", "b.png", "-o", "a.png", "--force"], "a.png", PAIR),
        ("stitch output is an input", ["stitch", "a.png", "b.png", "-o", "b.png", "--force"], "b.png", PAIR),
        (
            "transform apply output is image",
            ["transform", "apply", "t.json", "a.png", "-o", "a.png", "--force"],
            "a.png",
            both(PAIR, transform_json),
        ),
        (
            "points output is input",
            ["transform", "points", "t.json", "p.csv", "-o", "p.csv", "--force"],
            "p.csv",
            both(PAIR, transform_json, files(p__csv=text("x,y\n1,2\n"))),
        ),
        (
            "two outputs the same",
            ["match", "a.png", "b.png", "-o", "m.json", "--draw", "./m.json"],
            "m.json",
            PAIR,
        ),
        (
            "output exists",
            ["detect", "a.png", "-o", "k.json"],
            "k.json",
            both(PAIR, files(k__json=text("{}"))),
        ),
        ("output is a folder", ["detect", "a.png", "-o", "d"], "d", both(PAIR, lambda f: (f / "d").mkdir())),
        ("json output named .png", ["detect", "a.png", "-o", "d.png"], "d.png", PAIR),
        ("image output named .txt", ["detect", "a.png", "--draw", "d.txt"], "d.txt", PAIR),
        ("npy output named .json", ["detect", "a.png", "--descriptors", "d.json"], "d.json", PAIR),
        (
            "output in read-only folder",
            ["detect", "a.png", "-o", "ro/k.json"],
            "ro/k.json",
            both(PAIR, _readonly("ro")),
        ),
        ("output under a file", ["detect", "a.png", "-o", "a.png/k.json"], "a.png/k.json", PAIR),
        (
            "output is a device",
            ["detect", "a.png", "-o", "full", "--force"],
            "full",
            both(PAIR, _device("full")),
        ),
        ("output is a pipe", ["detect", "a.png", "-o", "fifo", "--force"], "fifo", both(PAIR, _fifo("fifo"))),
        ("output in /proc", ["detect", "a.png", "-o", "/proc/ahfd.json"], "/proc/ahfd.json", PAIR),
        (
            "batch out is a file",
            ["register-batch", "m.json", "-o", "a.png"],
            "a.png",
            both(PAIR, files(m__json=text('[{"name": "p", "fixed": "a.png", "moving": "b.png"}]'))),
        ),
        (
            "batch out under a file",
            ["register-batch", "m.json", "-o", "a.png/out"],
            "a.png",
            both(PAIR, files(m__json=text('[{"name": "p", "fixed": "a.png", "moving": "b.png"}]'))),
        ),
        ("bench out is a file", ["bench", "--quick", "-o", "a.png"], "a.png", PAIR),
        ("pto named .txt", ["stitch", "a.png", "b.png", "-o", "p.png", "--pto", "p.txt"], "p.txt", PAIR),
        (
            "points output other layout",
            ["transform", "points", "t.json", "p.csv", "-o", "q.geojson"],
            "q.geojson",
            both(PAIR, transform_json, files(p__csv=text("x,y\n1,2\n"))),
        ),
        (
            "rerun recording exists",
            ["detect", "a.png", "--rerun", "save:r.rrd"],
            "r.rrd",
            both(PAIR, files(r__rrd=raw(b"x"))),
        ),
        ("- for an image output", ["detect", "a.png", "--draw", "-"], "-", PAIR),
    ]
    for name, args, named, setup in same:
        cases.append(Case("unwritable outputs", name, args, "error", setup, names=(named,)))
    cases.append(
        Case(
            "unwritable outputs",
            "output in a missing folder",
            ["detect", "a.png", "-o", "new/sub/k.json"],
            "ok",
            PAIR,
            outputs=("new",),
        )
    )
    cases.append(
        Case(
            "unwritable outputs",
            "json to stdout",
            ["detect", "a.png", "-o", "-"],
            "ok",
            PAIR,
            check=lambda f, out, err: None if out.lstrip().startswith("{") else "stdout is not JSON",
        )
    )
    return cases


def _manifest(content: str | bytes, suffix: str = ".json", encoding: str = "utf-8") -> Setup:
    data = content if isinstance(content, bytes) else content.encode(encoding)
    return both(PAIR, files(**{f"m{suffix.replace('.', '__')}": raw(data)}))


def manifest_cases() -> list[Case]:
    entry = '{"name": "%s", "fixed": "a.png", "moving": "b.png"}'
    good_json = "[" + entry % "p1" + "]"
    good_csv = "name,fixed,moving\np1,a.png,b.png\n"
    variants = [
        ("utf-8 json", good_json, ".json", "utf-8", "either"),
        ("utf-8 BOM json", good_json, ".json", "utf-8-sig", "either"),
        ("utf-8 BOM csv", good_csv, ".csv", "utf-8-sig", "either"),
        ("utf-16 json", good_json, ".json", "utf-16", "error"),
        ("utf-16 csv", good_csv, ".csv", "utf-16", "error"),
        ("latin-1 name", "[" + entry % "caf\u00e9" + "]", ".json", "latin-1", "error"),
        ("CRLF csv", good_csv.replace("\n", "\r\n"), ".csv", "utf-8", "either"),
        ("semicolon csv", good_csv.replace(",", ";"), ".csv", "utf-8", "error"),
        ("csv without header", "p1,a.png,b.png\n", ".csv", "utf-8", "error"),
        ("csv missing column", "name,fixed\np1,a.png\n", ".csv", "utf-8", "error"),
        ("csv extra columns", "name,fixed,moving,x\np1,a.png,b.png,1\n", ".csv", "utf-8", "either"),
        ("csv short row", "name,fixed,moving\np1,a.png\n", ".csv", "utf-8", "error"),
        ("empty file", "", ".json", "utf-8", "error"),
        ("empty list", "[]", ".json", "utf-8", "error"),
        ("json object", '{"pairs": []}', ".json", "utf-8", "error"),
        ("json of numbers", "[1, 2]", ".json", "utf-8", "error"),
        ("truncated json", good_json[:-5], ".json", "utf-8", "error"),
        ("NUL in name", "[" + entry % "a\\u0000b" + "]", ".json", "utf-8", "error"),
        ("tab in name", "[" + entry % "a\\tb" + "]", ".json", "utf-8", "error"),
        ("name with ..", "[" + entry % "../escape" + "]", ".json", "utf-8", "error"),
        ("absolute name", "[" + entry % "/tmp/escape" + "]", ".json", "utf-8", "error"),
        ("reserved name", "[" + entry % "summary.json/x" + "]", ".json", "utf-8", "error"),
        ("long name", "[" + entry % ("n" * 300) + "]", ".json", "utf-8", "error"),
        ("duplicate names", "[" + entry % "p" + "," + entry % "p" + "]", ".json", "utf-8", "error"),
        (
            "names equal after cleaning",
            "[" + entry % "p" + "," + entry % "./p" + "]",
            ".json",
            "utf-8",
            "error",
        ),
        ("name '.'", "[" + entry % "." + "]", ".json", "utf-8", "error"),
        ("name with spaces and unicode", "[" + entry % "pair é 1" + "]", ".json", "utf-8", "either"),
        ("nested name", "[" + entry % "a/b/c" + "]", ".json", "utf-8", "either"),
        ("name a number", '[{"name": 7, "fixed": "a.png", "moving": "b.png"}]', ".json", "utf-8", "either"),
        (
            "fixed missing",
            '[{"name": "p", "fixed": "nope.png", "moving": "b.png"}]',
            ".json",
            "utf-8",
            "either",
        ),
        ("fixed is a folder", '[{"name": "p", "fixed": ".", "moving": "b.png"}]', ".json", "utf-8", "either"),
        ("fixed not a string", '[{"name": "p", "fixed": 3, "moving": "b.png"}]', ".json", "utf-8", "error"),
        ("fixed a list", '[{"name": "p", "fixed": ["a.png"], "moving": "b.png"}]', ".json", "utf-8", "error"),
        (
            "one points file",
            '[{"name": "p", "fixed": "a.png", "moving": "b.png", "points_fixed": "x.csv"}]',
            ".json",
            "utf-8",
            "error",
        ),
        ("unknown suffix", good_json, ".txt", "utf-8", "either"),
        ("binary garbage", bytes(range(256)) * 4, ".json", "utf-8", "error"),
    ]
    cases = []
    for name, content, suffix, encoding, expect in variants:
        m = f"m{suffix}"
        codes = (0, 1) if expect == "either" else None
        cases.append(
            Case(
                "manifests",
                name,
                ["register-batch", m, "-o", "out", "--workers", "1"],
                "either" if expect == "either" else "error",
                _manifest(content, suffix, encoding),
                outputs=("out",),
                names=(m,),
                codes=codes,
            )
        )
    return cases


def points_cases() -> list[Case]:
    good = "x,y\n10,10\n100,20\n60,100\n20,90\n"
    variants = [
        ("utf-8", good, ".csv", "utf-8", "ok"),
        ("utf-8 BOM", good, ".csv", "utf-8-sig", "ok"),
        ("utf-16", good, ".csv", "utf-16", "error"),
        ("latin-1 column", "x,y,note\n1,2,caf\u00e9\n", ".csv", "latin-1", "error"),
        ("CRLF", good.replace("\n", "\r\n"), ".csv", "utf-8", "ok"),
        ("upper-case header", good.upper(), ".csv", "utf-8", "either"),
        ("semicolons", good.replace(",", ";"), ".csv", "utf-8", "error"),
        ("no header", "10,10\n100,20\n", ".csv", "utf-8", "error"),
        ("text value", "x,y\n1,abc\n", ".csv", "utf-8", "error"),
        ("NaN value", "x,y\n1,nan\n", ".csv", "utf-8", "error"),
        ("inf value", "x,y\n1,inf\n", ".csv", "utf-8", "error"),
        ("empty value", "x,y\n1,\n", ".csv", "utf-8", "error"),
        ("header only", "x,y\n", ".csv", "utf-8", "either"),
        ("empty file", "", ".csv", "utf-8", "error"),
        ("extra columns", "id,x,y,z\na,1,2,3\n", ".csv", "utf-8", "ok"),
        ("huge values", "x,y\n1e300,1e300\n", ".csv", "utf-8", "either"),
        ("binary", bytes(range(256)), ".csv", "utf-8", "error"),
        (
            "geojson point",
            '{"type": "Feature", "geometry": {"type": "Point", "coordinates": [3, 4]}}',
            ".geojson",
            "utf-8",
            "ok",
        ),
        (
            "geojson collection BOM",
            '{"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": '
            '{"type": "Polygon", "coordinates": [[[1,1],[5,1],[5,5],[1,1]]]}}]}',
            ".geojson",
            "utf-8-sig",
            "ok",
        ),
        ("geojson no geometry", '{"type": "Feature"}', ".geojson", "utf-8", "error"),
        (
            "geojson bad coordinates",
            '{"type": "Feature", "geometry": {"type": "Point", "coordinates": ["a"]}}',
            ".geojson",
            "utf-8",
            "error",
        ),
        (
            "geojson unknown type",
            '{"type": "Feature", "geometry": {"type": "Circle", "coordinates": [1, 2]}}',
            ".geojson",
            "utf-8",
            "error",
        ),
        ("geojson truncated", '{"type": "Feature", "geometry": {"type"', ".geojson", "utf-8", "error"),
        ("geojson list", "[1, 2, 3]", ".geojson", "utf-8", "error"),
        (
            "geojson NaN",
            '{"type": "Feature", "geometry": {"type": "Point", "coordinates": [NaN, 1]}}',
            ".geojson",
            "utf-8",
            "error",
        ),
        (
            "geojson deep nesting",
            '{"type": "Feature", "geometry": {"type": "Point", "coordinates": '
            + "[" * 5000
            + "]" * 5000
            + "}}",
            ".geojson",
            "utf-8",
            "error",
        ),
    ]
    cases = []
    for name, content, suffix, encoding, expect in variants:
        data = content if isinstance(content, bytes) else content.encode(encoding)
        setup = both(PAIR, transform_json, files(**{f"p{suffix.replace('.', '__')}": raw(data)}))
        cases.append(
            Case(
                "points files",
                f"transform points: {name}",
                ["transform", "points", "t.json", f"p{suffix}", "-o", f"q{suffix}"],
                expect,
                setup,
                outputs=(f"q{suffix}",),
                names=(f"p{suffix}",),
            )
        )
        if suffix == ".csv":
            cases.append(
                Case(
                    "points files",
                    f"register TRE: {name}",
                    ["register", "a.png", "b.png", "--points-fixed", "p.csv", "--points-moving", "p.csv"],
                    "either" if expect != "error" else "error",
                    setup,
                    names=("p.csv",),
                )
            )
    return cases


BATCH = json.dumps(
    [{"name": "p1", "fixed": "a.png", "moving": "b.png"}, {"name": "p2", "fixed": "b.png", "moving": "a.png"}]
)


def _batched(folder: Path) -> None:
    """Inputs and a finished batch in ``out``, made by the command itself."""
    PAIR(folder)
    (folder / "m.json").write_text(BATCH)
    subprocess.run(
        [sys.executable, "-m", "ahfd", "register-batch", "m.json", "-o", "out", "--workers", "1", "-q"],
        cwd=folder,
        env=_env(),
        capture_output=True,
        timeout=300,
        check=False,
    )


def _then(step: Callable[[Path], None]) -> Setup:
    return both(_batched, step)


def _resumed(expect_redone: int) -> Callable[[Path, str, str], str | None]:
    def check(folder: Path, out: str, err: str) -> str | None:
        found = re.search(r"\((\d+) already done\)", out + err)
        if found is None:
            return "no resume count"
        done = 2 - int(found.group(1))
        return None if done == expect_redone else f"{done} pairs redone, expected {expect_redone}"

    return check


def _warped(folder: Path) -> Path:
    return next((folder / "out" / "p1").glob("warped.*"))


def resume_cases() -> list[Case]:
    args = ["register-batch", "m.json", "-o", "out", "--workers", "1"]
    steps = [
        ("nothing changed", lambda f: None, 0),
        ("input replaced", lambda f: _png(f / "a.png", np.roll(CAMERA, 2, 0)), 2),
        ("warped deleted", lambda f: _warped(f).unlink(), 1),
        ("warped truncated", lambda f: _warped(f).write_bytes(_warped(f).read_bytes()[:100]), 1),
        ("report deleted", lambda f: (f / "out" / "p1" / "report.json").unlink(), 1),
        ("report garbage", lambda f: (f / "out" / "p1" / "report.json").write_text("{"), 1),
        ("summary deleted", lambda f: (f / "out" / "summary.json").unlink(), 0),
        (
            "stale temporary",
            lambda f: (f / "out" / "p1" / ".warped.png.999999.abcd.tmp").write_bytes(b"x"),
            0,
        ),
        ("options changed", None, 2),
    ]
    cases = []
    for name, step, redone in steps:
        extra = ["--model", "affine"] if step is None else []
        cases.append(
            Case(
                "resumed batches",
                name,
                [*args, *extra],
                "either",
                _then(step or (lambda f: None)),
                outputs=("out",),
                check=_resumed(redone),
                codes=(0, 1),
            )
        )
    cases.append(
        Case(
            "resumed batches",
            "--force redoes all",
            [*args, "--force"],
            "either",
            _batched,
            outputs=("out",),
            check=_resumed(2),
            codes=(0, 1),
        )
    )
    return cases


def _no_tmp(folder: Path, out: str, err: str) -> str | None:
    found = [p.name for p in folder.rglob("*") if p.name.endswith(".tmp")]
    return f"temporaries left: {found}" if found else None


def kill_cases() -> list[Case]:
    pano = files(**{f"p{k}__png": copy(PANORAMA[k - 1]) for k in (1, 2, 3)})
    big = files(a__png=image(_resize(CAMERA, 1500, 1500)), b__png=image(_resize(SHIFTED, 1500, 1500)))
    many = json.dumps([{"name": f"p{k}", "fixed": "a.png", "moving": "b.png"} for k in range(12)])
    runs = [
        ("stitch", ["stitch", "p1.png", "p2.png", "p3.png", "-o", "p.png"], pano, ("p.png",)),
        (
            "register",
            ["register", "a.png", "b.png", "-o", "w.png", "--report", "r.json"],
            big,
            ("w.png", "r.json"),
        ),
        (
            "register-batch",
            ["register-batch", "m.json", "-o", "out", "--workers", "1"],
            both(big, files(m__json=text(many))),
            ("out",),
        ),
        ("detect", ["detect", "a.png", "-o", "k.json", "--draw", "k.png"], big, ("k.json", "k.png")),
    ]
    cases = []
    for name, args, setup, outputs in runs:
        for sig, code in ((signal.SIGTERM, 143), (signal.SIGINT, 130)):
            for delay in (1.2, 2.5):
                cases.append(
                    Case(
                        "kills mid-run",
                        f"{name} {sig.name} after {delay} s",
                        args,
                        "either",
                        setup,
                        outputs=outputs,
                        kill=(sig, delay),
                        codes=(0, 1, code),
                        check=_no_tmp,
                    )
                )
    return cases


def all_cases() -> list[Case]:
    return [
        *option_cases(),
        *choice_cases(),
        *file_cases(),
        *dtype_cases(),
        *size_cases(),
        *path_cases(),
        *output_cases(),
        *manifest_cases(),
        *points_cases(),
        *resume_cases(),
        *kill_cases(),
    ]


# ------------------------------------------------------------------------------ running


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.setdefault("OMP_NUM_THREADS", "1")
    env["COLUMNS"] = "100"
    return env


def _snapshot(folder: Path) -> dict[str, str]:
    """``{relative path: content hash}`` of every file under ``folder`` (links by their target)."""
    seen = {}
    for p in folder.rglob("*"):
        rel = str(p.relative_to(folder))
        if p.is_symlink():
            seen[rel] = "link:" + os.readlink(p)
        elif p.is_file():
            seen[rel] = hashlib.blake2b(p.read_bytes(), digest_size=8).hexdigest()
        elif p.is_dir():
            seen[rel + "/"] = "dir"
    return seen


def _declared(rel: str, outputs: Sequence[str]) -> bool:
    return any(rel == o or rel.rstrip("/") == o or rel.startswith(o.rstrip("/") + "/") for o in outputs)


def run_case(case: Case, base: Path, index: int) -> Outcome:
    folder = base / f"{index:04d}"
    folder.mkdir()
    try:
        case.setup(folder)
    except Exception as exc:  # a setup the platform refuses (root and read-only folders): not the tool's
        return Outcome(case, -999, "skipped", f"setup: {exc}")
    before = _snapshot(folder)
    command = [sys.executable, "-m", "ahfd", *case.args]
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        command,
        cwd=folder,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
    )
    if case.kill is not None:
        sig, delay = case.kill
        try:
            proc.wait(delay)
        except subprocess.TimeoutExpired:
            proc.send_signal(sig)
    try:
        out_b, err_b = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        proc.kill()
        out_b, err_b = proc.communicate()
        return Outcome(case, -9, "crash", "timed out after 300 s")
    seconds = time.perf_counter() - t0
    out, err = out_b.decode("utf-8", "replace"), err_b.decode("utf-8", "replace")
    outcome, reason = classify(case, proc.returncode, out, err, before, _snapshot(folder), folder)
    return Outcome(case, proc.returncode, outcome, reason, out[-2000:], err[-2000:], seconds)


def _crashed(code: int, out: str, err: str) -> str | None:
    if TRACEBACK.search(out) or TRACEBACK.search(err):
        line = next((ln for ln in reversed(err.strip().splitlines()) if ln.strip()), "")
        return f"traceback: {line[:160]}"
    if code < 0:
        return f"killed by signal {-code}"
    return None if code in DOCUMENTED else f"exit {code}, not a documented code"


def _left(case: Case, code: int, before: dict, after: dict) -> str | None:
    changed = [
        k
        for k, v in before.items()
        if after.get(k) != v and not k.endswith("/") and not _declared(k, case.outputs)
    ]
    if changed:
        return f"inputs changed or removed: {changed[:3]}"
    new = [k for k in after if k not in before]
    allowed = case.outputs if code in (0, 1, 130, 143) or case.kind == "resumed batches" else ()
    stray = [k for k in new if not _declared(k, allowed)]
    if case.kill is not None:
        stray += [k for k in new if k.endswith(".tmp")]
    return f"left: {sorted(set(stray))[:4]}" if stray else None


def _unclear(case: Case, code: int, err: str, errors: list[str]) -> str | None:
    if code == 0:
        if "-" in case.args:  # a JSON document on stdout: the summary goes to stderr
            return None
        noise = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("ahfd: ")]
        return f"stray stderr on success: {noise[0][:160]!r}" if noise else None
    if len(errors) != 1:
        return f"exit {code} with {len(errors)} error lines: {err.strip()[:160]!r}"
    missing = [n for n in case.names if n not in errors[0]] if code == 2 else []
    if missing:
        return f"the error does not name {missing[0]!r}: {errors[0][:200]}"
    noise = [
        ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("ahfd: error:", "ahfd: warning:"))
    ]
    return f"other lines on stderr: {noise[0][:160]!r}" if noise else None


def classify(
    case: Case, code: int, out: str, err: str, before: dict, after: dict, folder: Path
) -> tuple[str, str]:
    """The case's outcome and why (the first that applies, worst first)."""
    errors = [ln for ln in err.splitlines() if ln.startswith("ahfd: error:")]
    for outcome, reason in (
        ("crash", _crashed(code, out, err)),
        ("leftovers", _left(case, code, before, after)),
        ("unclear", _unclear(case, code, err, errors)),
    ):
        if reason:
            return outcome, reason
    codes = case.codes or {"ok": (0, 1), "error": (2,), "either": (0, 1, 2)}[case.expect]
    if code not in codes:
        what = errors[0][:200] if errors else f"exit {code}"
        return "unexpected", f"exit {code} (expected {codes}): {what}"
    if code in (0, 1) and case.check is not None:
        wrong = case.check(folder, out, err)
        if wrong:
            return "wrong", wrong
    return ("ok", "") if code in (0, 1) else ("error", errors[0][12:140] if errors else "")


def _use_root(root: Path) -> None:
    global ROOT
    ROOT = root.resolve()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=2, help="Cases run at once.")
    parser.add_argument("--only", default="", help="Comma-separated kinds (the table's rows) to run.")
    parser.add_argument("--json", type=Path, help="Write every case and its outcome here.")
    parser.add_argument("--show", default=",".join(BAD), help="List the cases of these outcomes.")
    parser.add_argument("--keep", action="store_true", help="Keep the cases' folders (printed).")
    parser.add_argument("--root", type=Path, default=ROOT, help="Checkout to try (default: this one).")
    args = parser.parse_args(argv)
    _use_root(args.root)
    cases = all_cases()
    if args.only:
        wanted = {k.strip() for k in args.only.split(",")}
        cases = [c for c in cases if c.kind in wanted]
    base = Path(tempfile.mkdtemp(prefix="ahfd-audit-"))
    t0 = time.perf_counter()
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(lambda ic: run_case(ic[1], base, ic[0]), enumerate(cases)))
    wall = time.perf_counter() - t0
    table: dict[str, Counter] = defaultdict(Counter)
    for r in results:
        table[r.case.kind][r.outcome] += 1
    columns = [o for o in (*OUTCOMES, "skipped") if any(t[o] for t in table.values())]
    print(f"{len(results)} cases in {wall:.0f} s ({args.jobs} at once)\n")
    print("| kind | cases | " + " | ".join(columns) + " |")
    print("|---|---|" + "---|" * len(columns))
    for kind, counts in table.items():
        print(f"| {kind} | {sum(counts.values())} | " + " | ".join(str(counts[c]) for c in columns) + " |")
    total = Counter()
    for counts in table.values():
        total.update(counts)
    print(f"| all | {len(results)} | " + " | ".join(str(total[c]) for c in columns) + " |")
    shown = {s.strip() for s in args.show.split(",") if s.strip()}
    listed = [r for r in results if r.outcome in shown]
    if listed:
        print()
    for r in listed:
        print(
            f"{r.outcome}: [{r.case.kind}] {r.case.name}: {r.reason}\n    ahfd {' '.join(r.case.args)[:150]}"
        )
    if args.json:
        rows = [
            {
                "kind": r.case.kind,
                "name": r.case.name,
                "args": r.case.args,
                "expect": r.case.expect,
                "exit": r.code,
                "outcome": r.outcome,
                "reason": r.reason,
                "seconds": round(r.seconds, 2),
                "stderr": r.stderr[-600:],
            }
            for r in results
        ]
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps({"cases": len(rows), "wall_s": round(wall, 1), "results": rows}, indent=1)
        )
    if args.keep:
        print(f"\ncase folders kept in {base}")
    else:
        import shutil

        for p in base.rglob("*"):  # the read-only folders of the cases
            if p.is_dir():
                os.chmod(p, 0o755)
        shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
