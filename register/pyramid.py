"""Registration of images bigger than memory, coarse to fine: :func:`register_pyramid`.

Stages: coarse (the finest pyramid level of each image that fits ``budget_pixels``, read whole
and registered by :func:`register.register`; its transform brought to level 0 through the
levels' ``level_to_full``; here) -> patches (spread over the fixed image where it has texture
and the moving image reaches) -> rounds of refinement at level 0 (both in
:mod:`register.patches`): each patch of the fixed image and the moving image warped onto it by
the current transform (only the patch's source window is read), their residual shift by phase
correlation (sub-pixel; weak peaks and shifts unlike their neighbours' rejected), giving
correspondences at level 0 to which the global model is refitted and, when cross-validation asks
for it, the local model (``RegisterConfig.local_model``).

Memory is bounded by the coarse levels and a few patches with their windows: level 0 is never
read whole. ``docs/register.md`` ("Images bigger than memory") gives the measured numbers.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from infra.pyramid import Pyramid
from infra.timing import Timer

from .config import PyramidOptions, RegisterConfig
from .metrics import tre_mapped
from .patches import PatchRound, Progress, choose_patches, patch_pair, refine_round
from .pipeline import register
from .transform import Transform
from .types import TRE, Registration

__all__ = [
    "PatchRound",
    "PyramidOptions",
    "PyramidRegistration",
    "choose_patches",
    "patch_pair",
    "register_pyramid",
    "to_level0",
]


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
                context = (lock, pixel if k == 0 else 1.0)
                transform, src, dst, done = refine_round(
                    fixed, moving, transform, windows, config, options, context, tell, coarse.hypothesis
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
