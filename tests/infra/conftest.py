"""Files for the I/O tests: a GeoTIFF (EPSG:32633, 10 m pixels) and an OME-TIFF pyramid (0.5 µm)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.infra.rasters import make_geotiff, make_ome_pyramid


@pytest.fixture
def geotiff(tmp_path: Path) -> Path:
    """The camera (512 x 512 grey) as a tiled GeoTIFF made by rasterio, with overviews 2 and 4."""
    pytest.importorskip("rasterio")
    return make_geotiff(tmp_path / "camera_utm.tif", overviews=(2, 4))


@pytest.fixture
def ome_pyramid(tmp_path: Path) -> Path:
    """The astronaut (512 x 512 BGR) as a tiled OME-TIFF made by tifffile, 3 levels, 0.5 µm pixels."""
    return make_ome_pyramid(tmp_path / "astronaut.ome.tif")
