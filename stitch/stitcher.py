"""The stitcher: the stages of :mod:`stitch` in order, the configuration read here only.

:meth:`Stitcher.stitch` reads as the pipeline: load (:mod:`stitch.load`) -> AHFD features,
their entropy coverage, pairwise fits and the match graph (:mod:`stitch.pairs`) -> camera
estimation, bundle adjustment and wave correction (:mod:`stitch.cameras`) -> warp at the
seam scale (:mod:`stitch.warp`) -> exposure compensation (:mod:`stitch.exposure`) -> seams
(:mod:`stitch.seam`) -> compositing at the compose scale (:mod:`stitch.compose`, with
:mod:`stitch.blend`'s blenders) -> optional crop (:mod:`stitch.crop`); or, for canvases
bigger than memory, compositing tile by tile into a tiled TIFF (:mod:`stitch.tiled`,
:meth:`Stitcher.stitch_to`). Camera estimation,
adjustment, warping, compensation, seams and blending are OpenCV's ``cv2.detail`` classes,
fed with AHFD features and matches, the same call sequence as OpenCV's ``Stitcher``.
Conventions: (x, y) float32 pixels; pairwise motion ``x_j ~ H x_i``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ahfd.observe import NULL_OBSERVER, Observer
from ahfd.views import ViewConfig
from infra.meta import ImageMeta
from infra.raster import write_raster
from infra.timing import Timer

from .cameras import (
    control_points,
    describe_cameras,
    reprojection_error,
    solve_cameras,
    wave_correct,
)
from .compose import compose
from .config import StitchConfig
from .crop import crop
from .errors import StitchError
from .evidence import doubt, stretched
from .exposure import fit_gains
from .load import ImageInput, Loaded, load
from .observe import log_pairs, log_stitch
from .pairs import Fitting, coverages, find_features, largest_component, match_pairs
from .pixel_size import panorama_pixel_size
from .seam import find_seams
from .tiled import TILED_SUFFIXES, compose_tiled
from .types import (
    Camera,
    Canvas,
    ControlPoints,
    Dropped,
    PairFit,
    PairInfo,
    PixelSize,
    StitchReport,
    ViewRetry,
)
from .views import retry_left_out
from .warp import canvas_bounds, check_canvas, over_limits, warp_images, warp_scale

__all__ = ["CONTROL_POINTS", "Stitcher", "stitch"]

#: Inlier matches kept per pair in the report, for a Hugin project's control points.
CONTROL_POINTS = 40


@dataclass(frozen=True)
class _Plan:
    """Everything a stitch knows before compositing (:meth:`Stitcher._plan`)."""

    loaded: Loaded
    keep: list[int]
    kept: list[str]
    dropped: list[Dropped]
    features: list[Any]
    fits: list[PairFit]
    coverage: list[float]
    cameras: list[cv2.detail.CameraParams]
    error: float
    sizes: list[tuple[int, int]]
    canvas: tuple[int, int, int, int]
    gains: list[np.ndarray]
    seams: list[np.ndarray]
    tiled: bool
    doubt: str | None = None
    notes: tuple[str, ...] = ()
    views: tuple[ViewRetry, ...] = ()


class _ViewsNotHeldError(StitchError):
    """Raised by :meth:`Stitcher._plan` when the cameras stretch an image of a pair that view
    synthesis found (``doubt``; ``views`` the retries): the stitch is planned again without them
    (:meth:`Stitcher._without_views`), so it does not leave :meth:`Stitcher._believable`."""

    def __init__(self, doubt: str, views: tuple[ViewRetry, ...]) -> None:
        super().__init__(doubt)
        self.doubt, self.views = doubt, views


def _check_views_held(
    unlikely: str | None, described: Sequence[Camera], warp: tuple[float, str], retries: Sequence[ViewRetry]
) -> None:
    """Raise :class:`_ViewsNotHeldError` when the cameras stretch an image of a pair that view
    synthesis found (``warp``: the panorama's scale and surface): the plan stops there."""
    joined = {name for v in retries if v.verified for name in v.images}
    if unlikely is not None and joined & set(stretched(described, *warp)):
        raise _ViewsNotHeldError(unlikely, tuple(retries))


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
        """Stitch ``images`` (paths or arrays, in order) into one panorama, in memory.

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
            Naming the images, for inputs that cannot be stitched; for a panorama composed tile by
            tile (``config.tiled``), which :meth:`stitch_to` writes to a file.
        """
        timer = Timer(progress)
        stitcher, plan = self._believable(images, masks, names, observer, timer)
        if plan.tiled:
            raise StitchError(
                _tiled_message(
                    plan, stitcher.config, "use Stitcher.stitch_to(path, images) to compose it tile by tile"
                )
            )
        return stitcher._in_memory(plan, observer, timer)

    def stitch_to(
        self,
        path: str | Path,
        images: Sequence[ImageInput],
        masks: Sequence[ImageInput | None] | None = None,
        *,
        names: Sequence[str] | None = None,
        observer: Observer = NULL_OBSERVER,
        progress: Callable[[str], None] | None = None,
        tiles: Callable[[int, int], None] | None = None,
        write: Callable[[Path, np.ndarray, StitchReport], None] | None = None,
    ) -> StitchReport:
        """Stitch ``images`` and write the panorama to ``path``: in memory as :meth:`stitch`, or
        tile by tile (``config.tiled``: ``"on"``, or ``"auto"`` and a canvas over the limits) as a
        tiled, pyramidal TIFF (OME-TIFF for ``.ome.tif``, with the panorama's pixel size).

        Parameters
        ----------
        path : str or Path
            The output; ``.tif``, ``.tiff`` or ``.ome.tif`` when tiled.
        images, masks, names, observer, progress
            As :meth:`stitch` (the observer is not shown a tiled panorama).
        tiles : callable, optional
            ``tiles(done, total)`` as tiles are written (all levels counted), when tiled.
        write : callable, optional
            ``write(path, panorama, report)`` writes an in-memory panorama; default
            :func:`infra.raster.write_raster` with the report's pixel size.

        Returns
        -------
        StitchReport
            With ``output`` = ``path``.

        Raises
        ------
        StitchError
            As :meth:`stitch`; tiled: a crop, a compose scale other than 1, an output that is not a TIFF.
        OutputError
            When the output cannot be written (up front when the disk cannot hold it).
        """
        path = Path(path)
        timer = Timer(progress)
        if self.config.tiled == "on":
            check_tiled(path, self.config)
        stitcher, plan = self._believable(images, masks, names, observer, timer)
        return stitcher._compose_to(path, plan, observer, timer, tiles, write)

    def _compose_to(
        self,
        path: Path,
        plan: _Plan,
        observer: Observer,
        timer: Timer,
        tiles: Callable[[int, int], None] | None,
        write: Callable[[Path, np.ndarray, StitchReport], None] | None,
    ) -> StitchReport:
        """Compose a planned stitch into ``path``: in memory, or tile by tile (:meth:`stitch_to`)."""
        c = self.config
        if not plan.tiled:
            panorama, report = self._in_memory(plan, observer, timer)
            report = dataclasses.replace(report, output=str(path))
            if write is None:
                write_raster(path, panorama, report.pixel_size.meta)
            else:
                write(path, panorama, report)
            return report
        if c.tiled != "on":
            check_tiled(path, c, _tiled_message(plan, c, "so it is composed tile by tile"))
        report = self._report(plan, plan_size(plan), (0, 0), timer)
        with timer("blend"):
            size = compose_tiled(
                path,
                plan.loaded,
                plan.keep,
                plan.cameras,
                plan.gains,
                plan.seams,
                c.surface,
                (c.blender, c.blend_strength),
                report.pixel_size.meta,
                c.tile_size,
                tiles,
            )
        return dataclasses.replace(self._report(plan, size, (0, 0), timer), output=str(path))

    def _plan(
        self,
        images: Sequence[ImageInput],
        masks: Sequence[ImageInput | None] | None,
        names: Sequence[str] | None,
        observer: Observer,
        timer: Timer,
    ) -> _Plan:
        """The stages before compositing: load, features, matches, cameras, canvas, gains, seams."""
        c = self.config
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
            retries: tuple[ViewRetry, ...] = ()
            if c.views:
                settings = (ViewConfig(), c.features)
                features, fits, retries = retry_left_out(
                    loaded.work, loaded.work_masks, names, features, fits, fitting, settings
                )
        if observer.enabled:
            log_pairs(observer, names, fits, retries)
        with timer("graph"):
            keep, dropped = largest_component(
                len(names), fits, names, threshold, c.mode, c.range_width, loaded.labels
            )
            kept = [names[k] for k in keep]
        with timer("estimate"):
            cameras = solve_cameras(mode, keep, fits, features, kept, threshold)
        with timer("wave_correct"):
            cameras = wave_correct(cameras, mode, surface)
            error = reprojection_error(cameras, features, keep, fits, mode, threshold) / scales.work
            sizes = [loaded.sizes[k] for k in keep]
            described = describe_cameras(cameras, keep, names, sizes, (scales.work, scales.compose), mode)
            warped_scale = warp_scale(cameras) * scales.compose / scales.work
            unlikely = doubt(described, warped_scale, surface)
        _check_views_held(unlikely, described, (warped_scale, surface), retries)
        with timer("warp"):
            composed = [(round(h * scales.compose), round(w * scales.compose)) for h, w in sizes]
            limits = (c.max_canvas_side, c.max_canvas_megapix)
            aspect = scales.compose / scales.work
            canvas = canvas_bounds(cameras, composed, aspect, surface)
            tiled = c.tiled == "on" or (c.tiled == "auto" and over_limits(canvas[2], canvas[3], limits))
            if not tiled:
                check_canvas(cameras, composed, kept, aspect, surface, limits)
            low = warp_images([loaded.seam[k] for k in keep], cameras, scales.seam / scales.work, surface)
        with timer("compensate"):
            gains = fit_gains(low, c.exposure)
        with timer("seams"):
            seams = find_seams(low, c.seam_finder)
        return _Plan(
            loaded, list(keep), kept, list(dropped), list(features), list(fits), list(coverage),
            list(cameras), error, sizes, canvas, gains, seams, tiled, unlikely, views=retries,
        )  # fmt: skip

    def _believable(
        self,
        images: Sequence[ImageInput],
        masks: Sequence[ImageInput | None] | None,
        names: Sequence[str] | None,
        observer: Observer,
        timer: Timer,
    ) -> tuple[Stitcher, _Plan]:
        """:meth:`_plan`, and the model the evidence supports: a panorama whose cameras stretch an
        image (:func:`stitch.evidence.doubt`) is planned again as scans (affine); kept, and
        reported ``doubtful``, when the scans do no better. A doubtful plan that holds pairs
        found by view synthesis is planned again without them (:meth:`_without_views`)."""
        try:
            plan = self._plan(images, masks, names, observer, timer)
        except _ViewsNotHeldError as held:
            return self._without_views(held, (images, masks, names), observer, timer)
        if plan.doubt is None or self.config.mode != "panorama":
            return self, plan
        flat = Stitcher(dataclasses.replace(self.config, mode="scans", warper=None))
        try:
            try:
                other = flat._plan(images, masks, names, NULL_OBSERVER, timer)
            except _ViewsNotHeldError:  # the scans cannot hold the views either: without them
                flat = Stitcher(dataclasses.replace(flat.config, views=False))
                other = flat._plan(images, masks, names, NULL_OBSERVER, timer)
        except StitchError:
            return self, plan
        if other.doubt is not None or len(other.keep) < len(plan.keep):
            return self, plan
        note = f"{plan.doubt}: stitched as scans (affine) instead, which the matches support"
        return flat, dataclasses.replace(other, notes=(note,))

    def _without_views(
        self,
        held: _ViewsNotHeldError,
        inputs: tuple[Sequence[ImageInput], Sequence[ImageInput | None] | None, Sequence[str] | None],
        observer: Observer,
        timer: Timer,
    ) -> tuple[Stitcher, _Plan]:
        """The stitch planned again without view synthesis, because the cameras cannot hold the
        views it matched (a plane seen at a slant is no rotating camera's view, nor a scan's): the
        images it joined are left out, as before, and a warning says why; an error that says so
        when nothing is left to stitch. ``inputs`` is (images, masks, names) as :meth:`stitch` takes them."""
        found = "; ".join(
            f"{v.images[0]} - {v.images[1]} ({' / '.join(v.views or ())})" for v in held.views if v.verified
        )
        why = (
            f"view synthesis matched {found}, but the cameras cannot hold those views ({held.doubt}); "
            "they were left out (ahfd register aligns a plane seen at a slant)"
        )
        plain = Stitcher(dataclasses.replace(self.config, views=False))
        try:
            stitcher, other = plain._believable(*inputs, observer, timer)
        except StitchError as e:
            raise StitchError(f"{e}; {why}") from e
        if observer.enabled:  # the re-plan's table again, with the retries that were left out
            log_pairs(observer, other.loaded.names, other.fits, held.views)
        return stitcher, dataclasses.replace(other, notes=(*other.notes, why), views=held.views)

    def _in_memory(self, plan: _Plan, observer: Observer, timer: Timer) -> tuple[np.ndarray, StitchReport]:
        """Compose, crop and report a planned stitch in memory."""
        c, loaded, keep = self.config, plan.loaded, plan.keep
        with timer("blend"):
            panorama, mask = compose(
                loaded, keep, plan.cameras, plan.gains, plan.seams, c.surface, c.blender, c.blend_strength
            )
        panorama = with_alpha(panorama, mask, [loaded.seam[k] for k in keep])
        origin = (0, 0)
        if c.crop:
            with timer("crop"):
                panorama, origin = crop(panorama, mask)
        report = self._report(plan, (int(panorama.shape[0]), int(panorama.shape[1])), origin, timer)
        if observer.enabled:
            scales = (loaded.scales.work, loaded.scales.compose)
            log_stitch(observer, report, panorama, plan.cameras, plan.sizes, scales, origin, c)
        return panorama, report

    def _report(
        self, plan: _Plan, size: tuple[int, int], origin: tuple[int, int], timer: Timer
    ) -> StitchReport:
        """The report of a planned stitch whose panorama is ``size`` (h, w), cropped at ``origin``."""
        c, loaded, scales = self.config, plan.loaded, plan.loaded.scales
        aspect = scales.compose / scales.work
        x0, y0 = plan.canvas[:2]
        geometry = (
            describe_cameras(
                plan.cameras, plan.keep, loaded.names, plan.sizes, (scales.work, scales.compose), c.camera
            ),
            Canvas(
                round(warp_scale(plan.cameras) * aspect, 6),
                scales.compose,
                (x0 + origin[0], y0 + origin[1]),
                size,
            ),
            control_points(
                plan.features, plan.keep, plan.fits, scales.work, c.confidence_threshold, CONTROL_POINTS
            ),
        )
        report = make_report(
            c, size, plan.kept, plan.dropped, loaded.names, plan.fits, plan.error, plan.coverage,
            timer.total(), geometry, loaded.metas, (*plan.notes, *loaded.notes), plan.views,
        )  # fmt: skip
        if plan.doubt is None:
            return report
        others = [
            f
            for f, given in (("--mode scans", c.mode == "scans"), ("--warper plane", c.warper == "plane"))
            if not given
        ]
        why = f"{plan.doubt}; check the panorama" + (f", or try {' or '.join(others)}" if others else "")
        return dataclasses.replace(report, status="doubtful", warnings=(*report.warnings, why))


def plan_size(plan: _Plan) -> tuple[int, int]:
    """(height, width) of a planned panorama: its canvas's (the tiled panorama may be a pixel smaller)."""
    return plan.canvas[3], plan.canvas[2]


def check_tiled(path: Path, config: StitchConfig, why: str = "") -> None:
    """Refuse, before compositing tile by tile, what the tiled path cannot do: another output
    than a TIFF, a crop."""
    lead = f"{why}: " if why else ""
    if not path.name.lower().endswith(TILED_SUFFIXES):
        raise StitchError(
            f"{lead}{path}: a panorama composed tile by tile is written as a tiled TIFF; give -o NAME.tif "
            "(or .ome.tif)"
        )
    if config.crop:
        raise StitchError(
            f"{lead}--crop needs the whole panorama's mask and is not done tile by tile; omit --crop"
        )


def _tiled_message(plan: _Plan, config: StitchConfig, fix: str) -> str:
    width, height = plan.canvas[2], plan.canvas[3]
    if config.tiled == "on":
        return f"tiled='on' writes the panorama ({width} x {height} px) to a file: {fix}"
    return (
        f"the panorama of {', '.join(plan.kept)} would be {width} x {height} px, over the in-memory limits "
        f"({config.max_canvas_side} px a side, {config.max_canvas_megapix:g} megapixels), {fix}"
    )


def with_alpha(panorama: np.ndarray, mask: np.ndarray, seams: Sequence[np.ndarray]) -> np.ndarray:
    """The panorama with its mask as alpha when an input had transparent pixels (BGRA seams)."""
    if not any(s.ndim == 3 and s.shape[2] == 4 for s in seams):
        return panorama
    top = np.iinfo(panorama.dtype).max
    return np.dstack([panorama, (mask > 0).astype(panorama.dtype) * top])


def make_report(
    config: StitchConfig,
    size: tuple[int, int],
    kept: Sequence[str],
    dropped: Sequence[Dropped],
    names: Sequence[str],
    fits: Sequence[PairFit],
    error: float,
    coverage: Sequence[float],
    timings: dict[str, float],
    geometry: tuple[tuple[Camera, ...], Canvas, tuple[ControlPoints, ...]],
    metas: Sequence[ImageMeta] = (),
    notes: Sequence[str] = (),
    views: Sequence[ViewRetry] = (),
) -> StitchReport:
    """The report of a stitch whose panorama is ``size`` (height, width): figures rounded to 4
    decimals; ``geometry`` is the cameras, the canvas and the control points, ``metas`` the
    inputs' metadata (for the pixel size), ``notes`` the warnings of loading them, ``views`` the
    pairs matched again on synthetic views."""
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
        size=size,
        timings_s=timings,
        cameras=cams,
        canvas=canvas,
        control_points=points,
        pixel_size=pixel_size,
        warnings=tuple(notes),
        views=tuple(views),
    )


def stitch(
    images: Sequence[ImageInput], config: StitchConfig | None = None, **kwargs: Any
) -> tuple[np.ndarray, StitchReport]:
    """Shorthand for ``Stitcher(config).stitch(images, **kwargs)``."""
    return Stitcher(config).stitch(images, **kwargs)
