"""Registration of images bigger than memory, coarse to fine: :func:`register_pyramid`.

Stages: coarse (the finest pyramid level of each image that fits ``budget_pixels``, read whole
and registered by :func:`register.register`; its transform brought to level 0 through the
levels' ``level_to_full``) -> patches (spread over the fixed image where it has texture and the
moving image reaches) -> rounds of refinement at level 0: each patch of the fixed image and the
moving image warped onto it by the current transform (only the patch's source window is read),
their residual shift by phase correlation (sub-pixel; weak peaks and shifts unlike their
neighbours' rejected), giving correspondences at level 0 to which the global model is refitted
and, when cross-validation asks for it, the local model (:data:`register.local.LOCAL_MODEL`).

Memory is bounded by the coarse levels and a few patches with their windows: level 0 is never
read whole. ``docs/register.md`` ("Images bigger than memory") gives the measured numbers.
"""

from __future__ import annotations

import contextlib
import functools
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from ahfd.errors import InvalidParameterError
from ahfd.parallel import pmap
from infra.pyramid import Pyramid
from infra.timing import Timer

from .config import RegisterConfig
from .geometry import transform_points
from .local import LOCAL_MODEL, LOCAL_MODELS, LocalFit, best_smoothing, consistent, cross_validate, local_wins
from .metrics import tre_mapped
from .models import MODELS, fit_lsq
from .pipeline import register
from .tiled import Window, warp_window
from .transform import Transform
from .types import TRE, Registration

__all__ = [
    "PatchRound",
    "PyramidOptions",
    "PyramidRegistration",
    "choose_patches",
    "register_pyramid",
    "to_level0",
]

#: ``progress(stage, done, total)``: told each stage as it starts (done 0 of total 0) and each
#: patch measured (done of total).
Progress = Callable[[str, int, int], None]


#: Spacing (level-0 pixels) of a local model's inverse grid over a patch: the field is smooth over
#: hundreds of pixels (a whole-image warp samples it every 8 px or more, 127 px at 40,000 px a side).
_PATCH_GRID = 32


#: The percentile of the cells' texture that ``min_texture`` is a share of (a percentile, not the
#: median: the image may be mostly background).
_TEXTURE_PERCENTILE = 90


def _check(ok: bool, name: str, value: object, hint: str) -> None:
    if not ok:
        raise InvalidParameterError(f"{name}={value!r} is invalid: {hint}")


@dataclass(frozen=True)
class PyramidOptions:
    """Options of :func:`register_pyramid` (the registration's own are its ``RegisterConfig``).

    Attributes
    ----------
    budget_pixels : float
        The coarse stage registers the finest level of each image with at most this many pixels.
    patches : int
        Patches of the refinement, spread over the fixed image on a grid of about this many cells
        (one patch per cell, where it has the most texture).
    patch_side : int
        Side of a patch, level-0 pixels.
    rounds : int
        Rounds of refinement (measure the patches, refit); 0 keeps the coarse transform.
    min_response : float
        Phase-correlation peaks weaker than this are rejected (``cv2.phaseCorrelate``'s response).
    max_shift : float
        Residual shifts longer than this share of ``patch_side`` are rejected.
    min_texture : float
        Cells whose best patch has less gradient energy than this share of the cells' 90th
        percentile are skipped (glass around tissue, water, sky).
    """

    budget_pixels: float = 4e6
    patches: int = 64
    patch_side: int = 512
    rounds: int = 2
    min_response: float = 0.05
    max_shift: float = 0.25
    min_texture: float = 0.1

    def __post_init__(self) -> None:
        _check(self.budget_pixels >= 1e4, "budget_pixels", self.budget_pixels, "give at least 1e4 pixels")
        _check(
            isinstance(self.patches, int) and self.patches >= 4, "patches", self.patches, "give at least 4"
        )
        _check(
            isinstance(self.patch_side, int) and self.patch_side >= 32,
            "patch_side",
            self.patch_side,
            "give at least 32 pixels, e.g. 512",
        )
        _check(isinstance(self.rounds, int) and self.rounds >= 0, "rounds", self.rounds, "give 0 or more")
        _check(0 <= self.min_response < 1, "min_response", self.min_response, "give a value in [0, 1)")
        _check(0 < self.max_shift <= 0.5, "max_shift", self.max_shift, "give a share in (0, 0.5]")
        _check(0 <= self.min_texture < 1, "min_texture", self.min_texture, "give a share in [0, 1)")


@dataclass(frozen=True)
class PatchRound:
    """One round of the refinement, for the report.

    Attributes
    ----------
    patches : int
        Patches measured.
    used : int
        Patches whose correspondence the refit used.
    rejected : dict of str to int
        Patches left out by reason: ``weak`` (phase-correlation peak under ``min_response``),
        ``far`` (shift over ``max_shift``), ``inconsistent`` (unlike its neighbours' shifts).
    median_shift_px : float
        Median length of the used patches' residual shifts under the round's starting transform
        (level-0 pixels): how far that transform was from the patches.
    local : str
        What the local model did (used, and why; or why not).
    seconds : float
    """

    patches: int
    used: int
    rejected: dict[str, int]
    median_shift_px: float
    local: str
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "patches": self.patches,
            "used": self.used,
            "rejected": dict(self.rejected),
            "median_shift_px": self.median_shift_px,
            "local": self.local,
            "seconds": self.seconds,
        }


@dataclass(frozen=True, eq=False)
class PyramidRegistration:
    """The result of :func:`register_pyramid`.

    Attributes
    ----------
    transform : Transform
        Moving -> fixed, level 0 of both, with the images' metadata.
    coarse : Registration
        The registration of the coarse levels (in their pixels).
    coarse_transform : Transform
        ``coarse`` brought to level 0, before the refinement.
    levels : (int, int)
        The pyramid levels of the fixed and the moving image the coarse stage registered.
    status : str
        The coarse registration's (``ok``, ``low_confidence``, ``failed``).
    reasons : tuple of str
        The coarse registration's, and why a round kept the transform it started from.
    rounds : tuple of PatchRound
    fixed_xy, moving_xy : (K, 2) float64
        The last round's correspondences, level-0 pixels.
    timings_s : dict of str to float
        Seconds per stage (``coarse``, ``patches``, ``refine``) and ``total``.
    tre, coarse_tre : TRE or None
        With points: the target registration error of ``transform`` and of ``coarse_transform``.
    """

    transform: Transform
    coarse: Registration
    coarse_transform: Transform
    levels: tuple[int, int]
    status: str
    reasons: tuple[str, ...]
    rounds: tuple[PatchRound, ...]
    fixed_xy: np.ndarray = field(repr=False)
    moving_xy: np.ndarray = field(repr=False)
    timings_s: dict[str, float] = field(default_factory=dict)
    tre: TRE | None = None
    coarse_tre: TRE | None = None

    def to_dict(self) -> dict[str, Any]:
        """The ``coarse_to_fine`` entry of a report (the coarse registration's report is ``coarse``)."""
        return {
            "status": self.status,
            "reasons": list(self.reasons),
            "levels": {"fixed": self.levels[0], "moving": self.levels[1]},
            "rounds": [r.to_dict() for r in self.rounds],
            "correspondences": len(self.fixed_xy),
            "tre": None if self.tre is None else self.tre.to_dict(),
            "coarse_tre": None if self.coarse_tre is None else self.coarse_tre.to_dict(),
            "coarse": self.coarse.report_dict(),
            "timings_s": dict(self.timings_s),
        }


def register_pyramid(
    fixed: Pyramid,
    moving: Pyramid,
    config: RegisterConfig | None = None,
    options: PyramidOptions | None = None,
    *,
    points: tuple[np.ndarray, np.ndarray] | None = None,
    progress: Progress | None = None,
) -> PyramidRegistration:
    """Align ``moving`` onto ``fixed``, two pyramids, without holding level 0 in memory.

    Parameters
    ----------
    fixed, moving : Pyramid
        ``infra.pyramid`` images (``open_pyramid``, ``array_pyramid``).
    config : RegisterConfig, optional
        Options of the coarse registration, and of the refits (``model``, ``local``,
        ``local_options``, ``seed``).
    options : PyramidOptions, optional
    points : ((N, 2), (N, 2)), optional
        Corresponding (fixed, moving) points, level-0 pixels: the result then carries their TRE.
    progress : callable(stage, done, total), optional

    Returns
    -------
    PyramidRegistration
        A ``failed`` coarse registration is returned as it is (identity, no refinement); so is one
        on level 0 of both images (images within the budget): that is :func:`register.register`'s.
    """
    config = config or RegisterConfig()
    options = options or PyramidOptions()
    tell = progress or (lambda stage, done, total: None)
    timer = Timer(lambda stage: tell(stage, 0, 0))
    with timer("coarse"):
        coarse, levels, fixed_coarse = register_coarse(fixed, moving, config, options.budget_pixels)
        start = to_level0(coarse.transform, fixed, moving, levels)
    transform, rounds, reasons = start, [], list(coarse.reasons)
    src = dst = np.zeros((0, 2))
    # both at level 0: the coarse stage was the in-memory registration, with its own refinement;
    # patches would only measure the same pixels again (and measured worse on the test pair)
    if coarse.status != "failed" and options.rounds and levels != (0, 0):
        with timer("patches"):
            windows = choose_patches(fixed_coarse, coarse.transform, fixed, levels[0], options)
        lock = threading.Lock()  # a pyramid reader need not be thread-safe
        # how far apart neighbouring patches' shifts may be, level-0 px: the coarse stage's
        # tolerance in its matching pixels at first (the field it left is of that size), then 1 px
        pixel = float(np.sqrt(abs(np.linalg.det(fixed.level_to_full(levels[0])[:2, :2])))) / coarse.scale
        for k in range(options.rounds):
            with timer("refine"):
                transform, src, dst, done = refine_round(
                    fixed, moving, transform, windows, config, options, (lock, pixel if k == 0 else 1.0), tell
                )
            rounds.append(done)
            if done.used == 0:
                reasons.append(f"a round kept the transform it started from: {done.local}")
                break
    tre = coarse_tre = None
    if points is not None:
        size = transform.fixed_size
        tre = tre_mapped(transform.map_points(points[1]), points[0], size)
        coarse_tre = tre_mapped(start.map_points(points[1]), points[0], size)
    return PyramidRegistration(
        transform,
        coarse,
        start,
        levels,
        coarse.status,
        tuple(reasons),
        tuple(rounds),
        dst,
        src,
        timer.total(),
        tre,
        coarse_tre,
    )


# ---------------------------------------------------------------------- coarse


def register_coarse(
    fixed: Pyramid, moving: Pyramid, config: RegisterConfig, budget_pixels: float
) -> tuple[Registration, tuple[int, int], np.ndarray]:
    """:func:`register.register` on the finest level of each image within ``budget_pixels``.

    Returns
    -------
    registration : Registration
        In the levels' pixels.
    levels : (int, int)
        Fixed and moving level.
    fixed_coarse : ndarray
        The fixed level read (for the choice of patches).
    """
    levels = (fixed.level_for(budget_pixels), moving.level_for(budget_pixels))
    fixed_coarse = fixed.read(levels[0])
    registration = register(fixed_coarse, moving.read(levels[1]), config)
    return registration, levels, fixed_coarse


def to_level0(transform: Transform, fixed: Pyramid, moving: Pyramid, levels: tuple[int, int]) -> Transform:
    """A transform between two pyramid levels as the transform between the images' level 0.

    Exact, with the levels' own ``level_to_full`` (not ``cv2.resize``'s rounding of sizes):
    ``matrix_0 = F @ matrix @ M^-1`` for ``F``, ``M`` the fixed and moving ``level_to_full``;
    a local model follows (:meth:`register.warp.LocalWarp.rescaled`).
    """
    to_fixed, to_moving = fixed.level_to_full(levels[0]), moving.level_to_full(levels[1])
    (fh, fw), (mh, mw) = fixed.levels[0], moving.levels[0]
    sizes = ((int(fh), int(fw)), (int(mh), int(mw)))
    if transform.local is None:
        matrix = to_fixed @ transform.matrix @ np.linalg.inv(to_moving)
        local = None
    else:
        local = transform.local.rescaled(to_moving, to_fixed)
        matrix = local.matrix
    return Transform(
        matrix / matrix[2, 2] if local is None else matrix,
        transform.model,
        sizes[0],
        sizes[1],
        local,
        inliers=transform.inliers,
        status=transform.status,
        fixed_meta=fixed.meta,
        moving_meta=moving.meta,
    )


# ---------------------------------------------------------------------- patches


def _gray(image: np.ndarray) -> np.ndarray:
    """Grey levels as float32 (luminance of BGR/BGRA; other channel counts: their mean)."""
    if image.ndim == 2:
        return image.astype(np.float32)
    if image.shape[2] == 3:
        return cv2.cvtColor(image.astype(np.float32), cv2.COLOR_BGR2GRAY)
    if image.shape[2] == 4:
        return cv2.cvtColor(image.astype(np.float32), cv2.COLOR_BGRA2GRAY)
    return image.astype(np.float32).mean(2)


def choose_patches(
    fixed_coarse: np.ndarray,
    coarse: Transform,
    fixed: Pyramid,
    level: int,
    options: PyramidOptions,
) -> list[Window]:
    """Level-0 windows of the fixed image to refine on: one per cell of a grid of about
    ``options.patches`` cells, where the cell has the most texture and the moving image reaches.

    Texture is the mean squared gradient over a patch, on the coarse level; where the moving
    image reaches is the coarse transform's footprint of the moving level, eroded by a patch.

    Parameters
    ----------
    fixed_coarse : ndarray
        The fixed image at ``level``.
    coarse : Transform
        Moving level -> fixed level (the coarse registration's).

    Returns
    -------
    list of (y0, y1, x0, x1)
        Level-0 windows of side ``options.patch_side`` (or the image's, when smaller).
    """
    h0, w0 = fixed.levels[0]
    hc, wc = fixed_coarse.shape[:2]
    side = min(options.patch_side, h0, w0)
    to_full = fixed.level_to_full(level)
    k = max(1, round(side / to_full[0, 0]))  # a patch, in coarse pixels
    gray = _gray(fixed_coarse)
    energy = cv2.boxFilter(
        cv2.Sobel(gray, cv2.CV_32F, 1, 0) ** 2 + cv2.Sobel(gray, cv2.CV_32F, 0, 1) ** 2, -1, (k, k)
    )
    reach = coarse.warp(np.full(coarse.moving_size, 255, np.uint8))
    kernel = np.ones((k + 2, k + 2), np.uint8)
    reach = cv2.erode(reach, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
    energy = np.where(reach, energy, -1.0)
    rows = max(1, round(math.sqrt(options.patches * hc / wc)))
    cols = max(1, math.ceil(options.patches / rows))
    best: list[tuple[float, int, int]] = []
    for r in range(rows):
        for c in range(cols):
            ys, xs = (r * hc // rows, (r + 1) * hc // rows), (c * wc // cols, (c + 1) * wc // cols)
            cell = energy[ys[0] : ys[1], xs[0] : xs[1]]
            if cell.size == 0:
                continue
            i = int(np.argmax(cell))
            y, x = divmod(i, cell.shape[1])
            if cell[y, x] > 0:
                best.append((float(cell[y, x]), ys[0] + y, xs[0] + x))
    if not best:
        return []
    floor = options.min_texture * float(np.percentile([b[0] for b in best], _TEXTURE_PERCENTILE))
    centres = np.array([[x, y] for e, y, x in best if e >= floor], np.float64)
    full = transform_points(to_full, centres)
    windows = []
    for cx, cy in np.round(full - (side - 1) / 2.0).astype(int):
        x0, y0 = min(max(0, cx), w0 - side), min(max(0, cy), h0 - side)
        windows.append((int(y0), int(y0) + side, int(x0), int(x0) + side))
    return windows


# ---------------------------------------------------------------------- refinement


@dataclass(frozen=True)
class _Shift:
    centre: tuple[float, float]
    shift: tuple[float, float]
    response: float


def measure_patch(
    window: Window, fixed: Pyramid, moving: Pyramid, transform: Transform, lock: Any = None
) -> _Shift:
    """The residual shift of one patch: the fixed patch against the moving image warped onto it.

    ``fixed(p) = warped(p + shift)`` (phase correlation of the grey levels, a Hann window,
    ``cv2.phaseCorrelate``'s sub-pixel peak): the fixed point ``p`` corresponds to the moving
    point ``transform^-1(p + shift)``.
    """
    y0, y1, x0, x1 = window
    with lock or contextlib.nullcontext():
        a = _gray(fixed.read(0, window))
    b = _gray(warp_window(moving, transform, window, lock=lock, step=_PATCH_GRID))
    if a.shape != b.shape or min(a.shape) < 8:
        return _Shift(((x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2), (0.0, 0.0), 0.0)
    hann = cv2.createHanningWindow((a.shape[1], a.shape[0]), cv2.CV_32F)
    (dx, dy), response = cv2.phaseCorrelate(a, b, hann)
    return _Shift(((x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2), (float(dx), float(dy)), float(response))


def refine_round(
    fixed: Pyramid,
    moving: Pyramid,
    transform: Transform,
    windows: list[Window],
    config: RegisterConfig,
    options: PyramidOptions,
    context: tuple[Any, float],
    tell: Progress,
) -> tuple[Transform, np.ndarray, np.ndarray, PatchRound]:
    """Measure every patch under ``transform`` and refit: the new transform, its correspondences
    (moving, fixed; level 0) and the round's figures. Keeps ``transform`` when too few patches
    survive.

    ``context`` is (the lock held while reading, the size in level-0 pixels of a pixel of
    ``local_options.tolerance``: a shift is inconsistent when it is further than that tolerance
    from the median of its neighbours').
    """
    lock, pixel = context
    timer = Timer()
    measure = functools.partial(measure_patch, fixed=fixed, moving=moving, transform=transform, lock=lock)
    done = [0]

    def one(window: Window) -> _Shift:
        shift = measure(window)
        done[0] += 1  # a progress count; races only delay it
        tell("refine", done[0], len(windows))
        return shift

    shifts = pmap(one, windows)
    centre = np.array([s.centre for s in shifts], np.float64).reshape(-1, 2)
    vector = np.array([s.shift for s in shifts], np.float64).reshape(-1, 2)
    response = np.array([s.response for s in shifts])
    weak = response < options.min_response
    far = ~weak & (np.linalg.norm(vector, axis=1) > options.max_shift * options.patch_side)
    keep = ~weak & ~far
    opts = config.local_options
    inconsistent = np.zeros(len(keep), bool)
    if keep.sum() > opts.neighbours:
        idx = np.flatnonzero(keep)
        agree = consistent(centre[idx], vector[idx], opts.neighbours, opts.tolerance * pixel)
        inconsistent[idx[~agree]] = True
        keep &= ~inconsistent
    rejected = {"weak": int(weak.sum()), "far": int(far.sum()), "inconsistent": int(inconsistent.sum())}
    dst = centre[keep]
    src = transform.inverse_points(dst + vector[keep])
    ok = np.isfinite(src).all(1)
    src, dst = src[ok], dst[ok]
    median = float(np.median(np.linalg.norm(vector[keep], axis=1))) if keep.any() else float("nan")
    refit, why = refit_transform(transform, src, dst, config)
    used = len(src) if refit is not None else 0
    figures = PatchRound(len(windows), used, rejected, median, why, timer.total()["total"])
    return (refit if refit is not None else transform), src, dst, figures


def refit_transform(
    transform: Transform, src: np.ndarray, dst: np.ndarray, config: RegisterConfig
) -> tuple[Transform | None, str]:
    """The global model of ``transform`` refitted (least squares) to level-0 correspondences,
    and the local model on top when ``config.local`` and cross-validation ask for it.

    Returns
    -------
    transform : Transform or None
        None when the correspondences are too few for the model.
    local : str
        What the local model did, and why.
    """
    model = transform.model if transform.model in MODELS else "affine"
    need = max(MODELS[model].min_points + 1, config.min_inliers)
    if len(src) < need:
        return None, f"{len(src)} patches agree, fewer than the {need} the {model} model needs"
    matrix = fit_lsq(src, dst, model)
    if matrix is None:
        return None, f"the {model} fit of {len(src)} patches is degenerate"
    matrix = matrix / matrix[2, 2]
    local, why = _local(matrix, src, dst, transform.fixed_size, config)
    return (
        Transform(
            matrix,
            model,
            transform.fixed_size,
            transform.moving_size,
            None if local is None else local.warp,
            inliers=len(src),
            status=transform.status,
            fixed_meta=transform.fixed_meta,
            moving_meta=transform.moving_meta,
        ),
        why,
    )


def _local(
    matrix: np.ndarray, src: np.ndarray, dst: np.ndarray, fixed_size: tuple[int, int], config: RegisterConfig
) -> tuple[LocalFit | None, str]:
    """The local model on the patches' correspondences, as :func:`register.refine.refine_local`
    gates it (``local="on"``, or ``"auto"`` with ``model="auto"`` when cross-validation shows
    a field the global model leaves)."""
    opts = config.local_options
    wanted = config.local == "on" or (config.local == "auto" and config.model == "auto")
    if not wanted:
        return None, f"local={config.local}, model={config.model}: global model only"
    if len(src) < 5 * opts.folds:
        return None, f"{len(src)} patches, fewer than {5 * opts.folds} to cross-validate a spline"
    scale = math.hypot(*fixed_size) / 100.0
    cell = 100.0 / opts.cells
    q = transform_points(matrix, src)
    global_px, local_px = cross_validate(q, dst - q, opts.smoothings, opts.folds, scale, cell, config.seed)
    smoothing = best_smoothing(local_px)
    if config.local == "auto" and not local_wins(global_px, local_px, opts.gate_relative, opts.gate_absolute):
        return (
            None,
            f"the global model explains the patches (held-out {global_px:.2f} px, "
            f"spline {local_px[smoothing]:.2f} px)",
        )
    warp = LOCAL_MODELS[LOCAL_MODEL].fit(matrix, q, dst - q, smoothing, scale, cell)
    why = f"held-out residual of the patches {global_px:.2f} -> {local_px[smoothing]:.2f} px with a spline"
    return LocalFit(warp, why, global_px, local_px[smoothing], len(src)), why
