"""``ahfd demo``: the main jobs on the embedded samples, checked against what is known of them."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

import register as registration
import stitch as stitching
from ahfd.config import AHFDConfig, MatchConfig
from bench.metrics import corner_error
from cli.commands.match import matched, pair_summary
from cli.commands.register import registration_summary
from cli.commands.stitch import STITCH_STAGES, stitch_summary
from cli.console import EXIT_WARNING, echo, fail, steps
from cli.options import AHFD_OPTIONS, HOMOGRAPHY_OPTIONS, MATCH_OPTIONS, RERUN_OPTIONS, ForceOpt, command
from cli.outputs import IMAGE, RRD, check_outputs, shown, written
from infra.io import read_image
from infra.output import write_image
from infra.rerun_observer import RerunSink
from pair.draw import draw_matches
from pair.homography import HomographyConfig, load_homography
from register.io import checkerboard, warp_moving

__all__ = ["CORRECT_PX", "SAMPLES", "demo"]

#: The embedded samples, made by ``samples/make_samples.py``.
SAMPLES = Path(__file__).resolve().parents[2] / "samples"
#: Where ``ahfd demo`` writes its drawing unless ``--out`` is given (regenerated each run).
DEMO_OUT = Path("out/demo_matches.png")
#: Where ``ahfd demo`` writes the stitched sample panorama (regenerated each run).
DEMO_PANORAMA = Path("out/demo_panorama.png")
#: Checkerboard of the demo's multi-modal registration (rewritten on every run).
DEMO_REGISTERED = Path("out/demo_registered.png")
#: A homography is correct when its mean corner error is at most this (the benchmark's criterion).
CORRECT_PX = 3.0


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
    crops = sorted((SAMPLES / "panorama").glob("panorama_*.png"))
    recording = rerun.path if rerun is not None else None
    check_outputs([(recording, RRD)], paths, force)  # before the default drawing sets force
    # The default outputs are rewritten; paths the user names need --force to be replaced.
    check_outputs([(out, IMAGE), (panorama, IMAGE)], [*paths, *crops], force)
    out, panorama = out or DEMO_OUT, panorama or DEMO_PANORAMA
    check_outputs([(out, IMAGE), (panorama, IMAGE), (DEMO_REGISTERED, IMAGE)], [*paths, *crops], True)
    truth = load_homography(folder / "H_1to2.json")
    demo_pair(paths, truth, out, recording, config, match_config, homography, rerun)
    demo_panorama(crops, panorama)
    demo_registration(paths, truth)


def demo_pair(
    paths: tuple[Path, Path],
    truth: np.ndarray,
    out: Path,
    recording: Path | None,
    config: AHFDConfig,
    match_config: MatchConfig,
    homography: HomographyConfig,
    rerun: RerunSink | None,
) -> None:
    """Match the sample pair, draw it, and check the homography against the known one."""
    pair = matched(paths, config, match_config, homography, rerun)
    write_image(out, draw_matches(pair))
    fit = pair.fit
    error = corner_error(fit.H, truth, pair.features[0].image_size) if fit.H is not None else math.inf
    folder = paths[0].parent
    echo(
        [
            f"AHFD demo on {shown(folder)} (image2 = image1 under a known homography)",
            *pair_summary(pair, homography),
            f"corner error: {error:.2f} px against {shown(folder / 'H_1to2.json')} "
            f"(correct <= {CORRECT_PX:g} px)",
            *written([out, recording]),
        ]
    )
    if not error <= CORRECT_PX:
        raise fail(f"the demo homography is off by {error:.2f} px (> {CORRECT_PX:g} px)", EXIT_WARNING)


def demo_panorama(crops: list[Path], panorama: Path) -> None:
    """Stitch the sample crops with the default settings."""
    with steps(STITCH_STAGES) as step:
        image, report = stitching.Stitcher(stitching.StitchConfig()).stitch(
            crops, progress=lambda stage: step(stage.replace("_", " "))
        )
    write_image(panorama, image)
    echo([f"stitched {shown(SAMPLES / 'panorama')}:", *stitch_summary(report), f"wrote {panorama}"])
    if report.status != "ok":
        raise fail("the demo panorama left an image out; see the reasons above", EXIT_WARNING)


def demo_registration(paths: tuple[Path, Path], truth: np.ndarray) -> None:
    """Register image2 onto image1, as it is and with its contrast inverted (multi-modal)."""
    fixed, moving = read_image(paths[0]), read_image(paths[1])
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
            raise fail(
                f"the demo registration ({label}) is off by {err:.2f} px (> {CORRECT_PX:g} px)", EXIT_WARNING
            )
        if label == "image2 inverted":
            write_image(DEMO_REGISTERED, checkerboard(fixed, warp_moving(image, result)))
            echo([f"wrote {DEMO_REGISTERED} (checkerboard of image1 and the registered, inverted image2)"])
