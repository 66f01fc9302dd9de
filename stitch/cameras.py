"""Stage 3, cameras: estimation, bundle adjustment, wave correction, reprojection error.

:data:`MODES` maps a stitching mode to its camera model (pairwise motion, ``cv2.detail``
estimator and bundle adjuster, default projection surface, wave correction), as OpenCV's
``Stitcher`` does for its PANORAMA mode. For the panorama, AHFD features go to OpenCV as
``cv2.detail.ImageFeatures`` and pairwise fits as the ``n * n`` list of
``cv2.detail.MatchesInfo`` (both directions, inliers only), exactly as OpenCV's matchers
fill it; scans' cameras come from one least-squares fit of our own (:func:`affine_cameras`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np

from ahfd.types import Features

from .errors import StitchError
from .types import Camera, ControlPoints, PairFit

__all__ = [
    "MODES",
    "SCAN_SCALE_LIMIT",
    "Mode",
    "affine_cameras",
    "bundle_adjust",
    "confident_pairs",
    "control_points",
    "describe_cameras",
    "estimate_cameras",
    "hugin_angles",
    "image_features",
    "matches_info",
    "reprojection_error",
    "solve_cameras",
    "wave_correct",
]


@dataclass(frozen=True)
class Mode:
    """The camera model of one stitching mode.

    Attributes
    ----------
    model : {"homography", "affine"}
        Pairwise motion fitted: a homography (rotating camera) or a partial affine
        transform (rotation, uniform scale, shift: a flat scene under a moving scanner).
    estimator : str or None
        ``cv2.detail`` estimator class that turns pairwise motions into cameras; None: one
        least-squares fit (:func:`affine_cameras`) both estimates and adjusts them.
    adjuster : str or None
        ``cv2.detail`` bundle adjuster class that refines them (None with the estimator).
    warper : str
        Default projection surface (a key of :data:`stitch.warp.SURFACES`).
    wave_correct : bool
        Whether to straighten the horizon (``cv2.detail.waveCorrect``).
    """

    model: str
    estimator: str | None
    adjuster: str | None
    warper: str
    wave_correct: bool


#: Largest believable ratio of one scan's scale to the others' median (scans share a resolution;
#: a camera moved towards a flat scene changes it a little). Contradicting pairwise fits (a
#: repeated pattern) gave 0.09-0.43.
SCAN_SCALE_LIMIT = 2.0

#: Stitching modes by name.
MODES: dict[str, Mode] = {
    "panorama": Mode("homography", "HomographyBasedEstimator", "BundleAdjusterRay", "spherical", True),
    "scans": Mode("affine", None, None, "affine", False),
}


def image_features(features: Sequence[Features]) -> list[cv2.detail.ImageFeatures]:
    """AHFD features as ``cv2.detail.ImageFeatures`` (index, size, keypoints, descriptors)."""
    out = []
    for k, f in enumerate(features):
        x = cv2.detail.ImageFeatures()
        x.img_idx = k
        x.img_size = (f.image_size[1], f.image_size[0])
        x.keypoints = f.keypoints()
        x.descriptors = cv2.UMat(np.ascontiguousarray(f.descriptors))
        out.append(x)
    return out


def confident_pairs(
    keep: Sequence[int], fits: Sequence[PairFit], confidence_threshold: float
) -> Iterator[tuple[PairFit, int, int]]:
    """The fits that join two kept images with inliers and at least ``confidence_threshold``,
    with the two images' positions in ``keep``: (fit, a, b)."""
    index = {k: n for n, k in enumerate(keep)}
    for f in fits:
        joined = f.i in index and f.j in index and f.hom is not None and f.inliers > 0
        if joined and f.confidence >= confidence_threshold:
            yield f, index[f.i], index[f.j]


def _info(
    src: int, dst: int, hom: np.ndarray, q: np.ndarray, t: np.ndarray, confidence: float
) -> cv2.detail.MatchesInfo:
    info = cv2.detail.MatchesInfo()
    info.src_img_idx, info.dst_img_idx = src, dst
    info.H = hom
    info.matches = [cv2.DMatch(a, b, 0.0) for a, b in zip(q.tolist(), t.tolist(), strict=True)]
    info.inliers_mask = np.ones(len(q), np.uint8)
    info.num_inliers = len(q)
    info.confidence = confidence
    return info


def matches_info(
    keep: Sequence[int], fits: Sequence[PairFit], confidence_threshold: float
) -> list[cv2.detail.MatchesInfo]:
    """The ``n * n`` list of ``cv2.detail.MatchesInfo`` of the kept images, both directions.

    Entries of unmatched or unconfident pairs stay empty (no matches, confidence 0), as
    OpenCV's matchers leave them.
    """
    n = len(keep)
    infos = [cv2.detail.MatchesInfo() for _ in range(n * n)]
    for f, a, b in confident_pairs(keep, fits, confidence_threshold):
        hom = cast(np.ndarray, f.hom)  # a confident pair has its fit
        infos[a * n + b] = _info(a, b, hom, f.query, f.train, f.confidence)
        infos[b * n + a] = _info(b, a, np.linalg.inv(hom), f.train, f.query, f.confidence)
    return infos


def affine_cameras(
    keep: Sequence[int], fits: Sequence[PairFit], features: Sequence[Features], confidence_threshold: float
) -> list[cv2.detail.CameraParams]:
    """Affine cameras of scans by one linear least-squares fit to every confident pair's inliers.

    Each kept image k gets a similarity ``S_k`` (rotation, uniform scale, shift) to the panorama,
    the image of most confident pairs fixed at the identity; every inlier match (x_i, x_j)
    asks ``S_i x_i = S_j x_j``, which is linear in the similarities' four numbers. The camera is
    ``R_k = S_k^-1`` (the panorama into the image: ``x_j ~ R_j R_i^-1 x_i``, as
    :func:`reprojection_error` and the affine warper read it).

    OpenCV's ``AffineBasedEstimator`` chains the pairwise motions as ``R_to = R_from H`` where
    this convention needs ``H R_from``, and ``BundleAdjusterAffinePartial`` refines towards the
    same reading: the two orders agree for shifts, not for rotations. Measured on six crops of
    one image rotated by up to 3 degrees (a 3 x 2 grid): 10-37 px misplaced, reprojection error
    8.8 px, with OpenCV's pair; 0.1 px and 0.34 px so (``docs/stitch.md``).

    Parameters
    ----------
    keep : sequence of int
        Indices (into ``features``) of the images to place, in the cameras' order.
    fits : sequence of PairFit
        Pairwise fits; those with ``confidence >= confidence_threshold`` between kept images count.
    features : sequence of Features
        Every image's keypoints, work pixels.

    Returns
    -------
    list of cv2.detail.CameraParams
        One per kept image: ``R`` (3, 3) float32, focal 1, principal point (0, 0).
    """
    n = len(keep)
    centres = [np.array(features[k].image_size[::-1], np.float64) / 2.0 for k in keep]
    normal = np.zeros((4 * n, 4 * n))
    degree = np.zeros(n)
    for f, a, b in confident_pairs(keep, fits, confidence_threshold):
        rows = np.hstack(
            [
                _similarity_rows(features[f.i].xy[f.query] - centres[a]),
                -_similarity_rows(features[f.j].xy[f.train] - centres[b]),
            ]
        )
        cols = np.r_[4 * a : 4 * a + 4, 4 * b : 4 * b + 4]
        normal[np.ix_(cols, cols)] += rows.T @ rows
        degree[[a, b]] += f.confidence
    # The gauge: the best connected image stays as it is (the identity in its centred frame).
    root = int(np.argmax(degree))
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    free = np.ones(4 * n, bool)
    free[4 * root : 4 * root + 4] = False
    params = np.zeros(4 * n)
    params[~free] = identity
    system = normal[np.ix_(free, free)]
    if np.linalg.matrix_rank(system) < len(system):  # largest_component keeps a joined set
        raise StitchError("camera estimation failed: the scans are not all joined by confident pairs")
    rhs = -normal[np.ix_(free, ~free)] @ identity
    params[free] = np.linalg.solve(system, rhs)
    cameras = []
    for k in range(n):
        a_, b_, tx, ty = params[4 * k : 4 * k + 4]
        to_panorama = np.array([[a_, -b_, tx], [b_, a_, ty], [0.0, 0.0, 1.0]])
        centring = np.array([[1.0, 0.0, -centres[k][0]], [0.0, 1.0, -centres[k][1]], [0.0, 0.0, 1.0]])
        camera = cv2.detail.CameraParams()
        camera.R = np.linalg.inv(to_panorama @ centring).astype(np.float32)
        camera.focal, camera.aspect, camera.ppx, camera.ppy = 1.0, 1.0, 0.0, 0.0
        cameras.append(camera)
    return cameras


def _similarity_rows(xy: np.ndarray) -> np.ndarray:
    """The rows of ``S x`` for points ``xy`` (K, 2) in the four numbers (a, b, tx, ty) of a
    similarity ``S = [[a, -b, tx], [b, a, ty]]``: (2K, 4), x rows then y rows interleaved."""
    x, y = xy[:, 0].astype(np.float64), xy[:, 1].astype(np.float64)
    one, zero = np.ones(len(xy)), np.zeros(len(xy))
    rows = np.empty((2 * len(xy), 4))
    rows[0::2] = np.stack([x, -y, one, zero], axis=1)
    rows[1::2] = np.stack([y, x, zero, one], axis=1)
    return rows


def estimate_cameras(
    feats: list[cv2.detail.ImageFeatures],
    infos: list[cv2.detail.MatchesInfo],
    names: Sequence[str],
    estimator_name: str,
) -> list[cv2.detail.CameraParams]:
    """Initial cameras from the pairwise motions (``estimator_name``: a ``cv2.detail`` estimator)."""
    estimator = getattr(cv2.detail, estimator_name)()
    ok, cameras = estimator.apply(feats, infos, None)
    if not ok:
        raise StitchError(
            f"camera estimation failed for {', '.join(names)}; try the other --mode or another --warper"
        )
    for cam in cameras:
        cam.R = cam.R.astype(np.float32)
    return list(cameras)


def bundle_adjust(
    feats: list[cv2.detail.ImageFeatures],
    infos: list[cv2.detail.MatchesInfo],
    cameras: list[cv2.detail.CameraParams],
    names: Sequence[str],
    adjuster_name: str,
    confidence_threshold: float,
) -> list[cv2.detail.CameraParams]:
    """Refine all cameras jointly (``adjuster_name``: a ``cv2.detail`` bundle adjuster): focal,
    skew, principal point, aspect."""
    adjuster = getattr(cv2.detail, adjuster_name)()
    adjuster.setConfThresh(confidence_threshold)
    refine = np.zeros((3, 3), np.uint8)
    refine[0, 0] = refine[0, 1] = refine[0, 2] = refine[1, 1] = refine[1, 2] = 1
    adjuster.setRefinementMask(refine)
    ok, adjusted = adjuster.apply(feats, infos, cameras)
    if not ok:
        raise StitchError(
            f"bundle adjustment diverged for {', '.join(names)}; "
            "try the other --mode or a lower --work-megapix"
        )
    for cam in adjusted:
        cam.R = cam.R.astype(np.float32)
    return list(adjusted)


def solve_cameras(
    mode: Mode,
    keep: Sequence[int],
    fits: Sequence[PairFit],
    features: Sequence[Features],
    names: Sequence[str],
    confidence_threshold: float,
) -> list[cv2.detail.CameraParams]:
    """The cameras of the images ``keep`` (positions in ``features``; ``names`` are theirs, for
    the errors): the mode's ``cv2.detail`` estimator and bundle adjuster on
    :func:`image_features` and :func:`matches_info` for a rotating camera, one least-squares fit
    for scans (:func:`affine_cameras`)."""
    if mode.estimator is None or mode.adjuster is None:
        cameras = affine_cameras(keep, fits, features, confidence_threshold)
        _check_scales(cameras, names)
        return cameras
    feats = image_features([features[k] for k in keep])
    infos = matches_info(keep, fits, confidence_threshold)
    cameras = estimate_cameras(feats, infos, names, mode.estimator)
    return bundle_adjust(feats, infos, cameras, names, mode.adjuster, confidence_threshold)


def _check_scales(cameras: Sequence[cv2.detail.CameraParams], names: Sequence[str]) -> None:
    """Refuse scans' cameras that scale an image beyond :data:`SCAN_SCALE_LIMIT` of the others'
    median: pairwise fits that contradict each other (a repeated pattern matched at the wrong
    repeat) make the least-squares fit shrink the images it cannot reconcile."""
    scales = np.array([1.0 / math.sqrt(abs(np.linalg.det(c.R[:2, :2].astype(np.float64)))) for c in cameras])
    ratio = scales / np.median(scales)
    k = int(np.argmax(np.maximum(ratio, 1.0 / ratio)))
    if max(ratio[k], 1.0 / ratio[k]) > SCAN_SCALE_LIMIT:
        raise StitchError(
            f"the scans' cameras scale {names[k]} by {ratio[k]:.2f} against the others: the pairs' matches "
            "contradict each other (a repeated pattern matched at the wrong repeat?); stitch fewer images "
            "at a time, or try --mode panorama"
        )


def wave_correct(
    cameras: list[cv2.detail.CameraParams], mode: Mode, surface: str
) -> list[cv2.detail.CameraParams]:
    """Straighten the horizon of a rotating-camera panorama (no-op otherwise, and on the
    ``affine`` surface)."""
    if not mode.wave_correct or surface == "affine" or len(cameras) < 2:
        return cameras
    rmats = cv2.detail.waveCorrect([np.copy(c.R) for c in cameras], cv2.detail.WAVE_CORRECT_HORIZ)
    for cam, r in zip(cameras, rmats, strict=True):
        cam.R = np.asarray(r, np.float32)
    return cameras


def reprojection_error(
    cameras: Sequence[cv2.detail.CameraParams],
    features: Sequence[Features],
    keep: Sequence[int],
    fits: Sequence[PairFit],
    mode: Mode,
    confidence_threshold: float,
) -> float:
    """RMS distance, in work pixels, between inlier keypoints of image j and their partners
    of image i mapped through the cameras: ``x_j ~ K_j R_j^-1 R_i K_i^-1 x_i`` for a rotating
    camera, ``x_j ~ R_j R_i^-1 x_i`` for affine cameras; NaN without a confident pair."""
    sq: list[np.ndarray] = []
    for f, a, b in confident_pairs(keep, fits, confidence_threshold):
        ci, cj = cameras[a], cameras[b]
        ri, rj = ci.R.astype(np.float64), cj.R.astype(np.float64)
        if mode.model == "affine":  # the affine estimator's R maps the panorama into the image
            hij = rj @ np.linalg.inv(ri)
        else:  # a rotating camera's ray is R K^-1 x
            hij = cj.K() @ np.linalg.inv(rj) @ ri @ np.linalg.inv(ci.K())
        p = features[f.i].xy[f.query].astype(np.float64)
        q = features[f.j].xy[f.train].astype(np.float64)
        mapped = cv2.perspectiveTransform(p[None], hij)[0]
        sq.append(np.sum((mapped - q) ** 2, axis=1))
    if not sq:
        return float("nan")
    return float(np.sqrt(np.concatenate(sq).mean()))


def hugin_angles(rot: np.ndarray) -> tuple[float, float, float]:
    """Hugin's yaw, pitch and roll in degrees of a camera-to-panorama rotation ``rot`` (3, 3).

    OpenCV's frame (x right, y down, z forward): ``rot = Ry(yaw) @ Rx(pitch) @ Rz(roll)``, with
    ``Ry(a) = [[cos a, 0, sin a], [0, 1, 0], [-sin a, 0, cos a]]`` (the view turns right),
    ``Rx(a) = [[1, 0, 0], [0, cos a, -sin a], [0, sin a, cos a]]`` (up) and
    ``Rz(a) = [[cos a, -sin a, 0], [sin a, cos a, 0], [0, 0, 1]]`` (the picture turns
    clockwise), as Hugin's ``pano_trafo`` maps them. ``rot`` is made orthonormal first.
    """
    u, _, vt = np.linalg.svd(np.asarray(rot, np.float64))
    r = u @ vt
    pitch = math.asin(min(1.0, max(-1.0, -r[1, 2])))
    yaw = math.atan2(r[0, 2], r[2, 2])
    roll = math.atan2(r[1, 0], r[1, 1])
    return math.degrees(yaw), math.degrees(pitch), math.degrees(roll)


def _to_input(x: float, scale: float) -> float:
    """An x or y coordinate of an image resized by ``scale`` (``cv2.resize``'s pixel centres) in
    the input image."""
    return (x + 0.5) / scale - 0.5


def describe_cameras(
    cameras: Sequence[cv2.detail.CameraParams],
    keep: Sequence[int],
    names: Sequence[str],
    sizes: Sequence[tuple[int, int]],
    scales: tuple[float, float],
    mode: Mode,
) -> tuple[Camera, ...]:
    """The final cameras (work scale) in the input images' pixels, as composed.

    Parameters
    ----------
    cameras : sequence of cv2.detail.CameraParams
        Of the used images, at the work scale.
    keep : sequence of int
        Input positions of the used images.
    names : sequence of str
        Names of all inputs.
    sizes : sequence of (int, int)
        Input (height, width) of the used images.
    scales : (float, float)
        Work and compose scales.
    mode : Mode
    """
    work, compose = scales
    aspect = compose / work  # the composed camera matrix is the work one times this (scaled_k)
    out = []
    for cam, k, size in zip(cameras, keep, sizes, strict=True):
        rot = np.asarray(cam.R, np.float64)
        yaw, pitch, roll = hugin_angles(rot)
        out.append(
            Camera(
                image=names[k],
                index=int(k),
                size=(int(size[0]), int(size[1])),
                focal_px=round(float(cam.focal) / work, 6),
                principal_point=(
                    round(_to_input(cam.ppx * aspect, compose), 6),
                    round(_to_input(cam.ppy * aspect, compose), 6),
                ),
                aspect=round(float(cam.aspect), 8),
                rotation=tuple((round(a, 8), round(b, 8), round(c, 8)) for a, b, c in rot.tolist()),
                yaw_pitch_roll_deg=(
                    None if mode.model == "affine" else (round(yaw, 6), round(pitch, 6), round(roll, 6))
                ),
            )
        )
    return tuple(out)


def control_points(
    features: Sequence[Features],
    keep: Sequence[int],
    fits: Sequence[PairFit],
    work_scale: float,
    confidence_threshold: float,
    limit: int,
) -> tuple[ControlPoints, ...]:
    """Up to ``limit`` inlier matches of every confident pair of used images, spread evenly over
    the inliers, in input pixels (``images`` are positions in ``keep``)."""
    out = []
    for f, a, b in confident_pairs(keep, fits, confidence_threshold):
        pick = np.unique(np.linspace(0, f.inliers - 1, min(limit, f.inliers)).round().astype(np.intp))
        first = (features[f.i].xy[f.query[pick]].astype(np.float64) + 0.5) / work_scale - 0.5
        second = (features[f.j].xy[f.train[pick]].astype(np.float64) + 0.5) / work_scale - 0.5
        out.append(ControlPoints((a, b), first, second))
    return tuple(out)
