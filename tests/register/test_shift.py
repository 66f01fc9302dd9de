"""The shift of the moving image's centre, in pixels and in the images' units (known answers)."""

from __future__ import annotations

import numpy as np
import pytest

from infra.meta import Georef, ImageMeta
from register.shift import centre_shift
from register.transform import Transform

#: Moving -> fixed: 12 px right, 5 px up.
SHIFT = np.array([[1.0, 0.0, 12.0], [0.0, 1.0, -5.0], [0.0, 0.0, 1.0]])
T = Transform(SHIFT, "translation", (101, 201), (101, 201))
UTM = (10.0, 0.0, 500000.0, 0.0, -10.0, 5000000.0)


def test_without_metadata_only_pixels() -> None:
    s = centre_shift(T, ImageMeta(), ImageMeta())
    assert s.pixels == pytest.approx((12.0, -5.0)) and s.physical is None
    assert s.to_dict()["physical"] is None and "+12.00, -5.00 px" in s.describe()


def test_a_pixel_size_gives_the_shift_in_its_unit() -> None:
    s = centre_shift(T, ImageMeta(pixel_size=(0.5, 0.25), unit="µm"), ImageMeta())
    assert s.physical == pytest.approx((6.0, -1.25)) and s.unit == "µm" and s.frame == "fixed pixel size"


def test_two_georeferences_give_the_correction_of_the_moving_one() -> None:
    fixed = ImageMeta(georef=Georef("EPSG:32633", UTM))
    off = (10.0, 0.0, 500000.0 + 30.0, 0.0, -10.0, 5000000.0 - 20.0)  # the moving claims 30 m E, 20 m S
    s = centre_shift(T, fixed, ImageMeta(georef=Georef("EPSG:32633", off)))
    # its centre lies at fixed pixel + (12, -5): 120 m E and 50 m N of where the fixed grid puts it,
    # and its own georeference put it 30 m E and 20 m S already
    assert s.physical == pytest.approx((120.0 - 30.0, 50.0 + 20.0)) and s.frame == "EPSG:32633 map"


def test_another_crs_on_the_moving_image_falls_back_to_the_fixed_grid() -> None:
    fixed = ImageMeta(georef=Georef("EPSG:32633", UTM))
    s = centre_shift(T, fixed, ImageMeta(georef=Georef("EPSG:32632", UTM)))
    assert s.physical == pytest.approx((120.0, 50.0)) and "fixed pixel size" in s.frame
