"""Paper 3.5: the descriptor choices, as one table.

Each :class:`Descriptor` entry says how to describe keypoints and what comes
out: the norm to match with, the element type and the row length. The option
``descriptor`` (:class:`ahfd.config.DescribeConfig`) takes the table's names,
:func:`ahfd.pipeline.describe` calls the entry, the ``Feature2D`` wrappers
answer ``defaultNorm`` / ``descriptorSize`` / ``descriptorType`` from it, and
everything downstream of extraction reads :attr:`ahfd.types.Features.norm`.
A new descriptor is one new entry here (with its describe function).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from .describe import (
    MSURF,
    SURF_LENGTH,
    IntensityPyramid,
    binary_descriptors,
    orientations,
    oriented_descriptors,
    surf_descriptors,
)

__all__ = ["DESCRIPTOR_TABLE", "DescribeOptions", "Described", "Descriptor", "Keypoints"]


class DescribeOptions(Protocol):
    """The options a describe function may read (:class:`ahfd.config.DescribeConfig` has them)."""

    @property
    def upright(self) -> bool: ...

    @property
    def binary_bits(self) -> int: ...


@dataclass(frozen=True, eq=False)
class Keypoints:
    """What a describe function gets: the preprocessed image and the keypoints on it.

    Attributes
    ----------
    pyramid : IntensityPyramid
        The preprocessed image in [0, 1] (level 0, (H, W) float32) and its
        half-octave downsamplings.
    image_u8 : (H, W) uint8
        The same image quantised.
    xy : (N, 2) float32
    scale : (N,) float32
        SURF scale s (the descriptor window is 20 s wide).
    angle : (N,) float32 or None
        Orientation in degrees, or None: the describe function assigns it.
    """

    pyramid: IntensityPyramid
    image_u8: np.ndarray
    xy: np.ndarray
    scale: np.ndarray
    angle: np.ndarray | None

    def orientations(self) -> np.ndarray:
        """``angle``, or SURF's dominant orientations (:func:`ahfd.describe.orientations`)."""
        return self.angle if self.angle is not None else orientations(self.pyramid, self.xy, self.scale)


@dataclass(frozen=True, eq=False)
class Described:
    """What a describe function returns.

    Attributes
    ----------
    angle : (K,) float32
        Orientation of each described keypoint, degrees.
    descriptors : (K, D)
        One row per described keypoint, of the entry's dtype and length.
    kept : (K,) int64 or None
        Indices of the described keypoints among those given, when some could
        not be described; None when all were (K = N, in order).
    """

    angle: np.ndarray
    descriptors: np.ndarray
    kept: np.ndarray | None = None


@dataclass(frozen=True)
class Descriptor:
    """One descriptor choice.

    Attributes
    ----------
    norm : int
        The norm to match with: ``cv2.NORM_L2`` or ``cv2.NORM_HAMMING``.
    dtype : numpy scalar type
        Element type of the descriptors (``np.float32`` or ``np.uint8``).
    length : callable
        ``length(options) -> int``: elements per descriptor (bytes for uint8).
    describe : callable
        ``describe(keypoints, options) -> Described``.
    summary : str
        One line for help texts and the docs.
    """

    norm: int
    dtype: type[np.generic]
    length: Callable[[DescribeOptions], int]
    describe: Callable[[Keypoints, DescribeOptions], Described]
    summary: str

    @property
    def cv_type(self) -> int:
        """OpenCV's depth of an element (``Feature2D.descriptorType``)."""
        return {np.dtype(np.uint8): cv2.CV_8U, np.dtype(np.float32): cv2.CV_32F}[np.dtype(self.dtype)]


def _surf(keypoints: Keypoints, options: DescribeOptions) -> Described:
    pyr, xy, scale = keypoints.pyramid, keypoints.xy, keypoints.scale
    if keypoints.angle is None:  # orientation and descriptor in one pass per keypoint
        angle, desc = oriented_descriptors(pyr, xy, scale, MSURF)
        return Described(angle, desc)
    return Described(keypoints.angle, surf_descriptors(pyr, xy, scale, keypoints.angle, MSURF))


def _teblid(keypoints: Keypoints, options: DescribeOptions) -> Described:
    angle = keypoints.orientations()
    kept, desc = binary_descriptors(
        keypoints.image_u8, keypoints.xy, keypoints.scale, angle, options.binary_bits
    )
    return Described(angle[kept], desc, kept)


#: The descriptor choices by name (the values of the ``descriptor`` option).
DESCRIPTOR_TABLE: dict[str, Descriptor] = {
    "surf": Descriptor(
        norm=cv2.NORM_L2,
        dtype=np.float32,
        length=lambda options: SURF_LENGTH,
        describe=_surf,
        summary="modified SURF (M-SURF), 64 floats of unit length",
    ),
    "binary": Descriptor(
        norm=cv2.NORM_HAMMING,
        dtype=np.uint8,
        length=lambda options: options.binary_bits // 8,
        describe=_teblid,
        summary="TEBLID (Suarez et al. 2021), binary_bits bits on the same keypoints",
    ),
}
