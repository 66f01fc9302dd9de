"""``ahfd stitch IMAGES_OR_FOLDER... -o OUT``: a panorama or a mosaic of scans, with a report."""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

import stitch as stitching
from cli.console import EXIT_WARNING, detail, echo, fail, steps, warn
from cli.options import RERUN_OPTIONS, TO_STDOUT, ForceOpt, OptionGroup, attribute_help, command
from cli.outputs import FILE, IMAGE, JSON, RRD, check_outputs, observing, stamp, write_document, written
from infra.meta import ImageMeta
from infra.output import SIXTEEN_BIT_SUFFIXES, OutputError, write_atomic
from infra.raster import lost_metadata, write_raster
from infra.rerun_observer import RerunSink
from stitch.config import OPTIONS
from stitch.observe import stitch_blueprint
from stitch.pto import check_pto, pto_text

__all__ = [
    "STITCH_FLAGS",
    "STITCH_OPTIONS",
    "pto_files",
    "stitch",
    "stitch_inputs",
    "stitch_masks",
    "stitch_summary",
]

#: Suffixes of the files a folder argument of ``ahfd stitch`` contributes.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp", ".jp2", ".pgm", ".ppm")
#: Stages reported by :class:`stitch.Stitcher` (for the progress counter).
STITCH_STAGES = 12

#: Flags of ``ahfd stitch`` and their types ({field: annotation}): the stitcher's own table;
#: defaults and help come from StitchConfig.
STITCH_FLAGS: dict[str, Any] = OPTIONS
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
    """Image files of the arguments: files as given, folders as their images sorted by name.

    Raises
    ------
    StitchError
        A folder holds no image, or an image is given twice.
    """
    paths: list[Path] = []
    for item in items:
        if item.is_dir():
            found = sorted(p for p in item.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise stitching.StitchError(f"{item}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
            paths += found
        else:
            paths.append(item)
    seen: dict[Path, Path] = {}
    for path in paths:
        first = seen.setdefault(path.resolve(), path)
        if first is not path:
            also = "" if first == path else f" (as {first})"
            raise stitching.StitchError(f"{path}: given twice{also}; give each image once")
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
    """Summary lines of a stitching: what was made, and every image left out with its reason."""
    lines = [
        f"{report.status}: {len(report.images_used)} images in a {report.size[1]} x {report.size[0]} px "
        f"{report.mode} ({report.warper}), reprojection error {report.reprojection_error_px:.2f} px, "
        f"{report.timings_s['total']:.2f} s"
    ]
    lines += [f"dropped {d.image}: {d.reason}" for d in report.images_dropped]
    for v in report.views:
        found = f"verified ({' / '.join(v.views)}), {v.inliers} inliers" if v.views else ""
        outcome = found if v.verified else "none verified"
        lines.append(
            f"view synthesis for {v.images[0]} - {v.images[1]} (plain fit {v.plain_inliers} inliers, "
            f"not confident): {v.tried} view pairs in {v.seconds:.1f} s, {outcome}"
        )
    return lines


def check_pto_path(pto: Path | None, config: stitching.StitchConfig) -> None:
    """Refuse ``--pto`` before any work: a name not ending in .pto, scans, a warper Hugin lacks."""
    if pto is None:
        return
    if pto.suffix.lower() != ".pto":
        raise OutputError(f"{pto}: a Hugin project is a .pto file; use a name ending in .pto")
    check_pto(config.mode, config.warper)


def pto_files(project: Path, paths: Sequence[Path], report: stitching.StitchReport) -> list[str]:
    """The used images' files as ``project`` names them: relative to its folder (absolute when
    no relative path exists, as across Windows drives)."""
    folder = project.resolve().parent
    files = []
    for camera in report.cameras:
        path = paths[camera.index].resolve()
        try:
            files.append(os.path.relpath(path, folder))
        except ValueError:
            files.append(str(path))
    return files


#: Suffixes whose format holds an alpha channel (the others get the panorama without it).
ALPHA_SUFFIXES = (".png", ".tif", ".tiff", ".webp", ".exr")


def _fit_format(out: Path, panorama: np.ndarray) -> np.ndarray:
    """The panorama as ``out``'s format holds it, with a warning for what it cannot (16 bits, alpha)."""
    suffix = out.suffix.lower()
    if panorama.shape[2] == 4 and not out.name.lower().endswith(ALPHA_SUFFIXES):
        warn(f"{out}: {suffix} has no alpha channel; the panorama's transparency is dropped (use .png)")
        panorama = np.ascontiguousarray(panorama[:, :, :3])
    if panorama.dtype != np.uint8 and suffix not in SIXTEEN_BIT_SUFFIXES:
        warn(
            f"{out}: {out.suffix} holds 8 bits per channel; the 16-bit panorama is written as 8-bit "
            f"(use {' or '.join(SIXTEEN_BIT_SUFFIXES[:2])} to keep 16 bits)"
        )
        eight = stitching.to_bgr8(panorama)
        if panorama.shape[2] == 4:
            eight = np.dstack([eight, (panorama[:, :, 3] >> 8).astype(np.uint8)])
        panorama = eight
    return panorama


def _output_meta(out: Path, report: stitching.StitchReport) -> ImageMeta:
    """The panorama's metadata (its pixel size), with a warning for what cannot be kept."""
    pixels = report.pixel_size
    if pixels.reason:
        warn(f"{out}: gets no pixel size: {pixels.reason}")
    for lost in lost_metadata(out, pixels.meta):
        warn(f"{out}: loses {lost}")
    return pixels.meta


def stage_times(timings: dict[str, float]) -> list[str]:
    """``--verbose`` lines: the time of each stage."""
    return ["stage times: " + ", ".join(f"{k.replace('_', ' ')} {v:.3f} s" for k, v in timings.items())]


@command(STITCH_OPTIONS, RERUN_OPTIONS)
def stitch(
    images: Annotated[
        list[Path], typer.Argument(help="Overlapping images, or folders of them, in order; never modified.")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Write the panorama here (PNG, JPEG, TIFF).")],
    report: Annotated[
        Path | None, typer.Option("--report", help="Write the stitch report as JSON here" + TO_STDOUT + ".")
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
    pto: Annotated[
        Path | None,
        typer.Option(
            "--pto",
            help="Also write the stitch as a Hugin project (.pto: cameras, projection, canvas, control "
            "points) that Hugin's nona renders to this panorama and autooptimiser refines; "
            "--mode panorama only.",
        ),
    ] = None,
    force: ForceOpt = False,
    *,
    stitch_config: stitching.StitchConfig,
    rerun: RerunSink | None,
) -> None:
    """Stitch overlapping photos (--mode panorama) or scans (--mode scans) into one image.

    16-bit inputs give a 16-bit panorama (PNG, TIFF, PPM, JPEG 2000; other formats are
    written 8-bit, with a warning). Canvases over the limits are composed tile by tile
    (--tiled auto) into a tiled, pyramidal TIFF: give -o NAME.tif or NAME.ome.tif. Exit 1
    when some images could not be placed (the panorama of the others is still written and
    the report says why each was dropped).
    """
    paths = stitch_inputs(images)
    masks = stitch_masks(mask or [], paths)
    recording = rerun.path if rerun is not None else None
    inputs = [*paths, *(m for m in masks or [] if m is not None)]
    check_pto_path(pto, stitch_config)
    check_outputs([(out, IMAGE), (report, JSON), (recording, RRD), (pto, FILE)], inputs, force)
    names = [p.name for p in paths]
    layout = functools.partial(stitch_blueprint, names)
    if stitch_config.tiled == "on":
        stitching.check_tiled(out, stitch_config)

    def write(path: Path, panorama: np.ndarray, result: stitching.StitchReport) -> None:
        write_raster(path, _fit_format(path, panorama), _output_meta(path, result))

    with observing(rerun, images=names, blueprint=layout) as observer, steps(STITCH_STAGES) as step:
        result = stitching.Stitcher(stitch_config).stitch_to(
            out,
            paths,
            masks,
            observer=observer,
            progress=lambda stage: step(stage.replace("_", " ")),
            tiles=step.count,
            write=write,
        )
        for note in result.warnings:
            warn(note)
        if pto:
            write_atomic(pto, pto_text(result, pto_files(pto, paths, result)).encode())
        if report:
            write_document(report, stamp(result.to_dict()))
    echo([*stitch_summary(result), *written([out, report, pto, recording])])
    detail(stage_times(result.timings_s))
    if result.status == "doubtful":
        raise fail("the panorama is doubtful; see the warning above", EXIT_WARNING)
    if result.status != "ok":
        typed = dict(zip(names, map(str, paths), strict=True))
        left = "; ".join(f"{typed.get(d.image, d.image)}: {d.reason}" for d in result.images_dropped)
        raise fail(f"not every image is in the panorama (left out: {left})", EXIT_WARNING)
