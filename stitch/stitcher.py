"""The stitcher: the stages of :mod:`stitch` in order, the configuration read here only.

:meth:`Stitcher.stitch` reads as the pipeline: load (:mod:`stitch.load`) -> AHFD features,
their entropy coverage, pairwise fits and the match graph (:mod:`stitch.pairs`) -> camera
estimation, bundle adjustment and wave correction (:mod:`stitch.cameras`) -> warp at the
seam scale (:mod:`stitch.warp`) -> exposure compensation (:mod:`stitch.exposure`) -> seams
(:mod:`stitch.seam`) -> compositing at the compose scale (:mod:`stitch.compose`, with
:mod:`stitch.blend`'s blenders) -> optional crop (:mod:`stitch.crop`). Camera estimation,
adjustment, warping, compensation, seams and blending are OpenCV's ``cv2.detail`` classes,
fed with AHFD features and matches, the same call sequence as OpenCV's ``Stitcher``.
Conventions: (x, y) float32 pixels; pairwise motion ``x_j ~ H x_i``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ahfd.observe import NULL_OBSERVER, Observer
from infra.meta import ImageMeta
from infra.timing import Timer

from .cameras import (
    bundle_adjust,
    control_points,
    describe_cameras,
    estimate_cameras,
    image_features,
    matches_info,
    reprojection_error,
    wave_correct,
)
from .compose import compose
from .config import StitchConfig
from .crop import crop
from .exposure import fit_gains
from .load import ImageInput, load
from .observe import log_pairs, log_stitch
from .pairs import Fitting, coverages, find_features, largest_component, match_pairs
from .pixel_size import panorama_pixel_size
from .seam import find_seams
from .types import Camera, Canvas, ControlPoints, Dropped, PairFit, PairInfo, PixelSize, StitchReport
from .warp import check_canvas, warp_images, warp_scale

__all__ = ["CONTROL_POINTS", "Stitcher", "stitch"]

#: Inlier matches kept per pair in the report, for a Hugin project's control points.
CONTROL_POINTS = 40


class Stitcher:
    """Stitch overlapping photos (panorama mode) or scans (scans mode) into one image.

    Parameters
    ----------
    config : StitchConfig, optional
    """

    def __init__(self, config: StitchConfig | None = None) -> None:
        self.config = config or StitchConfig()

    def stitch(
        self,
        images: Sequence[ImageInput],
        masks: Sequence[ImageInput | None] | None = None,
        *,
        names: Sequence[str] | None = None,
        observer: Observer = NULL_OBSERVER,
        progress: Callable[[str], None] | None = None,
    ) -> tuple[np.ndarray, StitchReport]:
        """Stitch ``images`` (paths or arrays, in order) into one panorama.

        Parameters
        ----------
        images : sequence of ndarray or path
            At least two overlapping images: grey, BGR or BGRA, 8 or 16 bit; a BGRA image's
            transparent pixels (alpha below half) are left out of features, seams and blending. Files of a set
            above ``config.keep_megapix`` are read again when composed.
        masks : sequence of (ndarray or path or None), optional
            Per image, non-zero where features may be found (the maximum of the colour
            channels for a colour mask), of the image's size.
        names : sequence of str, optional
            Names for messages and the report (file names by default).
        observer : Observer, optional
            Receives ``detect/<name>`` per image and ``stitch/...`` (:mod:`stitch.observe`).
        progress : callable, optional
            Called with each stage's name as it starts.

        Returns
        -------
        panorama : (H, W, 3) or (H, W, 4) uint8 or uint16
            BGR, black outside the images; 16 bit when any input is. BGRA when an input had
            transparent pixels (its alpha masks it): alpha 0 outside the images.
        report : StitchReport

        Raises
        ------
        StitchError
            Naming the images, for inputs that cannot be stitched.
        """
        c, timer = self.config, Timer(progress)
        mode, surface, threshold = c.camera, c.surface, c.confidence_threshold
        with timer("load"):
            megapix = (c.work_megapix, c.seam_megapix, c.compose_megapix)
            loaded = load(images, masks, names, megapix, c.keep_megapix)
        names, scales = loaded.names, loaded.scales
        with timer("features"):
            features = find_features(loaded.work, loaded.work_masks, names, c.features, observer)
            coverage = coverages(loaded.work, loaded.work_masks, features, c.features.entropy.block_size)
        with timer("match"):
            fitting = Fitting(c.matching, mode.model, c.estimator, c.reproj_threshold, threshold)
            fits = match_pairs(features, fitting, c.range_width)
        if observer.enabled:
            log_pairs(observer, names, fits)
        with timer("graph"):
            keep, dropped = largest_component(len(names), fits, names, threshold)
            kept = [names[k] for k in keep]
            feats = image_features([features[k] for k in keep])
            infos = matches_info(keep, fits, threshold)
        with timer("estimate"):
            cameras = estimate_cameras(feats, infos, kept, mode)
        with timer("adjust"):
            cameras = bundle_adjust(feats, infos, cameras, kept, mode, threshold)
        with timer("wave_correct"):
            cameras = wave_correct(cameras, mode, surface)
            error = reprojection_error(cameras, features, keep, fits, mode, threshold) / scales.work
        with timer("warp"):
            sizes = [loaded.sizes[k] for k in keep]
            composed = [(round(h * scales.compose), round(w * scales.compose)) for h, w in sizes]
            limits = (c.max_canvas_side, c.max_canvas_megapix)
            aspect = scales.compose / scales.work
            x0, y0, _, _ = check_canvas(cameras, composed, kept, aspect, surface, limits)
            low = warp_images([loaded.seam[k] for k in keep], cameras, scales.seam / scales.work, surface)
        with timer("compensate"):
            gains = fit_gains(low, c.exposure)
        with timer("seams"):
            seams = find_seams(low, c.seam_finder)
        with timer("blend"):
            panorama, mask = compose(
                loaded, keep, cameras, gains, seams, surface, c.blender, c.blend_strength
            )
        panorama = with_alpha(panorama, mask, [loaded.seam[k] for k in keep])
        origin = (0, 0)
        if c.crop:
            with timer("crop"):
                panorama, origin = crop(panorama, mask)
        geometry = (
            describe_cameras(cameras, keep, names, sizes, (scales.work, scales.compose), mode),
            Canvas(
                round(warp_scale(cameras) * aspect, 6),
                scales.compose,
                (x0 + origin[0], y0 + origin[1]),
                (int(panorama.shape[0]), int(panorama.shape[1])),
            ),
            control_points(features, keep, fits, scales.work, threshold, CONTROL_POINTS),
        )
        report = make_report(
            c, panorama, kept, dropped, names, fits, error, coverage, timer.total(), geometry, loaded.metas
        )
        report = dataclasses.replace(report, warnings=loaded.notes)
        if observer.enabled:
            log_stitch(observer, report, panorama, cameras, sizes, (scales.work, scales.compose), origin, c)
        return panorama, report


def with_alpha(panorama: np.ndarray, mask: np.ndarray, seams: Sequence[np.ndarray]) -> np.ndarray:
    """The panorama with its mask as alpha when an input had transparent pixels (BGRA seams)."""
    if not any(s.ndim == 3 and s.shape[2] == 4 for s in seams):
        return panorama
    top = np.iinfo(panorama.dtype).max
    return np.dstack([panorama, (mask > 0).astype(panorama.dtype) * top])


def make_report(
    config: StitchConfig,
    panorama: np.ndarray,
    kept: Sequence[str],
    dropped: Sequence[Dropped],
    names: Sequence[str],
    fits: Sequence[PairFit],
    error: float,
    coverage: Sequence[float],
    timings: dict[str, float],
    geometry: tuple[tuple[Camera, ...], Canvas, tuple[ControlPoints, ...]],
    metas: Sequence[ImageMeta] = (),
) -> StitchReport:
    """The report of a stitch: figures rounded to 4 decimals; ``geometry`` is the cameras, the
    canvas and the control points, ``metas`` the inputs' metadata (for the pixel size)."""
    cams, canvas, points = geometry
    pixel_size = panorama_pixel_size(metas, cams, canvas, config.surface) if metas else PixelSize()
    return StitchReport(
        status="ok" if not dropped else "partial",
        mode=config.mode,
        warper=config.surface,
        images_used=tuple(kept),
        images_dropped=tuple(dropped),
        pairs=tuple(
            PairInfo((names[f.i], names[f.j]), f.matches, f.inliers, round(f.confidence, 4)) for f in fits
        ),
        reprojection_error_px=round(error, 4),
        entropy_coverage={n: round(v, 4) for n, v in zip(names, coverage, strict=True)},
        size=(int(panorama.shape[0]), int(panorama.shape[1])),
        timings_s=timings,
        cameras=cams,
        canvas=canvas,
        control_points=points,
        pixel_size=pixel_size,
    )


def stitch(
    images: Sequence[ImageInput], config: StitchConfig | None = None, **kwargs: Any
) -> tuple[np.ndarray, StitchReport]:
    """Shorthand for ``Stitcher(config).stitch(images, **kwargs)``."""
    return Stitcher(config).stitch(images, **kwargs)
