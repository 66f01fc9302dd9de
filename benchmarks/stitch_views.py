"""Would view synthesis (``ahfd.views``, as ``ahfd match`` retries) help the stitcher's pairs?

A rotating camera sees a scene under a homography ``K R K^-1`` whatever its depth, and the strongest
local distortion between two views of it comes from a wide angle of view: what lies at the edge
of one view lies near the centre of the other. This renders pairs of such views (pinhole, 800 x
600 px, focal ``f`` px, turned by ``yaw`` degrees) from an equirectangular mosaic of
``skimage.data`` images, fits the stitcher's pairwise homography (``stitch.pairs.fit_pair``:
AHFD with the stitcher's settings, MAGSAC, confidence ``inliers / (8 + 0.3 matches)``), and then
runs the MODS-style retry of ``ahfd.views.match_views`` with the same fit as the verifier. It
prints, per (f, yaw), the plain fit's matches, inliers and confidence, whether a view pair
verified (confidence >= 1, the stitcher's threshold) and after how many view pairs and seconds,
and the median distance of each fit from the true homography over the overlap (a grid of 20 x 15
points of view 1 that fall in view 2).

    python benchmarks/stitch_views.py [--views 300:60,200:60,160:70,130:80,110:90]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
from skimage import data

import ahfd
from ahfd.types import Features, Matches
from ahfd.views import ViewConfig, match_views
from stitch.config import StitchConfig
from stitch.pairs import Fitting, fit_matches, fit_pair

W, H = 800, 600


def mosaic() -> np.ndarray:
    """A 2048 x 4096 BGR equirectangular image of eight distinct textures."""
    sources = [
        data.astronaut(), data.coffee(), data.chelsea(), data.rocket(),
        np.dstack([data.brick()] * 3), data.immunohistochemistry(), np.dstack([data.grass()] * 3), data.cat(),
    ]  # fmt: skip
    tiles = [
        cv2.resize(np.ascontiguousarray(s[:, :, 2::-1]), (1024, 1024), interpolation=cv2.INTER_AREA)
        for s in sources
    ]
    return np.concatenate([np.concatenate(tiles[:4], 1), np.concatenate(tiles[4:], 1)], 0)


def yaw_matrix(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def render(equi: np.ndarray, yaw: float, f: float) -> np.ndarray:
    """The pinhole view (W x H, focal ``f``) of the camera turned by ``yaw`` degrees."""
    x, y = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = np.stack([(x - W / 2) / f, (y - H / 2) / f, np.ones_like(x)], -1) @ yaw_matrix(yaw).T
    lon = np.arctan2(rays[..., 0], rays[..., 2])
    lat = np.arctan2(rays[..., 1], np.hypot(rays[..., 0], rays[..., 2]))
    mx = ((lon / np.pi + 1) / 2 * equi.shape[1] - 0.5).astype(np.float32)
    my = ((lat / (np.pi / 2) + 1) / 2 * equi.shape[0] - 0.5).astype(np.float32)
    return cv2.remap(equi, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_WRAP)


def error(centred: np.ndarray | None, truth: np.ndarray) -> float:
    """Median distance (px) of the fit (in the matcher's centred frame) from ``truth`` over the overlap."""
    if centred is None:
        return float("nan")
    shift = np.array([[1, 0, -W / 2], [0, 1, -H / 2], [0, 0, 1.0]])
    fit = np.linalg.inv(shift) @ centred @ shift
    grid = np.stack(np.meshgrid(np.linspace(0, W - 1, 20), np.linspace(0, H - 1, 15)), -1).reshape(-1, 1, 2)
    true = cv2.perspectiveTransform(grid, truth).reshape(-1, 2)
    inside = (true[:, 0] >= 0) & (true[:, 0] < W) & (true[:, 1] >= 0) & (true[:, 1] < H)
    got = cv2.perspectiveTransform(grid, fit).reshape(-1, 2)
    return float(np.median(np.linalg.norm(got - true, axis=1)[inside]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", default="300:60,200:60,160:70,130:80,110:90", help="f:yaw pairs")
    args = parser.parse_args()
    equi, config = mosaic(), StitchConfig()
    fitting = Fitting(config.matching, "homography", config.estimator, config.reproj_threshold, 1.0)
    print(f"{'f':>5} {'yaw':>4} | plain: matches inliers conf error | views: verified tried s conf error")
    for item in args.views.split(","):
        f, yaw = (float(v) for v in item.split(":"))
        a, b = render(equi, -yaw / 2, f), render(equi, yaw / 2, f)
        k = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1.0]])
        truth = k @ yaw_matrix(yaw / 2).T @ yaw_matrix(-yaw / 2) @ np.linalg.inv(k)
        fa, fb = ahfd.extract(a, config.features), ahfd.extract(b, config.features)
        plain = fit_pair(0, 1, fa, fb, fitting)

        def verify(x: Features, y: Features, m: Matches) -> tuple[tuple[float, np.ndarray | None], bool]:
            fit = fit_matches(0, 1, x, y, m, fitting)
            return (fit.confidence, fit.hom), fit.confidence >= fitting.confidence_threshold

        start = time.perf_counter()
        search = match_views((a, b), (fa, fb), verify, ViewConfig(), config.features, config.matching)
        seconds = time.perf_counter() - start
        found = search.found
        views = (
            f"yes {search.tried} {seconds:.1f} {found.fit[0]:.2f} {error(found.fit[1], truth):.2f}"
            if found is not None
            else f"no {search.tried} {seconds:.1f}"
        )
        print(
            f"{f:5.0f} {yaw:4.0f} | {plain.matches:5d} {plain.inliers:5d} {plain.confidence:5.2f} "
            f"{error(plain.hom, truth):6.2f} | {views}"
        )


if __name__ == "__main__":
    main()
