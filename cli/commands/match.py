"""``ahfd match IMAGE1 IMAGE2``: matches and a verified homography ``x2 ~ H x1``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ahfd.config import AHFDConfig, MatchConfig
from ahfd.views import ViewConfig
from cli.commands.detect import features_summary
from cli.console import EXIT_WARNING, echo, fail, steps
from cli.options import (
    AHFD_OPTIONS,
    HOMOGRAPHY_OPTIONS,
    MATCH_OPTIONS,
    RERUN_OPTIONS,
    TO_STDOUT,
    DrawOpt,
    ForceOpt,
    ImageArg,
    command,
)
from cli.outputs import IMAGE, JSON, RRD, check_outputs, observing, write_document, written
from infra.output import write_image
from infra.rerun_observer import RerunSink
from pair.draw import draw_matches
from pair.homography import HomographyConfig
from pair.payload import match_payload
from pair.run import PairResult, run_pair
from pair.views import views_summary

__all__ = ["ViewsOpt", "match", "matched", "pair_summary"]

#: ``--views/--no-views``: the view-synthesis retry of a pair whose plain match fails.
ViewsOpt = Annotated[
    bool,
    typer.Option(
        "--views/--no-views",
        help="When the plain match verifies no homography, retry on affine-simulated views "
        "(ASIFT tilts, MODS order); pairs that verify at once never pay for it.",
    ),
]


def pair_summary(pair: PairResult, homography: HomographyConfig) -> list[str]:
    """Summary lines on both images, the matching and the estimation."""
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
        wanted = homography.needed(len(matches))
        verdict = "" if fit.verified else f"; unverified: needs more than {wanted:.0f} inliers"
        lines.append(f"homography: {inliers} inliers ({inliers / len(matches):.0%}), {method}{verdict}")
    return [*lines, *views_summary(pair.views)]


def matched(
    paths: tuple[Path, Path],
    config: AHFDConfig,
    match_config: MatchConfig,
    homography: HomographyConfig,
    rerun: RerunSink | None,
    views: ViewConfig | None = ViewConfig(),  # noqa: B008 (frozen: one shared default is safe)
) -> PairResult:
    """:func:`pair.run.run_pair` with the ``--rerun`` observer and progress on a terminal."""
    with observing(rerun, images=("image1", "image2"), pairs=("pair",)) as observer, steps(5) as step:
        return run_pair(paths, config, match_config, homography, observer, progress=step, views=views)


@command(AHFD_OPTIONS, MATCH_OPTIONS, HOMOGRAPHY_OPTIONS, RERUN_OPTIONS)
def match(
    image1: ImageArg,
    image2: ImageArg,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Write matches, tau, inliers and H as JSON here" + TO_STDOUT + "."),
    ] = None,
    draw: DrawOpt = None,
    force: ForceOpt = False,
    views: ViewsOpt = True,
    *,
    config: AHFDConfig,
    match_config: MatchConfig,
    homography: HomographyConfig,
    rerun: RerunSink | None,
) -> None:
    """Match IMAGE1 to IMAGE2 and fit a homography x2 ~ H x1; exit 1 when none is verified."""
    recording = rerun.path if rerun is not None else None
    check_outputs([(out, JSON), (draw, IMAGE), (recording, RRD)], [image1, image2], force)
    pair = matched((image1, image2), config, match_config, homography, rerun, ViewConfig() if views else None)
    if out:
        write_document(out, match_payload(pair, config, match_config, homography))
    if draw:
        write_image(draw, draw_matches(pair))
    echo([*pair_summary(pair, homography), *written([out, draw, recording])])
    if not pair.fit.verified:
        raise fail(
            "no verified homography; do the images overlap? Try --ratio 0.8 or more --max-keypoints",
            EXIT_WARNING,
        )
