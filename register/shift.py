"""The shift a registration finds, in pixels and in the images' own units (metres, micrometres).

What a GIS or microscopy user reads first (AROSICS reports it so): how far the registration
moves the moving image's centre. With a georeference on both images, the shift is the
correction of the moving image's georeference at its centre, in map units; with a
georeference or a pixel size on the fixed image only, it is the pixel shift in the fixed
image's units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from infra.meta import ImageMeta, length_unit

from .transform import Transform

__all__ = ["Shift", "centre_shift"]


@dataclass(frozen=True)
class Shift:
    """Where the registration moves the moving image's centre.

    Attributes
    ----------
    pixels : (float, float)
        Fixed-image position of the moving image's centre minus that centre's moving-image
        position, pixels (x, y).
    physical : (float, float) or None
        The same shift in :attr:`unit`: between the two georeferences when both images have one
        (the correction the moving image's georeference needs), else the pixel shift in the
        fixed image's pixel size. None when the fixed image has neither.
    unit : str or None
        ``"m"``, ``"µm"``, ... or the CRS's own unit (``"degree"``).
    frame : str
        What :attr:`physical` is measured in: ``"EPSG:32633 map"``, ``"fixed pixel size"`` or ``""``.
    """

    pixels: tuple[float, float]
    physical: tuple[float, float] | None = None
    unit: str | None = None
    frame: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The ``shift`` entry of ``report.json``."""
        length = None if self.physical is None else math.hypot(*self.physical)
        return {
            "at": "moving image centre",
            "pixels": list(self.pixels),
            "physical": None if self.physical is None else list(self.physical),
            "physical_length": length,
            "unit": self.unit,
            "frame": self.frame,
        }

    def describe(self) -> str:
        """One line for the command's summary."""
        text = f"shift at the moving image's centre: {self.pixels[0]:+.2f}, {self.pixels[1]:+.2f} px"
        if self.physical is not None:
            unit = f" {self.unit}" if self.unit else ""
            text += f" = {self.physical[0]:+.3f}, {self.physical[1]:+.3f}{unit} ({self.frame})"
        return text


def centre_shift(transform: Transform, fixed: ImageMeta, moving: ImageMeta) -> Shift:
    """The shift of the moving image's centre through ``transform``.

    Parameters
    ----------
    transform : Transform
        Moving -> fixed, on the images ``fixed`` and ``moving`` describe.
    fixed, moving : ImageMeta

    Returns
    -------
    Shift
    """
    h, w = transform.moving_size
    centre = np.array([[(w - 1) / 2.0, (h - 1) / 2.0]])
    there = transform.map_points(centre)
    pixels = (there - centre)[0]
    shift = (round(float(pixels[0]), 4), round(float(pixels[1]), 4))
    if fixed.georef is not None and moving.georef is not None and fixed.georef.name == moving.georef.name:
        d = (fixed.georef.pixel_to_map(there) - moving.georef.pixel_to_map(centre))[0]
        unit = length_unit(fixed.georef.units) or fixed.georef.units
        return Shift(shift, _rounded(d), unit, f"{fixed.georef.name or 'no CRS'} map")
    if fixed.georef is not None:
        d = fixed.georef.matrix[:2, :2] @ pixels
        unit = length_unit(fixed.georef.units) or fixed.georef.units
        return Shift(shift, _rounded(d), unit, f"{fixed.georef.name or 'no CRS'} map, fixed pixel size")
    if fixed.pixel_size is not None:
        d = np.asarray(fixed.pixel_size) * pixels
        return Shift(shift, _rounded(d), fixed.unit, "fixed pixel size")
    return Shift(shift)


def _rounded(d: np.ndarray) -> tuple[float, float]:
    return round(float(d[0]), 6), round(float(d[1]), 6)
