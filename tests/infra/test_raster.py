"""infra.raster and infra.meta: metadata read, carried through resampling, written, and what is lost."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ahfd.errors import InvalidImageError
from infra.errors import MetadataError
from infra.meta import scale_matrix
from infra.raster import Georef, ImageMeta, Raster, lost_metadata, read_raster, write_raster

UTM33 = Georef("EPSG:32633", (10.0, 0.0, 500000.0, 0.0, -10.0, 5000000.0))
DTYPES = (np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32, np.float32, np.float64)


@st.composite
def images(draw: st.DrawFn) -> np.ndarray:
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    h, w, c = draw(st.integers(1, 24)), draw(st.integers(1, 24)), draw(st.integers(1, 5))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    shape = (h, w) if c == 1 else (h, w, c)
    if dtype.kind == "f":
        return rng.standard_normal(shape).astype(dtype) * 1000
    info = np.iinfo(dtype)
    return rng.integers(info.min, info.max, shape, dtype=dtype, endpoint=True)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(image=images(), suffix=st.sampled_from([".tif", ".ome.tif", ".tiff"]), size=st.floats(1e-3, 1e3))
def test_pixels_and_pixel_size_round_trip(
    tmp_path: Path, image: np.ndarray, suffix: str, size: float
) -> None:
    path = tmp_path / f"round{suffix}"
    write_raster(path, image, ImageMeta(pixel_size=(size, 2 * size), unit="µm"))
    back = read_raster(path)
    assert back.pixels.dtype == image.dtype and back.pixels.shape == image.shape
    np.testing.assert_array_equal(back.pixels, image)
    assert back.meta.pixel_size_in("µm") == pytest.approx((size, 2 * size), rel=1e-6)
    assert back.meta.format == ("ome-tiff" if suffix == ".ome.tif" else "tiff")


def test_other_formats_read_as_opencv_with_their_format(tmp_path: Path) -> None:
    image = np.random.default_rng(1).integers(0, 256, (20, 30, 3), dtype=np.uint8)
    for suffix, name in (
        (".png", "png"),
        (".jpg", "jpeg"),
        (".bmp", "bmp"),
        (".webp", "webp"),
        (".ppm", "pnm"),
    ):
        path = tmp_path / f"a{suffix}"
        write_raster(path, image, ImageMeta(pixel_size=(1.0, 1.0), unit="mm"))
        raster = read_raster(path)
        np.testing.assert_array_equal(raster.pixels, cv2.imread(str(path), cv2.IMREAD_UNCHANGED))
        assert raster.meta == ImageMeta(format=name)
    with pytest.raises(InvalidImageError, match="level 1, series 0 asked for; the file has one image"):
        read_raster(tmp_path / "a.png", level=1)


def test_pixel_to_map_is_on_pixel_centres() -> None:
    # The top-left pixel's centre lies half a pixel in from the corner the transform gives.
    xy = UTM33.pixel_to_map(np.array([[0.0, 0.0], [-0.5, -0.5], [9.5, 19.5]]))
    np.testing.assert_allclose(xy, [[500005.0, 4999995.0], [500000.0, 5000000.0], [500100.0, 4999800.0]])
    np.testing.assert_allclose(UTM33.map_to_pixel(xy), [[0, 0], [-0.5, -0.5], [9.5, 19.5]], atol=1e-9)


def _similarity(angle: float, scale: float, tx: float, ty: float) -> np.ndarray:
    c, s = scale * np.cos(angle), scale * np.sin(angle)
    return np.array([[c, -s, tx], [s, c, ty], [0, 0, 1]])


@pytest.mark.parametrize(
    "out_to_this",
    [np.eye(3), scale_matrix(0.5, 0.5), scale_matrix(3.0, 1.5), _similarity(0.3, 1.7, 12.0, -4.0)],
)
def test_resampled_georef_puts_every_pixel_centre_where_it_was(out_to_this: np.ndarray) -> None:
    rotated = Georef("", (2.0, 0.5, 1000.0, -0.3, -2.5, 7000.0))
    rng = np.random.default_rng(5)
    p = rng.uniform(-10, 300, (50, 2))
    this = (np.c_[p, np.ones(50)] @ out_to_this.T)[:, :2]
    for georef in (UTM33, rotated):
        new = georef.resampled(out_to_this)
        np.testing.assert_allclose(new.pixel_to_map(p), georef.pixel_to_map(this), rtol=0, atol=1e-6)


@pytest.mark.filterwarnings("ignore:Use `@` matmul:PendingDeprecationWarning")  # inside rasterio.windows
def test_resampled_and_scaled_agree_with_gdal() -> None:
    rasterio = pytest.importorskip("rasterio")
    transform = rasterio.Affine(*UTM33.transform)
    crop = np.array([[1, 0, 10], [0, 1, 20], [0, 0, 1]], np.float64)  # window from col 10, row 20
    window = rasterio.windows.Window(10, 20, 100, 100)
    expected = rasterio.windows.transform(window, transform)
    assert UTM33.resampled(crop).transform == pytest.approx(tuple(expected)[:6], abs=1e-9)
    half = ImageMeta(georef=UTM33, pixel_size=(10.0, 10.0), unit="m").scaled(0.5)  # as gdal overviews
    assert half.georef.transform == pytest.approx(tuple(transform @ rasterio.Affine.scale(2))[:6], abs=1e-9)
    assert half.pixel_size == pytest.approx((20.0, 20.0))


def test_pixel_size_follows_scaling_and_turns() -> None:
    meta = ImageMeta(pixel_size=(0.5, 2.0), unit="µm", format="ome-tiff")
    assert meta.scaled(0.25).pixel_size == pytest.approx((2.0, 8.0))
    assert meta.scaled((2.0, 0.5)).pixel_size == pytest.approx((0.25, 4.0))
    turned = meta.resampled(np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1]]))  # transposed
    assert turned.pixel_size == pytest.approx((2.0, 0.5)) and turned.format == "ome-tiff"
    assert meta.pixel_size_in("mm") == pytest.approx((5e-4, 2e-3))


def test_a_homography_cannot_carry_metadata() -> None:
    h = np.array([[1, 0, 0], [0, 1, 0], [1e-3, 0, 1]])
    with pytest.raises(MetadataError, match="georeference cannot be carried through a projective"):
        ImageMeta(georef=UTM33).resampled(h)
    with pytest.raises(MetadataError, match="pixel size cannot be carried"):
        ImageMeta(pixel_size=(1.0, 1.0), unit="µm").resampled(h)
    plain = ImageMeta(format="png")
    assert plain.resampled(h) == plain


def test_invalid_metadata_is_refused() -> None:
    with pytest.raises(MetadataError, match="pixel_size must be two positive numbers"):
        ImageMeta(pixel_size=(0.0, 1.0))
    with pytest.raises(MetadataError, match="singular"):
        Georef("", (0.0, 0.0, 1.0, 0.0, 0.0, 1.0))
    with pytest.raises(MetadataError, match=r"level 3 is outside 0\.\.2"):
        ImageMeta(level=3, levels=3)
    with pytest.raises(MetadataError, match=r"\(H, W\) or \(H, W, C\)"):
        Raster(np.zeros(5), ImageMeta())


def test_crs_name_and_units_from_wkt1_and_wkt2() -> None:
    wkt1 = UTM33_WKT1
    wkt2 = (
        'PROJCRS["NAD83 / Conus Albers",BASEGEOGCRS["NAD83",DATUM["North American Datum 1983",'
        'ELLIPSOID["GRS 1980",6378137,298.257222101,LENGTHUNIT["metre",1]]],'
        'ANGLEUNIT["degree",0.0174532925199433]],CONVERSION["Conus Albers",METHOD["Albers Equal Area"]],'
        'CS[Cartesian,2],AXIS["easting (X)",east,LENGTHUNIT["US survey foot",0.304800609601219]],'
        'AXIS["northing (Y)",north,LENGTHUNIT["US survey foot",0.304800609601219]],ID["EPSG",5070]]'
    )
    geographic = 'GEOGCS["WGS 84",DATUM["WGS_1984"],UNIT["degree",0.0174532925199433]]'
    assert (Georef(wkt1, UTM33.transform).name, Georef(wkt1, UTM33.transform).units) == (
        "EPSG:32633",
        "metre",
    )
    assert (Georef(wkt2, UTM33.transform).name, Georef(wkt2, UTM33.transform).units) == (
        "EPSG:5070",
        "US survey foot",
    )
    assert (Georef(geographic, UTM33.transform).name, Georef(geographic, UTM33.transform).units) == (
        "WGS 84",
        "degree",
    )
    assert Georef(wkt1, UTM33.transform).describe() == "EPSG:32633, 10 m pixels"


UTM33_WKT1 = (
    'PROJCS["WGS 84 / UTM zone 33N",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,'
    '298.257223563,AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],PRIMEM["Greenwich",0,'
    'AUTHORITY["EPSG","8901"]],UNIT["degree",0.0174532925199433,AUTHORITY["EPSG","9122"]],'
    'AUTHORITY["EPSG","4326"]],PROJECTION["Transverse_Mercator"],PARAMETER["latitude_of_origin",0],'
    'PARAMETER["central_meridian",15],PARAMETER["scale_factor",0.9996],PARAMETER["false_easting",500000],'
    'PARAMETER["false_northing",0],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AXIS["Easting",EAST],'
    'AXIS["Northing",NORTH],AUTHORITY["EPSG","32633"]]'
)


def test_lost_metadata_names_what_and_the_fix(monkeypatch: pytest.MonkeyPatch) -> None:
    geo = ImageMeta(georef=Georef(UTM33_WKT1, UTM33.transform), pixel_size=(10.0, 10.0), unit="m")
    micro = ImageMeta(pixel_size=(5e-5, 5e-5), unit="cm")
    unitless = ImageMeta(pixel_size=(2.0, 2.0))
    assert lost_metadata(Path("out.png"), geo) == [
        "the georeference (EPSG:32633, 10 m pixels): write .tif to keep it"
    ]
    assert lost_metadata(Path("out.ome.tif"), geo) == [
        "the georeference (EPSG:32633, 10 m pixels): write .tif to keep it"
    ]
    assert lost_metadata(Path("out.jpg"), micro) == [
        "the pixel size (0.5 µm pixels): write .tif or .ome.tif to keep it"
    ]
    assert lost_metadata(Path("out.TIF"), unitless) == [
        "the pixel size (2, no unit): give its unit (µm, mm, m, in) to keep it"
    ]
    assert lost_metadata(Path("out.tif"), ImageMeta(pixel_size=(1e-3, 1e-3), unit="degree")) == [
        "the pixel size (0.001 degree pixels): degree is not a length a TIFF holds; "
        "convert it to µm, mm, m or in"
    ]
    assert lost_metadata(Path("out.png"), ImageMeta(format="png")) == []
    assert lost_metadata(Path("out.ome.tiff"), micro) == lost_metadata(Path("out.tiff"), micro) == []
    if importlib.util.find_spec("rasterio") is not None:
        assert lost_metadata(Path("out.tif"), geo) == []
    find = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "rasterio" else find(name, *a)
    )
    assert lost_metadata(Path("out.tif"), geo) == [
        "the georeference (EPSG:32633, 10 m pixels): pip install 'ahfd[geo]' to keep it"
    ]


def test_without_rasterio_a_georeferenced_image_is_written_as_a_tiff_with_its_pixel_size(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    find = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "rasterio" else find(name, *a)
    )
    image = np.zeros((8, 8), np.uint16)
    write_raster(tmp_path / "plain.tif", image, ImageMeta(georef=UTM33, pixel_size=(10.0, 10.0), unit="m"))
    back = read_raster(tmp_path / "plain.tif")
    assert back.meta.format == "tiff" and back.meta.georef is None
    assert back.meta.pixel_size_in("m") == pytest.approx((10.0, 10.0))
