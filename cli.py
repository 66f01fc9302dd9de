"""``ahfd``: the command line of the AHFD image-stitching and registration project.

Commands (``ahfd COMMAND --help`` for each)::

    ahfd demo                                   # the main job on the embedded samples
    ahfd detect IMAGE -o keypoints.json --draw keypoints.png
    ahfd match IMAGE1 IMAGE2 -o match.json --draw matches.png
    ahfd stitch IMAGES_OR_FOLDER... -o panorama.png [--mode scans] --report report.json
    ahfd register FIXED MOVING -o warped.png --transform t.json --report r.json
    ahfd register-batch MANIFEST --out DIR

Every AHFD flag takes its default and its choices from :mod:`ahfd.config` and its
help from the config's docstring, so each default has one home. Inputs are never
modified; outputs are written atomically and never overwritten without ``--force``.

Exit codes: 0 success, 1 the job ran but found no (correct) homography, 2 bad
input, option or output path (one-line message on stderr, no traceback).

Every command takes ``--rerun spawn|save:PATH.rrd|connect:URL`` (:data:`RERUN_OPTIONS`,
off by default) and passes the observer it opens to the pipeline; see docs/rerun.md.
New commands are added with :func:`command` like the ones below, with
``RERUN_OPTIONS`` among their groups.
"""

import importlib.util
import os
import subprocess
import sys

#: Set once a command has started its logging process, for the processes it starts in turn.
_PRESTARTED = "AHFD_RERUN_PRESTARTED"


def _launch_rerun(argv: list[str]) -> subprocess.Popen[bytes] | None:
    """The rerun logging process (``infra/rerun_worker.py``), started now if ``--rerun`` asks for logging.

    Started before the imports below (about 1 s of Python on one core) so that its own
    import of rerun (0.6 s) runs beside them on the other core instead of after them;
    :func:`infra.rerun_observer.adopt_process` takes it over. The file is found without
    importing ``infra`` or ``ahfd``, which is what takes the time; it is started as
    :func:`infra.rerun_worker.launch` starts it.
    """
    values = [
        arg.partition("=")[2] if arg.startswith("--rerun=") else (argv[i + 1] if i + 1 < len(argv) else "")
        for i, arg in enumerate(argv)
        if arg == "--rerun" or arg.startswith("--rerun=")
    ]
    if not values or values[-1].strip().lower() in ("", "off", "none") or os.environ.get(_PRESTARTED):
        return None  # (a process this command spawns, e.g. a Dask worker re-running it, starts none)
    os.environ[_PRESTARTED] = "1"
    spec = importlib.util.find_spec("infra")
    folders = list(spec.submodule_search_locations or []) if spec is not None else []
    script = os.path.join(folders[0], "rerun_worker.py") if folders else ""
    if not os.path.isfile(script):
        return None
    return subprocess.Popen([sys.executable, script], stdin=subprocess.PIPE, stdout=subprocess.PIPE)


#: Only when run as the ``ahfd`` command (not when imported by tests or other code).
_RERUN_PROCESS = (
    _launch_rerun(sys.argv[1:]) if os.path.basename(sys.argv[0]) in ("ahfd", "ahfd.exe") else None
)

import dataclasses
import functools
import inspect
import json
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import cv2
import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn

import ahfd
import bench.cli
import register as registration
import stitch as stitching
from ahfd.config import (
    CONTRAST_METHODS,
    CORNER_METHODS,
    DESCRIPTORS,
    AHFDConfig,
    DescribeConfig,
    DetectConfig,
    EntropyConfig,
    MatchConfig,
    PreprocessConfig,
)
from ahfd.errors import AHFDError, InvalidParameterError
from ahfd.image import to_gray_float
from ahfd.observe import NULL_OBSERVER, Observer
from ahfd.types import BLOB, CORNER, Features, Matches
from bench.metrics import corner_error
from infra.io import read_image
from infra.output import SIXTEEN_BIT_SUFFIXES, OutputError, write_image, write_json, write_npy
from infra.rerun_observer import RerunSink, adopt_process, open_observer, parse_rerun_spec
from pair.observe import log_match
from register.batch import read_manifest, run_batch
from register.io import check_suffix, checkerboard, read_points, warp_moving, write_registration
from register.observe import batch_blueprint, register_blueprint
from stitch.config import SEAM_FINDERS
from stitch.observe import stitch_blueprint

__all__ = ["HomographyConfig", "app", "main"]

adopt_process(_RERUN_PROCESS)

#: The embedded samples, made by ``samples/make_samples.py``.
SAMPLES = Path(__file__).resolve().parent / "samples"
#: Where ``ahfd demo`` writes its drawing unless ``--out`` is given (regenerated each run).
DEMO_OUT = Path("out/demo_matches.png")
#: Where ``ahfd demo`` writes the stitched sample panorama (regenerated each run).
DEMO_PANORAMA = Path("out/demo_panorama.png")
#: Checkerboard of the demo's multi-modal registration (rewritten on every run).
DEMO_REGISTERED = Path("out/demo_registered.png")
#: A homography is correct when its mean corner error is at most this (the benchmark's criterion).
CORRECT_PX = 3.0
#: Longest side of a match drawing, and most inlier lines drawn (the most distinctive).
DRAWING_MAX_SIDE = 800
DRAWN_MATCHES = 100
#: BGR colours of the drawings.
BRANCH_COLORS = {CORNER: (0, 140, 255), BLOB: (255, 200, 0)}
MATCH_COLOR = (60, 220, 60)

#: Robust estimators of ``cv2.findHomography``, by flag value.
ESTIMATORS = {"magsac": cv2.USAC_MAGSAC, "ransac": cv2.RANSAC}


@dataclass(frozen=True)
class HomographyConfig:
    """Robust homography estimation with ``cv2.findHomography``.

    Attributes
    ----------
    estimator : {"magsac", "ransac"}
        Robust estimator: USAC MAGSAC++ or classic RANSAC.
    reproj_threshold : float
        Inlier threshold on the reprojection error, in pixels.
    max_iters : int
        Iteration cap of the estimator.
    confidence : float
        Confidence at which the estimator may stop early.
    min_inliers : int
        A fit is verified when it has more than ``min_inliers + inlier_share * matches``
        inliers (Brown and Lowe 2007, as in OpenCV's stitcher).
    inlier_share : float
        Share of the matches that must be inliers, on top of ``min_inliers``.
    """

    estimator: str = "magsac"
    reproj_threshold: float = 3.0
    max_iters: int = 10000
    confidence: float = 0.999
    min_inliers: int = 8
    inlier_share: float = 0.3

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS:
            raise InvalidParameterError(
                f"estimator={self.estimator!r} is invalid: choose one of {', '.join(ESTIMATORS)}"
            )
        if not self.reproj_threshold > 0:
            raise InvalidParameterError(
                f"reproj_threshold={self.reproj_threshold!r} is invalid: use > 0 px (3 is typical)"
            )
        if self.max_iters < 1 or not 0 < self.confidence < 1:
            raise InvalidParameterError("max_iters must be >= 1 and confidence in (0, 1)")
        if self.min_inliers < 0 or not 0 <= self.inlier_share <= 1:
            raise InvalidParameterError(
                f"min_inliers={self.min_inliers!r}, inlier_share={self.inlier_share!r}: use >= 0 and 0..1"
            )

    def verified(self, inliers: int, matches: int) -> bool:
        """Whether ``inliers`` of ``matches`` make a trustworthy homography."""
        return inliers > self.min_inliers + self.inlier_share * matches


# --------------------------------------------------------------------------------------
# Option groups: typer flags generated from the frozen config dataclasses.
# --------------------------------------------------------------------------------------


def attribute_help(*config_types: type) -> dict[str, str]:
    """Each attribute's description from the numpydoc "Attributes" sections of classes.

    Parameters
    ----------
    *config_types : type
        Classes whose docstring has an ``Attributes`` section.

    Returns
    -------
    dict
        ``{attribute: one-line description}``, RST literals unquoted.
    """
    helps: dict[str, str] = {}
    for cls in config_types:
        section = (inspect.getdoc(cls) or "").partition("Attributes\n----------\n")[2]
        section = re.split(r"\n\S[^\n]*\n-{3,}\n", section)[0]  # up to the next section
        names: list[str] = []
        for line in section.splitlines():
            if line and not line[0].isspace():
                names = [n.strip() for n in line.partition(" :")[0].split(",")]
                helps.update(dict.fromkeys(names, ""))
            elif line.strip():
                for n in names:
                    helps[n] = f"{helps[n]} {line.strip()}".strip()
    return {k: _first_clause(v) for k, v in helps.items()}


def _first_clause(text: str) -> str:
    """``text`` up to its first ``;`` or sentence end, without RST markup, as a sentence."""
    text = re.sub(r":\w+:`([^`]*)`", r"\1", text).replace("``", "")
    depth = 0
    for i, ch in enumerate(text):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if depth == 0 and ch in ";." and text[i + 1 : i + 2] in (" ", ""):
            text = text[:i]
            break
    return f"{text}." if text else ""


@dataclass(frozen=True)
class OptionGroup:
    """Flags for some fields of a config, shown in one help panel.

    Attributes
    ----------
    keyword : str
        Keyword argument through which a command receives the built config.
    panel : str
        Help panel title.
    types : Mapping[str, Any]
        ``{field: annotation}`` of the fields offered as ``--field-name`` flags.
    defaults : Mapping[str, Any]
        ``{field: default}``, taken from the config dataclass.
    build : callable
        ``build(**{field: value}) -> config``.
    helps : Mapping[str, str]
        ``{field: help text}``.
    when_omitted : Mapping[str, str]
        What a field whose default is None means (else: chosen adaptively).
    """

    keyword: str
    panel: str
    types: Mapping[str, Any]
    defaults: Mapping[str, Any]
    build: Callable[..., Any]
    helps: Mapping[str, str]
    when_omitted: Mapping[str, str] = dataclasses.field(default_factory=dict)

    def parameters(self) -> list[inspect.Parameter]:
        """The flags as keyword-only parameters typer understands."""
        return [
            inspect.Parameter(
                name,
                inspect.Parameter.KEYWORD_ONLY,
                default=self.defaults[name],
                annotation=Annotated[tp, typer.Option(help=self.help(name), rich_help_panel=self.panel)],
            )
            for name, tp in self.types.items()
        ]

    def help(self, name: str) -> str:
        """Help of one flag; a field whose default is None is chosen adaptively."""
        if self.defaults[name] is None:
            return f"{self.helps.get(name, '')} {self.when_omitted.get(name, 'Adaptive when omitted.')}"
        return self.helps.get(name, "")


AHFD_OPTIONS = OptionGroup(
    keyword="config",
    panel="AHFD detector",
    types={
        "max_keypoints": int,
        "corners": Literal[CORNER_METHODS],
        "blobs": bool,
        "descriptor": Literal[DESCRIPTORS],
        "upright": bool,
        "contrast": Literal[CONTRAST_METHODS],
        "sigma": float | None,
        "entropy_threshold": float | None,
        "block_size": int,
        "fast_threshold": int,
        "hessian_threshold": float,
        "octaves": int,
    },
    defaults=AHFDConfig().options(),
    build=AHFDConfig.from_options,
    helps=attribute_help(PreprocessConfig, EntropyConfig, DetectConfig, DescribeConfig),
)
MATCH_OPTIONS = OptionGroup(
    keyword="match_config",
    panel="Matching",
    types={"ratio": float, "adaptive_ratio": bool, "min_matches": int, "max_ratio": float, "mutual": bool},
    defaults=dataclasses.asdict(MatchConfig()),
    build=MatchConfig,
    helps=attribute_help(MatchConfig),
)
HOMOGRAPHY_OPTIONS = OptionGroup(
    keyword="homography",
    panel="Homography",
    types={"estimator": Literal[tuple(ESTIMATORS)], "reproj_threshold": float, "min_inliers": int},
    defaults=dataclasses.asdict(HomographyConfig()),
    build=HomographyConfig,
    helps=attribute_help(HomographyConfig),
)
RERUN_OPTIONS = OptionGroup(
    keyword="rerun",
    panel="Visual debugging",
    types={"rerun": str},
    defaults={"rerun": "off"},
    build=lambda rerun: parse_rerun_spec(rerun),
    helps={
        "rerun": "Log every stage to the rerun viewer: spawn (open one), save:PATH.rrd (a recording; "
        "--force replaces it), connect:URL (a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy) "
        "or off. See docs/rerun.md."
    },
)


# --------------------------------------------------------------------------------------
# The app and the command decorator.
# --------------------------------------------------------------------------------------

app = typer.Typer(
    name="ahfd",
    help="Image stitching and registration on AHFD, the Adaptive Hybrid Feature Detector.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``ahfd: error: message`` on stderr and return the exit to raise."""
    typer.echo(f"ahfd: error: {message}", err=True)
    return typer.Exit(code)


def command(*groups: OptionGroup) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Register a function as a command of :data:`app`, with the flags of ``groups``.

    The function declares ``*, <group.keyword>: <config type>`` for each group and
    receives the config built from the flags. Every :class:`ahfd.AHFDError` becomes
    a one-line message and exit code 2.

    Parameters
    ----------
    *groups : OptionGroup

    Returns
    -------
    callable
        The decorator.
    """

    def decorate(fn: Callable[..., None]) -> Callable[..., None]:
        signature = inspect.signature(fn)
        keywords = {g.keyword for g in groups}
        params = [p for p in signature.parameters.values() if p.name not in keywords]
        params += [p for g in groups for p in g.parameters()]

        @functools.wraps(fn)
        def run(**kwargs: Any) -> None:
            try:
                for g in groups:
                    kwargs[g.keyword] = g.build(**{name: kwargs.pop(name) for name in g.types})
                fn(**kwargs)
            except AHFDError as exc:
                raise fail(str(exc)) from None

        run.__signature__ = signature.replace(parameters=params)  # type: ignore[attr-defined]
        run.__annotations__ = {p.name: p.annotation for p in params}
        app.command()(run)
        return run

    return decorate


def show_version(value: bool) -> None:
    """``--version``: print the version and exit."""
    if value:
        typer.echo(f"ahfd {ahfd.__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=show_version, is_eager=True, help="Show the version and exit."),
    ] = False,
) -> None:
    """Image stitching and registration on AHFD, the Adaptive Hybrid Feature Detector."""


# --------------------------------------------------------------------------------------
# Reading images.
# --------------------------------------------------------------------------------------


def display_bgr(image: np.ndarray) -> np.ndarray:
    """An 8-bit BGR grey version of any supported image, as background of drawings."""
    gray = np.rint(to_gray_float(image) * 255.0).astype(np.uint8)
    return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)


def load_homography(path: Path, key: str = "H_1to2") -> np.ndarray:
    """The 3x3 homography stored under ``key`` in a JSON file."""
    try:
        h = np.array(json.loads(path.read_text(encoding="utf-8"))[key], np.float64)
    except (OSError, ValueError, KeyError) as exc:
        raise InvalidParameterError(
            f"{path}: no readable {key!r} homography ({exc}); regenerate with python samples/make_samples.py"
        ) from None
    if h.shape != (3, 3):
        raise InvalidParameterError(f"{path}: {key!r} has shape {h.shape}, expected 3x3")
    return h


# --------------------------------------------------------------------------------------
# Writing outputs: checked before any work, written atomically.
# --------------------------------------------------------------------------------------

#: Output kinds: JSON (any name), NumPy ``.npy``, images (any suffix OpenCV can encode) and
#: rerun recordings (``.rrd``, enforced by :func:`infra.rerun_observer.parse_rerun_spec`).
_JSON, _NPY, _IMAGE, _RRD = "json", "npy", "image", "rrd"
#: A JSON list of numbers only, as ``json.dumps(indent=...)`` spreads it over lines.


def _same_file(a: Path, b: Path) -> bool:
    """Whether two paths name the same file (also through links)."""
    return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))


def check_outputs(outputs: Sequence[tuple[Path | None, str]], inputs: Sequence[Path], force: bool) -> None:
    """Refuse unusable output paths before any work is done.

    Parameters
    ----------
    outputs : sequence of (path or None, kind)
        Requested outputs (None = not requested); kind is ``"json"``, ``"npy"`` or ``"image"``.
    inputs : sequence of Path
        Files the command reads; never overwritten, even with ``force``.
    force : bool
        Whether existing files may be replaced.

    Raises
    ------
    OutputError
        Naming the path: an input, a folder, an existing file without ``force``, a
        path given twice, or a suffix the kind cannot be written as.
    """
    given = [(path, kind) for path, kind in outputs if path is not None]
    for n, (path, kind) in enumerate(given):
        if any(_same_file(path, other) for other, _ in given[:n]):
            raise OutputError(f"{path}: given for two outputs; give each output its own file")
        if any(_same_file(path, i) for i in inputs):
            raise OutputError(f"{path}: is an input of this command; write the output elsewhere")
        if path.is_dir():
            raise OutputError(f"{path}: is a folder; give a file name")
        if path.exists() and not force:
            raise OutputError(f"{path}: already exists; pass --force to overwrite it or choose another path")
        if kind == _IMAGE and not cv2.haveImageWriter(str(path)):
            raise OutputError(
                f"{path}: OpenCV cannot write {path.suffix or 'files without a suffix'}; use .png"
            )
        if kind == _NPY and path.suffix != ".npy":
            raise OutputError(f"{path}: descriptors are saved as NumPy arrays; use a .npy file name")


# --------------------------------------------------------------------------------------
# Progress on a terminal, silence elsewhere.
# --------------------------------------------------------------------------------------


def progress_bar() -> Progress:
    """A transient spinner, description, bar and counter on stderr, shown only on a terminal."""
    console = Console(stderr=True)
    return Progress(
        SpinnerColumn(),
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        console=console,
        transient=True,
        disable=not console.is_terminal,
    )


@contextmanager
def steps(total: int) -> Iterator[Callable[[str], None]]:
    """A :func:`progress_bar` counting steps.

    Yields ``step(description)``, which marks the previous step done and names the next.
    """
    with progress_bar() as progress:
        task = progress.add_task("", total=total)
        started = False

        def step(description: str) -> None:
            nonlocal started
            progress.update(task, description=description, advance=1 if started else 0)
            started = True

        yield step


# --------------------------------------------------------------------------------------
# The work: estimation, JSON payloads, summaries and drawings.
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Estimate:
    """A robust homography fit to matches.

    Attributes
    ----------
    H : (3, 3) float64 or None
        ``x2 ~ H x1`` with ``H[2, 2] == 1``; None when no model was found.
    inliers : (M,) bool
        Inlier flag per match.
    verified : bool
        Whether enough matches are inliers (:meth:`HomographyConfig.verified`).
    """

    H: np.ndarray | None
    inliers: np.ndarray
    verified: bool = False


@dataclass(frozen=True)
class PairResult:
    """Everything known about one matched image pair.

    Attributes
    ----------
    paths : (Path, Path)
    images : (ndarray, ndarray)
        As read by :func:`infra.io.read_image`.
    features : (Features, Features)
    matches : Matches
    fit : Estimate
    """

    paths: tuple[Path, Path]
    images: tuple[np.ndarray, np.ndarray]
    features: tuple[Features, Features]
    matches: Matches
    fit: Estimate


def estimate_homography(f1: Features, f2: Features, matches: Matches, config: HomographyConfig) -> Estimate:
    """Fit ``x2 ~ H x1`` to matched keypoints with ``cv2.findHomography``.

    Parameters
    ----------
    f1, f2 : Features
    matches : Matches
    config : HomographyConfig

    Returns
    -------
    Estimate
    """
    none = Estimate(None, np.zeros(len(matches), bool))
    if len(matches) < 4:
        return none
    p1, p2 = matches.points(f1, f2)
    h, mask = cv2.findHomography(
        p1,
        p2,
        ESTIMATORS[config.estimator],
        config.reproj_threshold,
        maxIters=config.max_iters,
        confidence=config.confidence,
    )
    if h is None or abs(h[2, 2]) < 1e-12:
        return none
    inliers = mask.ravel().astype(bool)
    return Estimate(h / h[2, 2], inliers, config.verified(int(inliers.sum()), len(matches)))


def f32(values: np.ndarray) -> list[Any]:
    """A float32 array as nested lists of the shortest decimals that round-trip in float32."""
    a = np.asarray(values, np.float32)
    return np.vectorize(float, otypes=[float])(a.astype(str)).tolist()


def features_payload(
    image: Path, f: Features, config: AHFDConfig, descriptors: Path | None
) -> dict[str, Any]:
    """The JSON document of ``ahfd detect``."""
    return {
        "image": str(image),
        "width": f.image_size[1],
        "height": f.image_size[0],
        "count": len(f),
        "counts": f.counts(),
        "adaptive": dataclasses.asdict(f.adaptive) if f.adaptive else None,
        "config": config.options(),
        "descriptor": {
            "kind": config.describe.descriptor,
            "shape": list(f.descriptors.shape),
            "dtype": str(f.descriptors.dtype),
            "file": str(descriptors) if descriptors else None,
        },
        "branches": {"corner": CORNER, "blob": BLOB},
        "keypoints": {
            "xy": f32(f.xy),
            "scale": f32(f.scale),
            "angle": f32(f.angle),
            "response": f32(f.response),
            "branch": f.branch.tolist(),
        },
    }


def features_brief(f: Features) -> dict[str, Any]:
    """Counts and adaptive choices of one image, for the ``ahfd match`` JSON."""
    return {
        "count": len(f),
        "counts": f.counts(),
        "adaptive": dataclasses.asdict(f.adaptive) if f.adaptive else None,
    }


def match_payload(
    pair: PairResult, config: AHFDConfig, match_config: MatchConfig, homography: HomographyConfig
) -> dict[str, Any]:
    """The JSON document of ``ahfd match``."""
    fit = pair.fit
    return {
        "image1": str(pair.paths[0]),
        "image2": str(pair.paths[1]),
        "features": {"image1": features_brief(pair.features[0]), "image2": features_brief(pair.features[1])},
        "matches": len(pair.matches),
        "candidates": pair.matches.candidates,
        "tau": pair.matches.tau,
        "inliers": int(fit.inliers.sum()),
        "verified": fit.verified,
        "H": fit.H.tolist() if fit.H is not None else None,
        "convention": "x2 ~ H @ [x1, y1, 1]; (x, y) pixels, OpenCV",
        "config": config.options(),
        "match_config": dataclasses.asdict(match_config),
        "homography": dataclasses.asdict(homography),
    }


def features_summary(name: str, f: Features) -> list[str]:
    """Human lines on one image's keypoints and adaptive choices."""
    c = f.counts()
    lines = [
        f"{name}: {f.image_size[1]}x{f.image_size[0]} px, {len(f)} keypoints "
        f"({c['corner']} corners, {c['blob']} blobs)"
    ]
    a = f.adaptive
    if a is not None:
        lines.append(
            f"  noise sigma {a.noise_sigma:.4f}, smoothing sigma {a.smoothing_sigma:.2f} px, "
            f"contrast {a.contrast}, T_H {a.entropy_threshold:.2f} bits, "
            f"blocks {a.blocks_selected}/{a.blocks_total}"
        )
    return lines


def pair_summary(pair: PairResult, homography: HomographyConfig) -> list[str]:
    """Human lines on both images, the matching and the estimation."""
    matches, fit = pair.matches, pair.fit
    lines = [
        line
        for path, f in zip(pair.paths, pair.features, strict=True)
        for line in features_summary(path.name, f)
    ]
    lines.append(f"matches: {len(matches)} of {matches.candidates} (ratio test, tau {matches.tau:.3f})")
    method = f"{homography.estimator} {homography.reproj_threshold:g} px"
    if fit.H is None:
        lines.append(f"homography: none found ({method})")
    else:
        inliers = int(fit.inliers.sum())
        wanted = homography.min_inliers + homography.inlier_share * len(matches)
        verdict = "" if fit.verified else f"; unverified: needs more than {wanted:.0f} inliers"
        lines.append(f"homography: {inliers} inliers ({inliers / len(matches):.0%}), {method}{verdict}")
    return lines


def draw_keypoints(image: np.ndarray, f: Features) -> np.ndarray:
    """Keypoints over the grey image: circles of radius 3.75 s with orientation, coloured by branch."""
    canvas = display_bgr(image)
    keypoints = f.keypoints()
    for branch, color in BRANCH_COLORS.items():
        mine = [k for k in keypoints if k.class_id == branch]
        cv2.drawKeypoints(
            canvas,
            mine,
            canvas,
            color,
            cv2.DrawMatchesFlags_DRAW_OVER_OUTIMG | cv2.DrawMatchesFlags_DRAW_RICH_KEYPOINTS,
        )
    c = f.counts()
    for row, (branch, label) in enumerate(((CORNER, f"corners {c['corner']}"), (BLOB, f"blobs {c['blob']}"))):
        org = (8, 20 + 20 * row)
        cv2.putText(canvas, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(canvas, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.55, BRANCH_COLORS[branch], 1, cv2.LINE_AA)
    return canvas


def draw_matches(pair: PairResult) -> np.ndarray:
    """Side-by-side drawing of the most distinctive inliers (all matches when no H), downscaled."""
    images, features, matches, fit = pair.images, pair.features, pair.matches, pair.fit
    chosen = np.nonzero(fit.inliers)[0] if fit.H is not None else np.arange(len(matches))
    chosen = chosen[np.argsort(matches.ratio[chosen], kind="stable")][:DRAWN_MATCHES]
    dmatches = [
        cv2.DMatch(int(matches.query[i]), int(matches.train[i]), float(matches.distance[i])) for i in chosen
    ]
    canvas = cv2.drawMatches(
        display_bgr(images[0]),
        features[0].keypoints(),
        display_bgr(images[1]),
        features[1].keypoints(),
        dmatches,
        None,
        matchColor=MATCH_COLOR,
        singlePointColor=MATCH_COLOR,
        flags=cv2.DrawMatchesFlags_NOT_DRAW_SINGLE_POINTS,
    )
    scale = DRAWING_MAX_SIDE / max(canvas.shape[:2])
    if scale < 1:
        canvas = cv2.resize(canvas, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return canvas


def shown(path: Path) -> Path:
    """``path`` relative to the working folder when it lies inside it, for messages."""
    try:
        return path.relative_to(Path.cwd())
    except ValueError:
        return path


def echo(lines: Sequence[str]) -> None:
    """Print summary lines on stdout."""
    typer.echo("\n".join(lines))


def warn(message: str) -> None:
    """Print ``ahfd: warning: message`` on stderr; the command goes on."""
    typer.echo(f"ahfd: warning: {message}", err=True)


def observing(
    rerun: RerunSink | None, images: Sequence[str], pairs: Sequence[str] = (), blueprint: Any = None
) -> Observer:
    """The ``--rerun`` observer (a context manager), laid out for ``detect/<image>``, ``match/<pair>``
    (or by ``blueprint``, a callable returning a rerun blueprint, called only when logging is on)."""
    return open_observer(rerun, images=images, pairs=pairs, blueprint=blueprint, warn=warn)


# --------------------------------------------------------------------------------------
# Commands.
# --------------------------------------------------------------------------------------

ImageArg = Annotated[Path, typer.Argument(help="Input image (PNG, JPEG, TIFF, ...); never modified.")]
DrawOpt = Annotated[Path | None, typer.Option("--draw", help="Write a drawing (PNG) here.")]
ForceOpt = Annotated[bool, typer.Option("--force", "-f", help="Overwrite existing output files.")]


@command(AHFD_OPTIONS, RERUN_OPTIONS)
def detect(
    image: ImageArg,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Write the keypoints as JSON here.")] = None,
    draw: DrawOpt = None,
    descriptors: Annotated[
        Path | None, typer.Option("--descriptors", help="Save the (N, D) descriptors as .npy here.")
    ] = None,
    force: ForceOpt = False,
    *,
    config: AHFDConfig,
    rerun: RerunSink | None,
) -> None:
    """Detect and describe AHFD keypoints of IMAGE; summarise, and write JSON, .npy and a drawing."""
    recording = rerun and rerun.path
    check_outputs([(out, _JSON), (descriptors, _NPY), (draw, _IMAGE), (recording, _RRD)], [image], force)
    with observing(rerun, images=("image",)) as observer, steps(3) as step:
        step(f"reading {image.name}")
        pixels = read_image(image)
        step(f"detecting in {image.name}")
        features = ahfd.extract(pixels, config, observer=observer.scoped("detect/image"))
        step("writing outputs")
        if descriptors:
            write_npy(descriptors, features.descriptors)
        if out:
            write_json(out, features_payload(image, features, config, descriptors))
        if draw:
            write_image(draw, draw_keypoints(pixels, features))
    written = (out, descriptors, draw, recording)
    echo([*features_summary(image.name, features), *(f"wrote {p}" for p in written if p)])


@command(AHFD_OPTIONS, MATCH_OPTIONS, HOMOGRAPHY_OPTIONS, RERUN_OPTIONS)
def match(
    image1: ImageArg,
    image2: ImageArg,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Write matches, tau, inliers and H as JSON here.")
    ] = None,
    draw: DrawOpt = None,
    force: ForceOpt = False,
    *,
    config: AHFDConfig,
    match_config: MatchConfig,
    homography: HomographyConfig,
    rerun: RerunSink | None,
) -> None:
    """Match IMAGE1 to IMAGE2 and fit a homography x2 ~ H x1; exit 1 when none is verified."""
    recording = rerun and rerun.path
    check_outputs([(out, _JSON), (draw, _IMAGE), (recording, _RRD)], [image1, image2], force)
    with observing(rerun, images=("image1", "image2"), pairs=("pair",)) as observer:
        pair = run_pair((image1, image2), config, match_config, homography, observer)
    if out:
        write_json(out, match_payload(pair, config, match_config, homography))
    if draw:
        write_image(draw, draw_matches(pair))
    echo([*pair_summary(pair, homography), *(f"wrote {p}" for p in (out, draw, recording) if p)])
    if not pair.fit.verified:
        raise fail(
            "no verified homography; do the images overlap? Try --ratio 0.8 or more --max-keypoints", 1
        )


@command(AHFD_OPTIONS, MATCH_OPTIONS, HOMOGRAPHY_OPTIONS, RERUN_OPTIONS)
def demo(
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help=f"Write the match drawing here [default: {DEMO_OUT}, rewritten]."),
    ] = None,
    panorama: Annotated[
        Path | None,
        typer.Option(help=f"Write the stitched sample panorama here [default: {DEMO_PANORAMA}, rewritten]."),
    ] = None,
    force: ForceOpt = False,
    *,
    config: AHFDConfig,
    match_config: MatchConfig,
    homography: HomographyConfig,
    rerun: RerunSink | None,
) -> None:
    """Run the main jobs on the embedded samples: match a pair, stitch a panorama, register.

    Detects and matches samples/pair/image1.png and image2.png, fits a homography and
    reports its mean corner error against samples/pair/H_1to2.json, then stitches the
    overlapping crops of samples/panorama into out/demo_panorama.png, then registers
    image2 onto image1, as it is and with its contrast inverted (out/demo_registered.png).
    Exit 1 when an error exceeds 3 px or an image is left out of the panorama. The
    default outputs are rewritten on every run.
    """
    folder = SAMPLES / "pair"
    paths = (folder / "image1.png", folder / "image2.png")
    recording = rerun and rerun.path
    check_outputs([(recording, _RRD)], paths, force)  # before the default drawing sets force
    crops = sorted((SAMPLES / "panorama").glob("panorama_*.png"))
    # The default outputs are rewritten; paths the user names need --force to be replaced.
    check_outputs([(out, _IMAGE), (panorama, _IMAGE)], [*paths, *crops], force)
    out = out or DEMO_OUT
    panorama = panorama or DEMO_PANORAMA
    check_outputs([(out, _IMAGE), (panorama, _IMAGE), (DEMO_REGISTERED, _IMAGE)], [*paths, *crops], True)
    truth = load_homography(folder / "H_1to2.json")
    with observing(rerun, images=("image1", "image2"), pairs=("pair",)) as observer:
        pair = run_pair(paths, config, match_config, homography, observer)
    write_image(out, draw_matches(pair))
    fit = pair.fit
    error = corner_error(fit.H, truth, pair.features[0].image_size) if fit.H is not None else math.inf
    echo(
        [
            f"AHFD demo on {shown(folder)} (image2 = image1 under a known homography)",
            *pair_summary(pair, homography),
            f"corner error: {error:.2f} px against {shown(folder / 'H_1to2.json')} "
            f"(correct <= {CORRECT_PX:g} px)",
            f"wrote {out}",
            *([f"wrote {recording}"] if recording else []),
        ]
    )
    if not error <= CORRECT_PX:
        raise fail(f"the demo homography is off by {error:.2f} px (> {CORRECT_PX:g} px)", 1)
    with steps(STITCH_STAGES) as step:
        image, report = stitching.Stitcher(stitching.StitchConfig()).stitch(
            crops, progress=lambda stage: step(stage.replace("_", " "))
        )
    write_image(panorama, image)
    echo([f"stitched {shown(SAMPLES / 'panorama')}:", *stitch_summary(report), f"wrote {panorama}"])
    if report.status != "ok":
        raise fail("the demo panorama left an image out; see the reasons above", 1)
    # Registration: image2 onto image1, and again with image2's contrast inverted (multi-modal).
    moving = read_image(paths[1])
    fixed = read_image(paths[0])
    back = np.linalg.inv(truth)
    for label, image in (("image2", moving), ("image2 inverted", 255 - moving)):
        result = registration.register(fixed, image)
        err = corner_error(result.matrix, back, result.moving_size)
        echo(
            [
                *registration_summary(label, result),
                f"  corner error {err:.2f} px against the known homography",
            ]
        )
        if not err <= CORRECT_PX:
            raise fail(f"the demo registration ({label}) is off by {err:.2f} px (> {CORRECT_PX:g} px)", 1)
        if label == "image2 inverted":
            write_image(DEMO_REGISTERED, checkerboard(fixed, warp_moving(image, result)))
            echo([f"wrote {DEMO_REGISTERED} (checkerboard of image1 and the registered, inverted image2)"])


def run_pair(
    paths: tuple[Path, Path],
    config: AHFDConfig,
    match_config: MatchConfig,
    homography: HomographyConfig,
    observer: Observer = NULL_OBSERVER,
) -> PairResult:
    """Read, detect, match and fit one image pair, with progress on a terminal.

    ``observer`` receives ``detect/image1``, ``detect/image2`` and ``match/pair``.
    """
    with steps(5) as step:
        step(f"reading {paths[0].name}, {paths[1].name}")
        images = (read_image(paths[0]), read_image(paths[1]))
        step(f"detecting in {paths[0].name}")
        f1 = ahfd.extract(images[0], config, observer=observer.scoped("detect/image1"))
        step(f"detecting in {paths[1].name}")
        f2 = ahfd.extract(images[1], config, observer=observer.scoped("detect/image2"))
        step("matching")
        matches = ahfd.match(f1, f2, match_config)
        step(f"fitting a homography ({homography.estimator})")
        fit = estimate_homography(f1, f2, matches, homography)
        log_match(observer.scoped("match/pair"), images, (f1, f2), matches, fit.H, fit.inliers, fit.verified)
    return PairResult(paths, images, (f1, f2), matches, fit)


# The benchmark's command lives with the benchmark (bench/cli.py).
app.command("bench", help="Compare AHFD with SIFT, SURF, ORB, ... on synthetic and real pairs.")(
    bench.cli.bench
)

# --------------------------------------------------------------------------------------
# `stitch` (issue 4).
# --------------------------------------------------------------------------------------

#: Suffixes of the files a folder argument of ``ahfd stitch`` contributes.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp", ".jp2", ".pgm", ".ppm")
#: Stages reported by :class:`stitching.Stitcher` (for the progress counter).
STITCH_STAGES = 12

#: Flags of ``ahfd stitch`` and their types; defaults and help come from StitchConfig.
STITCH_FLAGS: dict[str, Any] = {
    "mode": Literal[tuple(stitching.MODES)],
    "warper": Literal[stitching.WARPERS] | None,
    "work_megapix": float,
    "compose_megapix": float | None,
    "range_width": int | None,
    "crop": bool,
    "seam_finder": Literal[SEAM_FINDERS],
    "blend_strength": float,
}
STITCH_OPTIONS = OptionGroup(
    keyword="stitch_config",
    panel="Stitching",
    types=STITCH_FLAGS,
    defaults={k: getattr(stitching.StitchConfig(), k) for k in STITCH_FLAGS},
    build=stitching.StitchConfig,
    helps=attribute_help(stitching.StitchConfig),
    when_omitted={
        "warper": "When omitted: the mode's ("
        + ", ".join(f"{m.warper} for {name}" for name, m in stitching.MODES.items())
        + ").",
        "compose_megapix": "When omitted: full resolution.",
        "range_width": "When omitted: every pair is matched.",
    },
)


def stitch_inputs(items: Sequence[Path]) -> list[Path]:
    """Image files of the arguments: files as given, folders as their images sorted by name."""
    paths: list[Path] = []
    for item in items:
        if item.is_dir():
            found = sorted(p for p in item.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise stitching.StitchError(f"{item}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
            paths += found
        else:
            paths.append(item)
    return paths


def stitch_masks(specs: Sequence[str], paths: Sequence[Path]) -> list[Path | None] | None:
    """Feature masks of ``ahfd stitch --mask``, one entry per image (None: no mask).

    Either every ``--mask`` is a file, the k-th for the k-th image (as many masks as
    images), or every one is ``IMAGE=MASK``, IMAGE being an input's file name or its path
    as given (images not named get no mask).

    Raises
    ------
    StitchError
        Naming the spec: mixed forms, a count that does not match, an unknown or
        ambiguous image, an image given twice.
    """
    if not specs:
        return None
    paired = ["=" in spec and not Path(spec).is_file() for spec in specs]
    if not any(paired):
        if len(specs) != len(paths):
            raise stitching.StitchError(
                f"{len(specs)} --mask files for {len(paths)} images; give one per image, in the images' "
                "order, or pair them as --mask IMAGE=MASK"
            )
        return [Path(spec) for spec in specs]
    if not all(paired):
        raise stitching.StitchError(
            f"--mask {specs[paired.index(False)]}: give every mask as IMAGE=MASK, or every mask as a "
            "plain file (one per image, in order), not both"
        )
    masks: list[Path | None] = [None] * len(paths)
    for spec in specs:
        image, _, mask = spec.partition("=")
        hits = [k for k, p in enumerate(paths) if str(p) == image] or [
            k for k, p in enumerate(paths) if p.name == image
        ]
        if not hits:
            known = ", ".join(p.name for p in paths)
            raise stitching.StitchError(f"--mask {spec}: {image} is not one of the images ({known})")
        if len(hits) > 1:
            raise stitching.StitchError(f"--mask {spec}: several images are named {image}; give its path")
        if masks[hits[0]] is not None:
            raise stitching.StitchError(f"--mask {spec}: {image} already has a mask; give one per image")
        masks[hits[0]] = Path(mask)
    return masks


def stitch_summary(report: stitching.StitchReport) -> list[str]:
    """Summary lines of a stitching."""
    lines = [
        f"{report.status}: {len(report.images_used)} images in a {report.size[1]} x {report.size[0]} px "
        f"{report.mode} ({report.warper}), reprojection error {report.reprojection_error_px:.2f} px, "
        f"{report.timings_s['total']:.2f} s"
    ]
    lines += [f"dropped {d.image}: {d.reason}" for d in report.images_dropped]
    return lines


@command(STITCH_OPTIONS, RERUN_OPTIONS)
def stitch(
    images: Annotated[
        list[Path], typer.Argument(help="Overlapping images, or folders of them, in order; never modified.")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Write the panorama here (PNG, JPEG, TIFF).")],
    report: Annotated[
        Path | None, typer.Option("--report", help="Write the stitch report as JSON here.")
    ] = None,
    mask: Annotated[
        list[str] | None,
        typer.Option(
            "--mask",
            metavar="MASK|IMAGE=MASK",
            help="Feature mask (non-zero where features may be found): once per image in the images' "
            "order, or IMAGE=MASK for some images (IMAGE: file name or path as given). Repeatable.",
        ),
    ] = None,
    force: ForceOpt = False,
    *,
    stitch_config: stitching.StitchConfig,
    rerun: RerunSink | None,
) -> None:
    """Stitch overlapping photos (--mode panorama) or scans (--mode scans) into one image.

    16-bit inputs give a 16-bit panorama (PNG, TIFF, PPM, JPEG 2000; other formats are
    written 8-bit, with a warning). Exit 1 when some images could not be placed (the
    panorama of the others is still written and the report says why each was dropped).
    """
    paths = stitch_inputs(images)
    masks = stitch_masks(mask or [], paths)
    recording = rerun and rerun.path
    inputs = [*paths, *(m for m in masks or [] if m is not None)]
    check_outputs([(out, _IMAGE), (report, _JSON), (recording, _RRD)], inputs, force)
    names = [p.name for p in paths]
    layout = functools.partial(stitch_blueprint, names)
    with observing(rerun, images=names, blueprint=layout) as observer, steps(STITCH_STAGES) as step:
        panorama, result = stitching.Stitcher(stitch_config).stitch(
            paths, masks, observer=observer, progress=lambda stage: step(stage.replace("_", " "))
        )
        result = dataclasses.replace(result, output=str(out))
        if panorama.dtype != np.uint8 and out.suffix.lower() not in SIXTEEN_BIT_SUFFIXES:
            warn(
                f"{out}: {out.suffix} holds 8 bits per channel; the 16-bit panorama is written as 8-bit "
                f"(use {' or '.join(SIXTEEN_BIT_SUFFIXES[:2])} to keep 16 bits)"
            )
            panorama = stitching.to_bgr8(panorama)
        write_image(out, panorama)
        if report:
            write_json(report, result.to_dict())
    echo([*stitch_summary(result), *(f"wrote {p}" for p in (out, report, recording) if p)])
    if result.status != "ok":
        raise fail("not every image is in the panorama; see the reasons above", 1)


# --------------------------------------------------------------------------------------
# register and register-batch (issue 5).
# --------------------------------------------------------------------------------------

_REG_DEFAULTS = {f.name: f.default for f in dataclasses.fields(registration.RegisterConfig)}
REGISTER_OPTIONS = OptionGroup(
    keyword="reg_config",
    panel="Registration",
    types={
        "model": Literal[("auto", *registration.MODELS)],
        "modality": Literal[registration.MODALITIES],
        "channel": int | None,
        "match_megapix": float,
        "ransac_threshold": float,
        "min_inliers": int,
        "confident_inliers": int,
        "refine": Literal[registration.REFINEMENTS],
        "local": Literal[registration.LOCAL_MODES],
        "seed": int,
    },
    defaults={
        k: _REG_DEFAULTS[k]
        for k in (
            "model",
            "modality",
            "channel",
            "match_megapix",
            "ransac_threshold",
            "min_inliers",
            "confident_inliers",
            "refine",
            "local",
            "seed",
        )
    },
    build=registration.RegisterConfig,
    helps=attribute_help(registration.RegisterConfig),
    when_omitted={"channel": "Luminance when omitted."},
)


def read_mask(path: Path | None, name: str) -> np.ndarray | None:
    """A mask image (non-zero = use), or None."""
    if path is None:
        return None
    mask = read_image(path)
    return mask if mask.ndim == 2 else mask[:, :, 0]


def registration_summary(name: str, result: registration.Registration) -> list[str]:
    lines = [
        f"{name}: {result.status} ({result.modality} modality, from {result.hypothesis}): {result.model}, "
        f"{result.inliers} inliers, {result.matches} ratio-test matches, "
        f"inlier RMSE {result.inlier_rmse:.2f} px",
        f"  overlap NCC {result.before.ncc:.3f} -> {result.after.ncc:.3f}, "
        f"MI {result.before.mi:.3f} -> {result.after.mi:.3f}; {result.timings_s['total']:.2f} s",
        *(f"  doubt: {r}" for r in result.reasons),
    ]
    if result.local_warp is not None:
        lines.append(f"  local: thin-plate spline on top of the {result.model}: {result.local.reason}")
    if result.tre is not None:
        lines.append(
            f"  TRE over {result.tre.errors.size} points: median {result.tre.median:.2f} px, "
            f"rTRE {result.tre.rtre:.2%}, max {result.tre.max:.2f} px"
        )
    return lines


@command(REGISTER_OPTIONS, RERUN_OPTIONS)
def register(
    fixed: Annotated[Path, typer.Argument(help="Fixed image (the frame to align onto); never modified.")],
    moving: Annotated[Path, typer.Argument(help="Moving image (the one to warp); never modified.")],
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Warped moving image (PNG/TIFF keep 16 bits; .tif for float)."),
    ] = None,
    transform: Annotated[
        Path | None, typer.Option(help="transform.json: 3x3 moving->fixed, model, sizes.")
    ] = None,
    report: Annotated[
        Path | None, typer.Option(help="report.json: status, inliers, NCC/MI, TRE, times.")
    ] = None,
    preview: Annotated[
        Path | None, typer.Option(help="Checkerboard of fixed and warped moving (PNG).")
    ] = None,
    fixed_mask: Annotated[
        Path | None, typer.Option(help="Mask image of the fixed image (non-zero = use).")
    ] = None,
    moving_mask: Annotated[Path | None, typer.Option(help="Mask image of the moving image.")] = None,
    points_fixed: Annotated[
        Path | None, typer.Option(help="CSV of fixed points (x,y header), for TRE.")
    ] = None,
    points_moving: Annotated[
        Path | None, typer.Option(help="CSV of the same points in the moving image.")
    ] = None,
    force: ForceOpt = False,
    *,
    reg_config: registration.RegisterConfig,
    rerun: RerunSink | None,
) -> None:
    """Align MOVING onto FIXED; exit 1 when the result is low_confidence or failed (see the report)."""
    recording = rerun and rerun.path
    inputs = [p for p in (fixed, moving, fixed_mask, moving_mask, points_fixed, points_moving) if p]
    check_outputs(
        [(out, _IMAGE), (transform, _JSON), (report, _JSON), (preview, _IMAGE), (recording, _RRD)],
        inputs,
        force,
    )
    if (points_fixed is None) != (points_moving is None):
        raise fail("give both --points-fixed and --points-moving, or neither")
    fixed_image, moving_image = read_image(fixed), read_image(moving)
    if out is not None:
        check_suffix(out, moving_image)  # before the work: no silent 16-to-8-bit or float loss
    points = None
    if points_fixed is not None and points_moving is not None:
        points = (read_points(points_fixed), read_points(points_moving))
    with observing(rerun, images=(), blueprint=register_blueprint) as observer:
        result = registration.register(
            fixed_image,
            moving_image,
            reg_config,
            fixed_mask=read_mask(fixed_mask, "fixed mask"),
            moving_mask=read_mask(moving_mask, "moving mask"),
            points=points,
            observer=observer,
        )
    write_registration(
        result, moving_image, fixed_image, warped=out, transform=transform, report=report, preview=preview
    )
    skipped = result.status == "failed"
    written = [p for p in (transform, report) if p] + ([] if skipped else [p for p in (out, preview) if p])
    echo([*registration_summary(moving.name, result), *(f"wrote {p}" for p in (*written, recording) if p)])
    if result.status != "ok":
        raise fail(f"registration {result.status}: {'; '.join(result.reasons)}", 1)


@command(REGISTER_OPTIONS, RERUN_OPTIONS)
def register_batch(
    manifest: Annotated[
        Path, typer.Argument(help="JSON list or CSV of pairs (registration/pairs.json format).")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder: one sub-folder per pair and summary.*.")],
    workers: Annotated[int, typer.Option(min=1, help="Local worker processes (1: in-process, no Dask).")] = 2,
    scheduler: Annotated[str | None, typer.Option(help="Address of an existing Dask scheduler.")] = None,
    force: ForceOpt = False,
    *,
    reg_config: registration.RegisterConfig,
    rerun: RerunSink | None,
) -> None:
    """Register every pair of MANIFEST into OUT (resumes: finished pairs are not redone)."""
    if out.exists() and not out.is_dir():
        raise fail(f"{out}: exists and is not a folder; give a folder for --out")
    recording = rerun and rerun.path
    check_outputs([(recording, _RRD)], [manifest], force)
    specs = read_manifest(manifest)
    with (
        progress_bar() as bar,
        observing(rerun, images=(), blueprint=batch_blueprint) as observer,
    ):
        task = bar.add_task("registering", total=len(specs))
        rows = run_batch(
            specs,
            out,
            reg_config,
            workers=workers,
            scheduler=scheduler,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
            observer=observer,
        )
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "low_confidence", "failed", "error")}
    resumed = sum(bool(r.get("resumed")) for r in rows)
    echo(
        [
            f"{len(rows)} pairs ({resumed} already done): "
            + ", ".join(f"{v} {k}" for k, v in counts.items()),
            f"wrote {out / 'summary.md'} and {out / 'summary.json'}",
            *([f"wrote {recording}"] if recording else []),
        ]
    )
    if counts["error"]:
        raise fail(f"{counts['error']} pairs could not be read; see {out / 'summary.md'}", 1)


def main() -> None:
    """Entry point of the ``ahfd`` console script."""
    app()


if __name__ == "__main__":
    main()
