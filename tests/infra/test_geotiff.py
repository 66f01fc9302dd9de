"""infra.geotiff through infra.raster: the georeference read and written as rasterio itself sees it."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from infra.io import read_image
from infra.raster import Georef, ImageMeta, lost_metadata, read_raster, write_raster
from tests.infra.rasters import EPSG, TRANSFORM, astronaut_bgr, make_geotiff

rasterio = pytest.importorskip("rasterio")


def test_the_georeference_is_rasterios(geotiff: Path) -> None:
    raster = read_raster(geotiff)
    with rasterio.open(geotiff) as ds:
        crs, transform = ds.crs, ds.transform
    assert raster.meta.format == "geotiff" and raster.meta.georef is not None
    assert rasterio.crs.CRS.from_wkt(raster.meta.georef.crs) == crs == rasterio.crs.CRS.from_epsg(EPSG)
    assert raster.meta.georef.transform == pytest.approx(tuple(transform)[:6], abs=1e-9)
    assert (raster.meta.georef.name, raster.meta.georef.units) == ("EPSG:32633", "metre")
    assert (raster.meta.pixel_size, raster.meta.unit) == ((10.0, 10.0), "m")
    assert raster.meta.levels == 3 and raster.meta.unread == ()


def test_overview_levels_are_georeferenced_as_gdal_does(geotiff: Path) -> None:
    for level in (1, 2):
        raster = read_raster(geotiff, level=level)
        with rasterio.open(geotiff, overview_level=level - 1) as ds:
            assert raster.pixels.shape == ds.shape
            assert raster.meta.georef.transform == pytest.approx(tuple(ds.transform)[:6], abs=1e-9)
            np.testing.assert_array_equal(raster.pixels, ds.read(1))


def test_gdal_has_nothing_to_say_about_what_is_written(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # GDAL's warnings (an unknown creation option, say) reach the "rasterio" logger, not the terminal.
    image = np.zeros((600, 700, 3), np.uint16)
    with caplog.at_level("DEBUG", logger="rasterio"):
        for tiled in (None, False):
            write_raster(
                tmp_path / "quiet.tif", image, ImageMeta(georef=Georef("EPSG:32633", TRANSFORM)), tiled=tiled
            )
            read_raster(tmp_path / "quiet.tif")
    assert [r.getMessage() for r in caplog.records if r.levelno >= 30] == []


def test_reading_a_geotiff_prints_nothing(geotiff: Path, capfd: pytest.CaptureFixture[str]) -> None:
    cv2.imread(str(geotiff), cv2.IMREAD_UNCHANGED)
    assert "33550" in capfd.readouterr().err  # what OpenCV's libtiff says, so the file can fail this test
    raster = read_raster(geotiff)
    pixels = read_image(geotiff)
    write_raster(geotiff.with_name("again.tif"), raster.pixels, raster.meta)
    read_raster(geotiff.with_name("again.tif"))
    read_raster(geotiff, level=2)
    assert capfd.readouterr() == ("", "")
    np.testing.assert_array_equal(pixels, cv2.imread(str(geotiff), cv2.IMREAD_UNCHANGED))


@pytest.mark.parametrize(
    ("dtype", "channels"), [(np.uint8, 1), (np.uint8, 3), (np.uint16, 3), (np.uint8, 4), (np.float32, 2)]
)
def test_written_georeference_and_bands_read_back_with_rasterio(tmp_path: Path, dtype, channels: int) -> None:
    rng = np.random.default_rng(channels)
    shape = (600, 700, channels) if channels > 1 else (600, 700)
    image = (rng.random(shape) * 200).astype(dtype)
    georef = Georef(rasterio.crs.CRS.from_epsg(32617).to_wkt(), (0.5, 0.1, 300000.0, 0.2, -0.5, 4500000.0))
    path = tmp_path / "out.tif"
    write_raster(path, image, ImageMeta(georef=georef))
    with rasterio.open(path) as ds:
        assert ds.crs == rasterio.crs.CRS.from_epsg(32617)
        assert tuple(ds.transform)[:6] == pytest.approx(georef.transform, abs=1e-9)
        assert ds.profile["tiled"] and ds.profile["blockxsize"] == 512 and ds.compression.name == "deflate"
        assert ds.overviews(1) == [2]  # a COG: overviews down to one block
        bands = ds.read()
        interp = [c.name for c in ds.colorinterp]
    expected = image[..., None] if channels == 1 else image
    if channels in (3, 4):
        expected = np.concatenate([expected[..., 2::-1], expected[..., 3:]], axis=2)
        assert interp == ["red", "green", "blue", "alpha"][:channels]
    np.testing.assert_array_equal(np.moveaxis(bands, 0, 2), expected)
    back = read_raster(path)
    np.testing.assert_array_equal(back.pixels, image)
    assert back.meta.georef.transform == pytest.approx(georef.transform, abs=1e-9)


def test_an_untiled_geotiff_when_asked(tmp_path: Path) -> None:
    path = tmp_path / "striped.tif"
    image = astronaut_bgr(256)
    write_raster(path, image, ImageMeta(georef=Georef("EPSG:32633", TRANSFORM)), tiled=False)
    with rasterio.open(path) as ds:
        assert not ds.profile.get("tiled") and ds.overviews(1) == []
        assert [c.name for c in ds.colorinterp] == ["red", "green", "blue"]
    np.testing.assert_array_equal(read_raster(path).pixels, image)


def test_without_rasterio_the_pixels_come_with_a_note(geotiff: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    find = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "rasterio" else find(name, *a)
    )
    raster = read_raster(geotiff)
    assert raster.meta.georef is None and raster.meta.format == "geotiff"
    assert raster.meta.unread == ("the GeoTIFF georeference (pip install 'ahfd[geo]' to keep it)",)
    np.testing.assert_array_equal(raster.pixels, read_image(geotiff))
    meta = ImageMeta(georef=Georef("EPSG:32633", TRANSFORM), pixel_size=(10.0, 10.0), unit="m")
    assert lost_metadata(geotiff, meta) == [
        "the georeference (EPSG:32633, 10 map-unit pixels): pip install 'ahfd[geo]' to keep it"
    ]


def test_a_colour_geotiff_made_by_rasterio_reads_as_bgr(tmp_path: Path) -> None:
    image = astronaut_bgr(128)
    path = make_geotiff(tmp_path / "colour.tif", image)
    np.testing.assert_array_equal(read_raster(path).pixels, image)
