"""``ahfd register`` on images bigger than memory: coarse to fine on pyramids, warped tile by tile.

:func:`register_tiled` is what ``ahfd register`` runs when an image exceeds
:data:`TILED_ABOVE` pixels (``--tiled auto``) or when asked (``--tiled on``): the transform
is found on a pyramid level within the budget and refined from full-resolution patches
(:func:`register.pyramid.register_pyramid`), and the warped image is written tile by tile as
a tiled, pyramidal file (:func:`register.tiled.write_warped`): neither image is ever held whole.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

import register as registration
from cli.console import EXIT_WARNING, counter, detail, echo, fail, warn
from cli.outputs import stamp, write_document, written
from infra.cluster import close_client, open_client, tile_executor
from infra.io import check_file, is_tiff, read_head
from infra.pyramid import Pyramid, open_pyramid
from infra.raster import lost_metadata
from infra.tiled_writer import check_space
from register.io import check_suffix, read_points
from register.pyramid import PyramidRegistration, register_pyramid
from register.shift import centre_shift
from register.tiled import write_warped

__all__ = ["TILED_ABOVE", "TiledOutputs", "needs_tiles", "read_point_pair", "register_tiled"]

#: Images above this many pixels (either of the two) are registered tile by tile by default.
TILED_ABOVE = 100e6


def needs_tiles(fixed: Path, moving: Path, tiled: str) -> bool:
    """Whether ``--tiled`` (``auto``, ``on``, ``off``) sends the pair to :func:`register_tiled`.

    ``auto`` looks at the sizes of TIFFs (the format of images this large) from their headers;
    other formats are read whole, as OpenCV decodes them.
    """
    if tiled != "auto":
        return tiled == "on"
    for path in (fixed, moving):
        check_file(path)
        if not is_tiff(read_head(path)):
            continue
        with open_pyramid(path) as pyramid:
            h, w = pyramid.levels[0]
            if h * w > TILED_ABOVE:
                return True
    return False


def read_point_pair(fixed: Path, moving: Path) -> tuple[np.ndarray, np.ndarray]:
    """The points of ``--points-fixed`` and ``--points-moving``, as many in both files.

    Raises
    ------
    typer.Exit
        When the files hold different numbers of points, naming both as typed.
    """
    pf, pm = read_points(fixed), read_points(moving)
    if len(pf) != len(pm):
        raise fail(
            f"--points-fixed {fixed}: {len(pf)} points, but --points-moving {moving} has {len(pm)}; "
            "row i of both files must be the same point"
        )
    return pf, pm


@dataclass(frozen=True)
class TiledOutputs:
    """What a tiled registration writes (None: not asked for)."""

    out: Path | None
    transform: Path | None
    report: Path | None


def register_tiled(
    fixed: Path,
    moving: Path,
    config: registration.RegisterConfig,
    outputs: TiledOutputs,
    *,
    points: tuple[Path, Path] | None,
    cluster: tuple[int, str | None] = (1, None),
) -> None:
    """Register MOVING onto FIXED tile by tile and write the outputs; exit 1 unless ``ok``.

    ``cluster`` = (``--workers``, ``--scheduler``): where the warp's tiles run (1 and None: on
    this process's threads).
    """
    out = outputs.out
    with open_pyramid(fixed) as fp, open_pyramid(moving) as mp:
        for path, pyramid in ((fixed, fp), (moving, mp)):
            for note in pyramid.meta.unread:
                warn(f"{path}: {note}")
        if out is not None:
            check_suffix(out, np.zeros((1, 1, mp.channels) if mp.channels > 1 else (1, 1), mp.dtype))
            check_space(out, fp.levels[0], mp.dtype, mp.channels, fp.meta)  # before the work
            for lost in lost_metadata(out, fp.meta):
                warn(f"{out}: loses the fixed image's {lost.removeprefix('the ')}")
        known = None if points is None else read_point_pair(*points)
        with counter("patches") as progress:
            result = register_pyramid(
                fp, mp, config, points=known, progress=lambda stage, done, total: progress(done, total)
            )
        if out is not None and result.status != "failed":
            _write_tiles(out, mp, result, fp, cluster)
        if outputs.transform is not None:
            write_document(outputs.transform, result.transform.to_dict())
        if outputs.report is not None:
            write_document(outputs.report, _report(result, fp, mp))
        images = [] if result.status == "failed" else [out]
        echo([*_summary(moving.name, result, fp, mp), *written([outputs.transform, outputs.report, *images])])
    detail(["stage times: " + ", ".join(f"{k} {v:.3f} s" for k, v in result.timings_s.items())])
    if result.status != "ok":
        raise fail(f"registration {result.status}: {'; '.join(result.reasons)}", EXIT_WARNING)


def _write_tiles(
    out: Path, moving: Pyramid, result: PyramidRegistration, fixed: Pyramid, cluster: tuple[int, str | None]
) -> None:
    """The warped image, tile by tile, on threads or the Dask cluster ``cluster`` asks for."""
    workers, scheduler = cluster
    client, local = open_client(workers, scheduler, tasks=workers)
    try:
        with tile_executor(client) as executor, counter("tiles") as progress:
            write_warped(out, moving, result.transform, fixed.meta, progress=progress, executor=executor)
    finally:
        close_client(client, local)


def _report(result: PyramidRegistration, fixed: Pyramid, moving: Pyramid) -> dict:
    """``report.json`` of a tiled registration: the outcome, the shift and how it was refined."""
    t = result.transform
    shift = None if result.status == "failed" else centre_shift(t, fixed.meta, moving.meta).to_dict()
    return stamp(
        {
            "status": result.status,
            "reasons": list(result.reasons),
            "model": t.model,
            "local": t.local is not None,
            "tiled": True,
            "fixed_size": list(t.fixed_size),
            "moving_size": list(t.moving_size),
            "tre": None if result.tre is None else result.tre.to_dict(),
            "shift": shift,
            "coarse_to_fine": result.to_dict(),
        }
    )


def _summary(name: str, result: PyramidRegistration, fixed: Pyramid, moving: Pyramid) -> list[str]:
    t = result.transform
    (fh, fw), (mh, mw) = fixed.levels[result.levels[0]], moving.levels[result.levels[1]]
    rounds = [f"round {k + 1}: {r.used}/{r.patches} patches" for k, r in enumerate(result.rounds)]
    lines = [
        ", ".join(
            [
                f"{name}: {result.status} ({t.model}{' + spline' if t.local is not None else ''}), tile by "
                f"tile: coarse on {fw}x{fh} and {mw}x{mh} px "
                f"(levels {result.levels[0]} and {result.levels[1]})",
                *(rounds or ["no patch rounds"]),
            ]
        ),
        *(f"  doubt: {r}" for r in result.reasons),
    ]
    for label, tre in (("TRE", result.tre), ("coarse level alone", result.coarse_tre)):
        if tre is not None:
            lines.append(
                f"  {label} over {tre.errors.size} points: median {tre.median:.2f} px, max {tre.max:.2f} px"
            )
    if result.status != "failed":
        lines.append(f"  {centre_shift(t, fixed.meta, moving.meta).describe()}")
    return lines
