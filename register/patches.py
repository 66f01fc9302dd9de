"""Stages 2 and 3 of :func:`register.pyramid.register_pyramid`: where the patches go, and rounds of
refinement on them at level 0.

:func:`choose_patches` spreads patches over the fixed image where it has texture and the moving
image reaches. :func:`refine_round` measures each patch (:func:`measure_patch`: the fixed patch
against the moving image warped onto it by the current transform, only the patch's source window
read; their residual shift by phase correlation of :func:`patch_pair`'s images, sub-pixel), rejects
weak peaks, long shifts and shifts unlike their neighbours', and refits the global model and, when
cross-validation asks for it, the local model (:func:`refit_transform`).
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ahfd.parallel import pmap, single_threaded_blas
from infra.pyramid import Pyramid
from infra.timing import Timer

from .config import PyramidOptions, RegisterConfig
from .geometry import transform_points
from .local import LOCAL_MODELS, LocalFit, best_smoothing, consistent, cross_validate, local_wins
from .models import MODELS, fit_lsq
from .represent import REPRESENTATIONS, luminance
from .tiled import Window, warp_window
from .transform import Transform

__all__ = [
    "PatchRound",
    "Progress",
    "choose_patches",
    "measure_patch",
    "patch_pair",
    "refine_round",
    "refit_transform",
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


def patch_pair(fixed: np.ndarray, warped: np.ndarray, hypothesis: str) -> tuple[np.ndarray, np.ndarray]:
    """A fixed patch and the warped moving patch as float32 images phase correlation can compare:
    their grey levels when the coarse stage matched grey levels (``gray``), else the coarse
    stage's representation (``register.represent.REPRESENTATIONS``: inverted grey levels, the
    ridge map), which the two modalities share."""
    if hypothesis == "gray":
        return _gray(fixed), _gray(warped)
    a, b = luminance(fixed), luminance(warped)
    everywhere = np.full(a.shape, 255, np.uint8)
    ra, rb = REPRESENTATIONS[hypothesis](a, b, everywhere, everywhere)
    return ra.astype(np.float32), rb.astype(np.float32)


def measure_patch(
    window: Window,
    fixed: Pyramid,
    moving: Pyramid,
    transform: Transform,
    lock: Any = None,
    hypothesis: str = "gray",
) -> _Shift:
    """The residual shift of one patch: the fixed patch against the moving image warped onto it.

    ``fixed(p) = warped(p + shift)`` (phase correlation of :func:`patch_pair`'s images under
    ``hypothesis``, a Hann window, ``cv2.phaseCorrelate``'s sub-pixel peak): the fixed point ``p``
    corresponds to the moving point ``transform^-1(p + shift)``.
    """
    y0, y1, x0, x1 = window
    with lock or contextlib.nullcontext():
        raw = fixed.read(0, window)
    warped = warp_window(moving, transform, window, lock=lock, step=_PATCH_GRID)
    if raw.shape[:2] != warped.shape[:2] or min(raw.shape[:2]) < 8:
        return _Shift(((x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2), (0.0, 0.0), 0.0)
    a, b = patch_pair(raw, warped, hypothesis)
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
    hypothesis: str = "gray",
) -> tuple[Transform, np.ndarray, np.ndarray, PatchRound]:
    """Measure every patch under ``transform`` and refit: the new transform, its correspondences
    (moving, fixed; level 0) and the round's figures. Keeps ``transform`` when too few patches
    survive.

    ``context`` is (the lock held while reading, the size in level-0 pixels of a pixel of
    ``local_options.tolerance``: a shift is inconsistent when it is further than that tolerance
    from the median of its neighbours'). ``hypothesis`` is the coarse stage's representation
    (:func:`patch_pair`).
    """
    lock, pixel = context
    timer = Timer()
    measure = functools.partial(
        measure_patch, fixed=fixed, moving=moving, transform=transform, lock=lock, hypothesis=hypothesis
    )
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
    """The local model on the patches' correspondences, as :func:`register.local_stage.refine_local`
    gates it (``local="on"``, or ``"auto"`` with ``model="auto"`` when cross-validation shows
    a field the global model leaves)."""
    opts = config.local_options
    if not config.wants_local:
        return None, f"local={config.local}, model={config.model}: global model only"
    if len(src) < 5 * opts.folds:
        return None, f"{len(src)} patches, fewer than {5 * opts.folds} to cross-validate a spline"
    scale = math.hypot(*fixed_size) / 100.0
    cell = 100.0 / opts.cells
    q = transform_points(matrix, src)
    global_px, local_px = cross_validate(
        q, dst - q, opts.smoothings, opts.folds, scale, cell, config.local_model, config.seed
    )
    smoothing = best_smoothing(local_px)
    if config.local == "auto" and not local_wins(global_px, local_px, opts.gate_relative, opts.gate_absolute):
        return (
            None,
            f"the global model explains the patches (held-out {global_px:.2f} px, "
            f"spline {local_px[smoothing]:.2f} px)",
        )
    with single_threaded_blas():  # one dense solve: BLAS threads only spin (register.pipeline)
        warp = LOCAL_MODELS[config.local_model].fit(matrix, q, dst - q, smoothing, scale, cell)
    why = f"held-out residual of the patches {global_px:.2f} -> {local_px[smoothing]:.2f} px with a spline"
    return LocalFit(warp, why, global_px, local_px[smoothing], len(src)), why
