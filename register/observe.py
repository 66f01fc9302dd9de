"""What a registration shows to a viewer (entity paths in ``docs/rerun.md``, under ``register/``)."""

from __future__ import annotations

import numpy as np

from ahfd.observe import OUTLINE_RGB, Observer
from ahfd.observe import log_registration as log_images

from .io import warp_moving
from .metrics import transform_points
from .types import Registration

__all__ = ["log_registration"]


def log_registration(observer: Observer, fixed: np.ndarray, moving: np.ndarray, result: Registration) -> None:
    """Fixed, moving, warped moving, a checkerboard, the inliers and the metrics before and after.

    Through :func:`ahfd.observe.log_registration` under ``register/``, plus ``register/fixed/outline``
    (the moving image's border in the fixed frame) and ``register/summary`` (status, reasons, TRE).
    A failed registration shows the moving image unwarped (its identity transform).
    """
    if not observer.enabled:
        return
    obs = observer.scoped("register")
    metrics = {
        name: (getattr(result.before, name), getattr(result.after, name))
        for name in ("ncc", "mi", "fraction")
    }
    if result.tre is not None:
        metrics["median_tre_px"] = (float("nan"), result.tre.median)
    log_images(obs, fixed, moving, warp_moving(moving, result), (result.fixed_xy, result.moving_xy), metrics)
    h, w = result.moving_size
    x, y = w - 0.5, h - 0.5
    border = np.float64([[-0.5, -0.5], [x, -0.5], [x, y], [-0.5, y], [-0.5, -0.5]])
    obs.lines(
        "fixed/outline", [transform_points(result.matrix, border).astype(np.float32)], colors=OUTLINE_RGB
    )
    lines = [
        f"**{result.status}** ({result.modality} modality, from {result.hypothesis}): {result.model}, "
        f"{result.inliers} inliers, {result.matches} ratio-test matches, RMSE {result.inlier_rmse:.2f} px",
        *(f"- {r}" for r in result.reasons),
    ]
    if result.tre is not None:
        lines.append(f"median TRE {result.tre.median:.2f} px (rTRE {result.tre.rtre:.2%})")
    obs.text("summary", "\n\n".join(lines))
