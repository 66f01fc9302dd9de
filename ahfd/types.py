"""Typed, frozen results of the AHFD pipeline."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["BLOB", "CORNER", "Adaptive", "Features", "Matches"]

#: ``Features.branch`` value of a keypoint from the corner branch.
CORNER = 0
#: ``Features.branch`` value of a keypoint from the Fast-Hessian blob branch.
BLOB = 1

#: OpenCV's ``KeyPoint.size`` for a SURF keypoint is its filter side L, and
#: its scale is s = 1.2 L / 9, so size = SIZE_PER_SCALE * s.
SIZE_PER_SCALE = 9.0 / 1.2


@dataclass(frozen=True)
class Adaptive:
    """The automatic choices of paper 3.7, as made for one image.

    Attributes
    ----------
    noise_sigma : float
        Immerkaer noise estimate of the grey image in [0, 1].
    smoothing_sigma : float
        Gaussian sigma applied (0 means no smoothing).
    contrast : str
        Contrast enhancement applied.
    entropy_threshold : float
        T_H in bits.
    blocks_selected, blocks_total : int
        Blocks with entropy >= T_H (and inside the mask), and all blocks.
    """

    noise_sigma: float
    smoothing_sigma: float
    contrast: str
    entropy_threshold: float
    blocks_selected: int
    blocks_total: int


@dataclass(frozen=True, eq=False)
class Features:
    """Keypoints and descriptors of one image.

    Attributes
    ----------
    xy : (N, 2) float32
        Keypoint centres, (x, y) pixels, OpenCV convention.
    scale : (N,) float32
        SURF scale s in pixels (the descriptor window is 20 s wide).
    angle : (N,) float32
        Orientation in degrees in [0, 360), OpenCV convention; 0 when upright.
    response : (N,) float32
        Branch-normalised strength in (0, 1]: the keypoint's rank among its
        branch, so corner and blob strengths compare.
    branch : (N,) uint8
        :data:`CORNER` or :data:`BLOB`.
    descriptors : (N, D) float32 or uint8
        Unit-length SURF vectors (D = 64) or packed binary bits.
    norm : int
        ``cv2.NORM_L2`` or ``cv2.NORM_HAMMING``, the norm to match with.
    image_size : (int, int)
        (height, width) of the image the features come from.
    adaptive : Adaptive or None
        Automatic choices made; None for features built from given keypoints.
    """

    xy: np.ndarray
    scale: np.ndarray
    angle: np.ndarray
    response: np.ndarray
    branch: np.ndarray
    descriptors: np.ndarray
    norm: int
    image_size: tuple[int, int]
    adaptive: Adaptive | None = None

    def __len__(self) -> int:
        return int(self.xy.shape[0])

    def keypoints(self) -> list[cv2.KeyPoint]:
        """The keypoints as ``cv2.KeyPoint`` (size = 7.5 s as in OpenCV's SURF;
        ``class_id`` = branch)."""
        n = len(self)
        # map() over columns: the constructor is called from C, twice as fast as a comprehension.
        return list(
            map(
                cv2.KeyPoint,
                self.xy[:, 0].tolist(),
                self.xy[:, 1].tolist(),
                (self.scale * SIZE_PER_SCALE).tolist(),
                self.angle.tolist(),
                self.response.tolist(),
                [0] * n,
                self.branch.tolist(),
            )
        )

    def counts(self) -> dict[str, int]:
        """Keypoints per branch: ``{"corner": n, "blob": m}``."""
        blobs = int(np.count_nonzero(self.branch == BLOB))
        return {"corner": len(self) - blobs, "blob": blobs}


@dataclass(frozen=True, eq=False)
class Matches:
    """Putative correspondences between two :class:`Features`.

    Attributes
    ----------
    query : (M,) int32
        Index into the first feature set.
    train : (M,) int32
        Index into the second feature set.
    distance : (M,) float32
        Descriptor distance of the nearest neighbour.
    ratio : (M,) float32
        Nearest over second-nearest distance (lower is more distinctive).
    tau : float
        Ratio threshold that was applied (after adaptation).
    candidates : int
        Query descriptors that had two neighbours to compare.
    """

    query: np.ndarray
    train: np.ndarray
    distance: np.ndarray
    ratio: np.ndarray
    tau: float
    candidates: int

    def __len__(self) -> int:
        return int(self.query.shape[0])

    def points(self, f1: Features, f2: Features) -> tuple[np.ndarray, np.ndarray]:
        """Matched coordinates ``(xy1, xy2)``, each (M, 2) float32."""
        return f1.xy[self.query], f2.xy[self.train]

    def dmatches(self) -> list[cv2.DMatch]:
        """The matches as ``cv2.DMatch`` for OpenCV drawing and estimation code."""
        return [
            cv2.DMatch(q, t, d)
            for q, t, d in zip(self.query.tolist(), self.train.tolist(), self.distance.tolist(), strict=True)
        ]
