"""``ahfd detect IMAGE``: AHFD keypoints and descriptors of one image."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

import ahfd
from ahfd.config import AHFDConfig
from ahfd.types import Features
from cli.console import echo, steps
from cli.options import AHFD_OPTIONS, RERUN_OPTIONS, TO_STDOUT, DrawOpt, ForceOpt, ImageArg, command
from cli.outputs import IMAGE, JSON, NPY, RRD, check_outputs, observing, write_document, written
from infra.io import read_image
from infra.output import write_image, write_npy
from infra.rerun_observer import RerunSink
from pair.draw import draw_keypoints
from pair.payload import features_payload

__all__ = ["detect", "features_summary"]


def features_summary(name: str, f: Features) -> list[str]:
    """Summary lines on one image's keypoints and adaptive choices."""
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


@command(AHFD_OPTIONS, RERUN_OPTIONS)
def detect(
    image: ImageArg,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Write the keypoints as JSON here" + TO_STDOUT + ".")
    ] = None,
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
    recording = rerun.path if rerun is not None else None
    check_outputs([(out, JSON), (descriptors, NPY), (draw, IMAGE), (recording, RRD)], [image], force)
    with observing(rerun, images=("image",)) as observer, steps(3) as step:
        step(f"reading {image.name}")
        pixels = read_image(image)
        step(f"detecting in {image.name}")
        features = ahfd.extract(pixels, config, observer=observer.scoped("detect/image"), name=str(image))
        step("writing outputs")
        if descriptors:
            write_npy(descriptors, features.descriptors)
        if out:
            write_document(out, features_payload(image, features, config, descriptors))
        if draw:
            write_image(draw, draw_keypoints(pixels, features))
    echo([*features_summary(image.name, features), *written([out, descriptors, draw, recording])])
