"""``ahfd transform apply|points|export``: a saved transform used again, and read by other tools."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from cli.console import echo, fail, steps, warn
from cli.options import ForceOpt, command
from cli.outputs import FILE, IMAGE, check_outputs, written
from infra.raster import ImageMeta, Raster, lost_metadata, read_raster, write_raster
from register.export import EXPORT_FORMATS, ExportOptions, export_transform, field_path
from register.io import check_suffix
from register.points import read_point_file
from register.transform import Transform

__all__ = ["SUBCOMMANDS", "apply", "export", "fit_sizes", "load_transform", "points"]

TransformArg = Annotated[
    Path, typer.Argument(help="transform.json, as ahfd register --transform writes it.", show_default=False)
]
#: Relative difference of the width and height factors beyond which an image is not a resized copy.
ASPECT_TOLERANCE = 0.01


def load_transform(path: Path, use: str) -> Transform:
    """The transform of ``path``, refused when its registration failed, with a warning when doubtful.

    Parameters
    ----------
    path : Path
        The transform file, as typed.
    use : str
        What the command does with it (``apply``, ``export``), for the message.

    Returns
    -------
    Transform

    Raises
    ------
    typer.Exit
        When the file records a ``failed`` registration: its matrix is an identity stand-in.
    """
    t = Transform.load(path)
    if t.status == "failed":
        raise fail(
            f"{path}: the registration failed (status failed), so there is no transform to {use}; "
            "register the images again (ahfd register --help lists what to change)"
        )
    if t.status == "low_confidence":
        warn(f"{path}: the registration is low_confidence; check the result before relying on it")
    return t


def fit_sizes(
    transform: Transform, image: tuple[int, int], like: tuple[int, int] | None, name: str
) -> tuple[Transform, tuple[int, int]]:
    """The transform for an image of size ``image`` (a resized copy of its moving image) and the output size.

    The output is ``like`` when given (the fixed image at any resolution), else the fixed
    frame resized by the image's own factor.

    Raises
    ------
    typer.Exit
        When ``image`` is not a resized copy of the moving image (the aspect differs).
    """
    mh, mw = transform.moving_size
    fx, fy = image[1] / mw, image[0] / mh
    if abs(fx - fy) > ASPECT_TOLERANCE * max(fx, fy) + 1.0 / min(mh, mw):
        raise fail(
            f"{name}: {image[1]}x{image[0]} px is not a resized copy of the {mw}x{mh} px moving image "
            "the transform was found on (the aspect differs); give that image, a channel of it or its "
            "full-resolution original"
        )
    fh, fw = transform.fixed_size
    out = like if like is not None else (max(1, round(fh * fy)), max(1, round(fw * fx)))
    if (image, out) == (transform.moving_size, transform.fixed_size):
        return transform, out
    return transform.rescaled_to(image, out), out


@command()
def apply(
    transform: TransformArg,
    image: Annotated[
        Path,
        typer.Argument(
            help="Image to warp: the moving image, another channel or band of it, or a resized copy "
            "(its full-resolution original); never modified.",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="The warped image (dtype and channels kept).")],
    like: Annotated[
        Path | None,
        typer.Option(
            help="The fixed image (at any resolution): the output takes its size and its metadata "
            "(georeference, pixel size), and must be able to hold them."
        ),
    ] = None,
    level: Annotated[int, typer.Option(min=0, help="Pyramid level of IMAGE (TIFF pyramids).")] = 0,
    inverse: Annotated[
        bool, typer.Option("--inverse", help="Warp a fixed image onto the moving image's frame instead.")
    ] = False,
    force: ForceOpt = False,
) -> None:
    """Warp IMAGE with TRANSFORM onto the fixed image's frame, keeping dtype, channels and metadata."""
    check_outputs([(out, IMAGE)], [p for p in (transform, image, like) if p], force)
    with steps(3) as step:
        step(f"reading {image.name}")
        t = load_transform(transform, "apply")
        t = t.inverse() if inverse else t
        moving = read_raster(image, level=level)
        target = read_raster(like) if like is not None else None
        for path, raster in ((image, moving), (like, target)):
            for note in () if raster is None else raster.meta.unread:
                warn(f"{path}: {note}")
        pixels = moving.pixels
        check_suffix(out, pixels)
        fitted, size = fit_sizes(t, pixels.shape[:2], _size_of(target), str(image))
        meta = _output_meta(out, target, fitted, like)
        step(f"warping {image.name}")
        warped = fitted.warp(pixels, size)
        step(f"writing {out.name}")
        write_raster(out, warped, meta)
    echo(
        [
            f"{image.name}: {pixels.shape[1]}x{pixels.shape[0]} px -> {size[1]}x{size[0]} px through the "
            f"{t.model}{' and its local model' if t.local is not None else ''}" + _rescaling(t, fitted),
            *written([out]),
        ]
    )


def _size_of(raster: Raster | None) -> tuple[int, int] | None:
    return None if raster is None else (int(raster.pixels.shape[0]), int(raster.pixels.shape[1]))


def _rescaling(t: Transform, fitted: Transform) -> str:
    if fitted is t:
        return ""
    (mh, mw), (fh, fw) = t.moving_size, t.fixed_size
    return f" (found on {mw}x{mh} -> {fw}x{fh} px, rescaled)"


def _output_meta(out: Path, target: Raster | None, fitted: Transform, like: Path | None) -> ImageMeta:
    """The output's metadata: the fixed image's (``--like``), else the fixed grid the transform
    recorded (rescaled with it); what the output's format cannot hold is refused with ``--like``
    (the user asked for it), a warning otherwise."""
    if target is None:
        for what in lost_metadata(out, fitted.fixed_meta):
            warn(f"{out}: loses the fixed image's {what.removeprefix('the ')}")
        return fitted.fixed_meta
    refused = lost_metadata(out, target.meta)
    if refused:
        raise fail(f"{out}: would lose {'; '.join(refused)} (asked for with --like {like})")
    return target.meta


@command()
def points(
    transform: TransformArg,
    source: Annotated[
        Path,
        typer.Argument(
            metavar="IN",
            help="Points of the moving image: CSV with an x,y header, or GeoJSON (as QuPath exports it).",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="The mapped points, in the layout of IN.")],
    inverse: Annotated[
        bool, typer.Option("--inverse", help="IN holds fixed-image points: map them to the moving image.")
    ] = False,
    force: ForceOpt = False,
) -> None:
    """Map the points of IN (CSV x,y or GeoJSON) from the moving image to the fixed image (or back)."""
    check_outputs([(out, FILE)], [transform, source], force)
    if out.suffix.lower() != source.suffix.lower():
        raise fail(f"{out}: the points are written in the layout of {source}; give a {source.suffix} output")
    t = load_transform(transform, "apply")
    found = read_point_file(source)
    xy = np.asarray(found.xy, np.float64)
    mapped = t.inverse_points(xy) if inverse else t.map_points(xy)
    lost = int((~np.isfinite(mapped).all(1)).sum())
    if lost:
        raise fail(
            f"{source}: {lost} of {len(xy)} points cannot be mapped back (the local model folds there); "
            "leave them out, or map them the other way"
        )
    found.with_xy(mapped).write(out)
    way = "fixed -> moving" if inverse else "moving -> fixed"
    echo([f"{source.name}: {len(xy)} points, {way} through the {t.model}", *written([out])])


@command()
def export(
    transform: TransformArg,
    out: Annotated[
        Path,
        typer.Option("--out", "-o", help="By suffix: " + ", ".join(EXPORT_FORMATS) + "."),
    ],
    physical: Annotated[
        bool,
        typer.Option(
            "--physical",
            help="ITK: in physical units (the pixel sizes the transform recorded, e.g. µm of an OME-TIFF) "
            "instead of pixels.",
        ),
    ] = False,
    field_step: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="ITK: spacing in fixed pixels of the displacement field of a homography or local model "
            "(finer follows a local model more closely; 2: within about 0.01 px).",
        ),
    ] = None,
    force: ForceOpt = False,
) -> None:
    """Export TRANSFORM for other tools: ITK (.tfm: SimpleITK, ANTs, 3D Slicer) or OpenCV (.yml, .xml)."""
    t = load_transform(transform, "export")
    outputs = [(out, FILE)]
    if out.suffix.lower() in (".tfm", ".txt") and not t.is_affine:  # a displacement field beside it
        outputs.append((field_path(out), FILE))
    check_outputs(outputs, [transform], force)
    spacing = _spacings(t, str(transform)) if physical else ((1.0, 1.0), (1.0, 1.0))
    options = ExportOptions(fixed_spacing=spacing[0], moving_spacing=spacing[1], field_step=field_step)
    files = export_transform(t, out, options)
    echo([f"{transform.name}: the {t.model}{' and its local model' if t.local else ''}", *written(files)])


def _spacings(t: Transform, name: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """``--physical``: the pixel sizes of both frames, in one unit."""
    fixed, moving = t.fixed_meta, t.moving_meta
    if fixed.pixel_size is None or moving.pixel_size is None or fixed.unit is None:
        raise fail(
            f"{name}: --physical needs the pixel sizes of both images, and the transform records "
            f"{'none' if fixed.pixel_size is None and moving.pixel_size is None else 'only one'}; "
            "register images that carry them (OME-TIFF, TIFF resolution, GeoTIFF) or leave out --physical"
        )
    converted = moving.pixel_size_in(fixed.unit)
    if converted is None:
        raise fail(
            f"{name}: the images' pixel sizes are in {fixed.unit} and {moving.unit}; leave out --physical"
        )
    return fixed.pixel_size, converted


#: ``ahfd transform``'s subcommands (``cli.app`` builds the group from this table).
SUBCOMMANDS = {"apply": apply, "points": points, "export": export}
