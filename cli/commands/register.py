"""``ahfd register FIXED MOVING`` and ``ahfd register-batch MANIFEST --out DIR``."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import typer

import register as registration
from cli.console import EXIT_WARNING, counter, detail, echo, fail, warn
from cli.options import RERUN_OPTIONS, TO_STDOUT, ForceOpt, OptionGroup, attribute_help, command
from cli.outputs import IMAGE, JSON, RRD, check_outputs, observing, write_document, written
from infra.io import read_image
from infra.meta import ImageMeta
from infra.raster import lost_metadata, read_raster
from infra.rerun_observer import RerunSink
from register.batch import read_manifest, run_batch
from register.config import OPTIONS
from register.io import check_suffix, report_payload, transform_of, write_registration
from register.observe import batch_blueprint, register_blueprint
from register.prepare import check_pair
from register.shift import centre_shift

from .register_tiled import TILED_ABOVE, TiledOutputs, needs_tiles, read_point_pair, register_tiled

__all__ = ["REGISTER_FLAGS", "REGISTER_OPTIONS", "register", "register_batch", "registration_summary"]

#: Flags of ``ahfd register`` and ``register-batch`` and their types ({field: annotation}): the
#: registration's own table; defaults and help come from RegisterConfig.
REGISTER_FLAGS: dict[str, Any] = OPTIONS
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(registration.RegisterConfig)}
REGISTER_OPTIONS = OptionGroup(
    keyword="reg_config",
    panel="Registration",
    types=REGISTER_FLAGS,
    defaults={k: _DEFAULTS[k] for k in REGISTER_FLAGS},
    build=registration.RegisterConfig,
    helps=attribute_help(registration.RegisterConfig),
    when_omitted={"channel": "Luminance when omitted."},
)


def read_mask(path: Path | None, flag: str, image: np.ndarray, image_path: Path) -> np.ndarray | None:
    """The mask of ``--fixed-mask`` or ``--moving-mask`` (non-zero = use; the first channel of a
    colour image), or None.

    Parameters
    ----------
    path : Path or None
        The mask file, as typed.
    flag : str
        The option that gave it, for the message.
    image : ndarray
        The image it masks (its height and width are the mask's).
    image_path : Path
        That image's file, as typed.

    Returns
    -------
    ndarray or None

    Raises
    ------
    typer.Exit
        When the mask's size is not the image's, or it covers nothing.
    """
    if path is None:
        return None
    mask = read_image(path)
    mask = mask if mask.ndim == 2 else mask[:, :, 0]
    (mh, mw), (h, w) = mask.shape[:2], image.shape[:2]
    if (mh, mw) != (h, w):
        raise fail(
            f"{flag} {path}: {mw}x{mh} px, but the image it masks, {image_path}, is {w}x{h} px; "
            "give a mask of the image's width and height"
        )
    if not np.any(mask):
        raise fail(
            f"{flag} {path}: covers nothing (every pixel is 0); give a mask that is non-zero "
            "where the image may be matched"
        )
    return mask


def warn_unread(metas: dict[Path, ImageMeta]) -> None:
    """A warning per piece of metadata an input holds that could not be read."""
    for path, meta in metas.items():
        for note in meta.unread:
            warn(f"{path}: {note}")


def registration_summary(name: str, result: registration.Registration) -> list[str]:
    """Summary lines of one registration: status, model, inliers, overlap scores, doubts, TRE."""
    lines = [
        f"{name}: {result.status} ({result.modality} modality, from {result.hypothesis}): {result.model}, "
        f"{result.inliers} inliers, {result.matches} ratio-test matches, "
        f"inlier RMSE {result.inlier_rmse:.2f} px",
        f"  overlap NCC {result.before.ncc:.3f} -> {result.after.ncc:.3f}, "
        f"MI {result.before.mi:.3f} -> {result.after.mi:.3f}; {result.timings_s['total']:.2f} s",
        *(f"  doubt: {r}" for r in result.reasons),
    ]
    if result.views is not None:
        lines.append(f"  {result.views.summary()}")
    if result.local_warp is not None and result.local is not None:
        kind = result.local_warp.kind.replace("_", " ")
        lines.append(f"  local: {kind} on top of the {result.model}: {result.local.reason}")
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
        Path | None, typer.Option(help="transform.json: 3x3 moving->fixed, model, sizes" + TO_STDOUT + ".")
    ] = None,
    report: Annotated[
        Path | None, typer.Option(help="report.json: status, inliers, NCC/MI, TRE, times" + TO_STDOUT + ".")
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
    level: Annotated[
        int,
        typer.Option(
            min=0,
            help="Pyramid level of both images (TIFF pyramids; 0: full resolution). The transform is "
            "then the level's: ahfd transform apply rescales it to the full-resolution image.",
        ),
    ] = 0,
    tiled: Annotated[
        Literal["auto", "on", "off"],
        typer.Option(
            help="Register tile by tile, never holding an image whole: coarse to fine on pyramid levels, "
            f"the output written as a tiled pyramidal TIFF. auto: when an image exceeds "
            f"{TILED_ABOVE / 1e6:.0f} MP.",
        ),
    ] = "auto",
    workers: Annotated[
        int,
        typer.Option(
            min=1, help="Tile by tile: local Dask worker processes for the tiles (1: this process's threads)."
        ),
    ] = 1,
    scheduler: Annotated[
        str | None, typer.Option(help="Tile by tile: address of an existing Dask scheduler for the tiles.")
    ] = None,
    force: ForceOpt = False,
    *,
    reg_config: registration.RegisterConfig,
    rerun: RerunSink | None,
) -> None:
    """Align MOVING onto FIXED; exit 1 when the result is low_confidence or failed (see the report)."""
    recording = rerun.path if rerun is not None else None
    inputs = [p for p in (fixed, moving, fixed_mask, moving_mask, points_fixed, points_moving) if p]
    outputs = [(out, IMAGE), (transform, JSON), (report, JSON), (preview, IMAGE), (recording, RRD)]
    check_outputs(outputs, inputs, force)
    if (points_fixed is None) != (points_moving is None):
        raise fail("give both --points-fixed and --points-moving, or neither")
    if needs_tiles(fixed, moving, tiled):
        given: dict[str, object] = {"--preview": preview, "--fixed-mask": fixed_mask}
        given |= {"--moving-mask": moving_mask, "--rerun": rerun, "--level": level}
        unsupported = [flag for flag, value in given.items() if value]
        if unsupported:
            why = "--tiled on" if tiled == "on" else f"an image exceeds {TILED_ABOVE / 1e6:.0f} MP"
            them = "it" if len(unsupported) == 1 else "them"
            raise fail(
                f"{', '.join(unsupported)}: not available tile by tile ({why}); "
                f"leave {them} out, or give --tiled off to read the images whole"
            )
        pair = None if points_fixed is None or points_moving is None else (points_fixed, points_moving)
        written_ = TiledOutputs(out, transform, report)
        register_tiled(fixed, moving, reg_config, written_, points=pair, cluster=(workers, scheduler))
        return
    if workers > 1 or scheduler is not None:
        flag = "--scheduler" if scheduler is not None else "--workers"
        raise fail(f"{flag}: runs the tiles of a tiled registration; give --tiled on, or leave it out")
    fixed_raster, moving_raster = read_raster(fixed, level=level), read_raster(moving, level=level)
    # The images checked now, named by their files (register() would call them fixed and moving).
    names = (str(fixed), str(moving))
    fixed_image, moving_image = check_pair(
        fixed_raster.pixels, moving_raster.pixels, names, reg_config.channel
    )
    metas = (fixed_raster.meta, moving_raster.meta)
    warn_unread({fixed: fixed_raster.meta, moving: moving_raster.meta})
    if out is not None:
        check_suffix(out, moving_image)  # before the work: no silent 16-to-8-bit or float loss
        for lost in lost_metadata(out, fixed_raster.meta):
            warn(f"{out}: loses the fixed image's {lost.removeprefix('the ')}")
    masks = (
        read_mask(fixed_mask, "--fixed-mask", fixed_image, fixed),
        read_mask(moving_mask, "--moving-mask", moving_image, moving),
    )
    points = None
    if points_fixed is not None and points_moving is not None:
        points = read_point_pair(points_fixed, points_moving)
    with observing(rerun, images=(), blueprint=register_blueprint) as observer:
        result = registration.register(
            fixed_image,
            moving_image,
            reg_config,
            fixed_mask=masks[0],
            moving_mask=masks[1],
            points=points,
            observer=observer,
        )
    write_registration(result, moving_image, fixed_image, warped=out, preview=preview, metas=metas)
    if transform is not None:  # then the report, last (as write_registration orders them)
        write_document(transform, transform_of(result, metas).to_dict())
    payload = report_payload(result, metas)
    if report is not None:
        write_document(report, payload)
    images = [] if result.status == "failed" else [out, preview]  # a failed registration writes none
    shift = [] if result.status == "failed" else [f"  {centre_shift(result.transform, *metas).describe()}"]
    summary = [*registration_summary(moving.name, result), *shift]
    echo([*summary, *written([transform, report, *images, recording])])
    detail(["stage times: " + ", ".join(f"{k} {v:.3f} s" for k, v in result.timings_s.items())])
    if result.status != "ok":
        raise fail(f"registration {result.status}: {'; '.join(result.reasons)}", EXIT_WARNING)


@command(REGISTER_OPTIONS, RERUN_OPTIONS)
def register_batch(
    manifest: Annotated[
        Path, typer.Argument(help="JSON list or CSV of pairs (registration/pairs.json format).")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder: one sub-folder per pair and summary.*.")],
    workers: Annotated[int, typer.Option(min=1, help="Local worker processes (1: in-process, no Dask).")] = 2,
    scheduler: Annotated[str | None, typer.Option(help="Address of an existing Dask scheduler.")] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            "-f",
            help="Replace existing outputs: redo the pairs finished in --out, replace the recording.",
        ),
    ] = False,
    *,
    reg_config: registration.RegisterConfig,
    rerun: RerunSink | None,
) -> None:
    """Register every pair of MANIFEST into OUT (resumes: finished pairs are not redone without --force)."""
    if out.exists() and not out.is_dir():
        raise fail(f"{out}: exists and is not a folder; give a folder for --out")
    under = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if under is not None:  # before the work: every pair would fail to write its folder
        raise fail(f"{out}: {under} is a file, not a folder; give a folder for --out")
    recording = rerun.path if rerun is not None else None
    check_outputs([(recording, RRD)], [manifest], force)
    specs = read_manifest(manifest)
    with (
        counter("registering") as progress,
        observing(rerun, images=(), blueprint=batch_blueprint) as observer,
    ):
        rows = run_batch(
            specs,
            out,
            reg_config,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            observer=observer,
            redo=force,
        )
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "low_confidence", "failed", "error")}
    resumed = sum(bool(r.get("resumed")) for r in rows)
    echo(
        [
            f"{len(rows)} pairs ({resumed} already done): "
            + ", ".join(f"{v} {k}" for k, v in counts.items()),
            f"wrote {out / 'summary.md'} and {out / 'summary.json'}",
            *written([recording]),
        ]
    )
    if counts["error"]:
        raise fail(f"{counts['error']} pairs could not be read; see {out / 'summary.md'}", EXIT_WARNING)
    if counts["ok"] < len(rows):  # the status `register` exits 1 for
        doubtful = len(rows) - counts["ok"]
        raise fail(f"{doubtful} pairs are low_confidence or failed; see {out / 'summary.md'}", EXIT_WARNING)
