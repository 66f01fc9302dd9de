"""infra.tiff: TIFFs read through tifffile as OpenCV shows them, with their levels and pixel size."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from ahfd.errors import InvalidImageError
from infra import tiff
from infra.io import read_image
from infra.orientation import ORIENTATIONS, orientation_matrix
from infra.raster import ImageMeta, read_raster, write_raster

RNG = np.random.default_rng(13)
OPENCV_WRITES = {
    "grey8": RNG.integers(0, 256, (21, 34), dtype=np.uint8),
    "bgr8": RNG.integers(0, 256, (21, 34, 3), dtype=np.uint8),
    "bgra8": RNG.integers(0, 256, (21, 34, 4), dtype=np.uint8),
    "grey16": RNG.integers(0, 65536, (21, 34), dtype=np.uint16),
    "bgr16": RNG.integers(0, 65536, (21, 34, 3), dtype=np.uint16),
    "float32": RNG.random((21, 34), dtype=np.float32),
    "bgr_float32": RNG.random((21, 34, 3), dtype=np.float32),
}


@pytest.mark.parametrize("name", sorted(OPENCV_WRITES))
def test_read_image_gives_what_opencv_gives_for_the_tiffs_it_writes(tmp_path: Path, name: str) -> None:
    path = tmp_path / f"{name}.tif"
    assert cv2.imwrite(str(path), OPENCV_WRITES[name])
    expected = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    got = read_image(path)
    assert got.dtype == expected.dtype and got.shape == expected.shape
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(read_raster(path).pixels, expected)


def _orientation(k: int) -> tuple[int, int, int, int, bool]:
    return (274, 3, 1, k, True)  # the Orientation tag, SHORT


def _tifffile_cases() -> dict[str, tuple[np.ndarray, dict]]:
    grey = RNG.integers(0, 256, (20, 30), dtype=np.uint8)
    rgb = RNG.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    cmap = np.zeros((3, 256), np.uint16)
    cmap[0], cmap[1], cmap[2] = np.arange(256) * 257, 65535, (255 - np.arange(256)) * 257
    return {
        "palette": (grey, {"photometric": "palette", "colormap": cmap}),
        "min_is_white": (grey, {"photometric": "miniswhite"}),
        "bilevel": (grey > 100, {}),
        "planar_rgb": (np.moveaxis(rgb, 2, 0), {"photometric": "rgb", "planarconfig": "separate"}),
        "int16": (grey.astype(np.int16) - 100, {}),
        "float64": (grey / 7.0, {}),
        **{
            f"orientation{k}": (rgb, {"photometric": "rgb", "extratags": [_orientation(k)]})
            for k in (2, 3, 4)
        },
    }


@pytest.mark.parametrize("name", sorted(_tifffile_cases()))
def test_read_image_follows_opencv_for_other_tiffs(tmp_path: Path, name: str) -> None:
    data, options = _tifffile_cases()[name]
    path = tmp_path / f"{name}.tif"
    tifffile.imwrite(path, data, **options)
    expected = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    got = read_image(path)
    assert got.dtype == expected.dtype and got.shape == expected.shape
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_the_orientation_tag_turns_pixels_and_metadata_together(tmp_path: Path, orientation: int) -> None:
    # OpenCV 5.1 cannot read orientations 5-8 at all; the table is its ApplyExifOrientation.
    rgb = RNG.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    path = tmp_path / "turned.tif"
    resolution = {"resolution": (1 / 2e-4, 1 / 1e-4), "resolutionunit": "CENTIMETER"}
    tifffile.imwrite(path, rgb, photometric="rgb", extratags=[_orientation(orientation)], **resolution)
    raster = read_raster(path)
    np.testing.assert_array_equal(raster.pixels, ORIENTATIONS[orientation](rgb[..., ::-1]))
    swapped = orientation >= 5
    assert raster.meta.pixel_size == pytest.approx((1e-4, 2e-4) if swapped else (2e-4, 1e-4), rel=1e-9)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_orientation_matrix_maps_upright_pixels_to_the_stored_ones(orientation: int) -> None:
    stored = np.arange(5 * 7).reshape(5, 7)
    upright = ORIENTATIONS[orientation](stored)
    m = orientation_matrix(orientation, *stored.shape)
    ys, xs = np.mgrid[: upright.shape[0], : upright.shape[1]]
    p = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    x, y = (m @ p)[:2].round().astype(int)
    np.testing.assert_array_equal(stored[y, x], upright.ravel())


def test_pyramid_levels_carry_the_pixel_size(ome_pyramid: Path) -> None:
    sizes = []
    for level in range(3):
        raster = read_raster(ome_pyramid, level=level)
        assert raster.pixels.shape == (512 >> level, 512 >> level, 3)
        assert (raster.meta.level, raster.meta.levels, raster.meta.format) == (level, 3, "ome-tiff")
        assert raster.meta.unit == "µm"
        sizes.append(raster.meta.pixel_size)
    assert sizes == [pytest.approx((s, s), rel=1e-12) for s in (0.5, 1.0, 2.0)]
    level1 = tifffile.TiffFile(ome_pyramid).series[0].levels[1].asarray()
    np.testing.assert_array_equal(read_image(ome_pyramid, level=1), level1[..., ::-1])


def test_a_level_or_series_the_file_has_not_is_named_with_those_it_has(ome_pyramid: Path) -> None:
    levels = r"level 3 asked for, series 0 has 3 \(0: 512x512, 1: 256x256, 2: 128x128\)"
    with pytest.raises(InvalidImageError, match=levels):
        read_raster(ome_pyramid, level=3)
    with pytest.raises(InvalidImageError, match=r"series 1 asked for, the file has 1 \(0\)") as err:
        read_raster(ome_pyramid, series=1)
    assert str(ome_pyramid) in str(err.value)
    png = ome_pyramid.with_name("a.png")
    cv2.imwrite(str(png), np.zeros((4, 4), np.uint8))
    with pytest.raises(InvalidImageError, match="only TIFFs have pyramids"):
        read_image(png, level=1)


def test_series_are_chosen_with_their_own_pixel_size(tmp_path: Path) -> None:
    path = tmp_path / "two.ome.tif"
    with tifffile.TiffWriter(path, ome=True) as tw:
        first = {"axes": "YX", "PhysicalSizeX": 0.25, "PhysicalSizeY": 0.25}
        second = {**first, "PhysicalSizeX": 4.0, "PhysicalSizeY": 4.0}
        tw.write(np.full((16, 24), 1, np.uint16), metadata=first)
        tw.write(
            np.full((8, 12), 2, np.uint16),
            metadata={**second, "PhysicalSizeXUnit": "nm", "PhysicalSizeYUnit": "nm"},
        )
    raster = read_raster(path, series=1)
    assert raster.pixels.shape == (8, 12) and int(raster.pixels[0, 0]) == 2
    assert (raster.meta.pixel_size, raster.meta.unit, raster.meta.series) == ((4.0, 4.0), "nm", 1)
    assert read_raster(path).meta.pixel_size == (0.25, 0.25)


@pytest.mark.parametrize(
    ("options", "size", "unit"),
    [
        ({"resolution": (300, 300), "resolutionunit": "INCH"}, (1 / 300, 1 / 300), "in"),
        ({"resolution": (20000, 10000), "resolutionunit": "CENTIMETER"}, (5e-5, 1e-4), "cm"),
        ({"resolution": (300, 300), "resolutionunit": "NONE"}, None, None),
        ({}, None, None),
    ],
)
def test_resolution_tags_give_the_pixel_size(tmp_path: Path, options: dict, size, unit) -> None:
    path = tmp_path / "res.tif"
    tifffile.imwrite(path, np.zeros((8, 8), np.uint8), metadata=None, **options)
    meta = read_raster(path).meta
    assert meta.unit == unit and meta.format == "tiff"
    assert meta.pixel_size == (pytest.approx(size, rel=1e-9) if size else None)


def test_imagej_unit_and_spacing(tmp_path: Path) -> None:
    path = tmp_path / "imagej.tif"
    resolution = (1 / 0.65, 1 / 0.65)
    tifffile.imwrite(
        path, np.zeros((8, 8), np.uint16), imagej=True, resolution=resolution, metadata={"unit": "micron"}
    )
    meta = read_raster(path).meta
    assert meta.unit == "µm" and meta.pixel_size == pytest.approx((0.65, 0.65), rel=1e-6)


def test_bigtiff_tiled_and_multichannel_stacks_read(tmp_path: Path) -> None:
    stack = RNG.integers(0, 4096, (5, 40, 36), dtype=np.uint16)  # five fluorescence channels
    path = tmp_path / "five.ome.tif"
    tifffile.imwrite(path, stack, bigtiff=True, tile=(16, 16), metadata={"axes": "CYX"})
    assert tifffile.TiffFile(path).is_bigtiff
    np.testing.assert_array_equal(read_image(path), np.moveaxis(stack, 0, 2))
    zstack = tmp_path / "z.ome.tif"
    tifffile.imwrite(zstack, stack, metadata={"axes": "ZYX"})
    raster = read_raster(zstack)
    np.testing.assert_array_equal(raster.pixels, stack[0])
    assert raster.meta.unread == ("4 more planes along axis Z (only the first is read; split the file)",)


def test_corrupt_tiff_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "cut.tif"
    path.write_bytes(b"II*\x00\xff\xff\xff\x7f")
    with pytest.raises(InvalidImageError, match="not a TIFF that can be read") as err:
        read_image(path)
    assert str(path) in str(err.value)


def test_written_tiff_pixel_size_reads_back_with_tifffile(tmp_path: Path) -> None:
    image = RNG.integers(0, 65536, (30, 40, 3), dtype=np.uint16)
    meta = ImageMeta(pixel_size=(0.325, 0.5), unit="µm")
    write_raster(tmp_path / "a.ome.tif", image, meta)
    write_raster(tmp_path / "a.tif", image, meta)
    with tifffile.TiffFile(tmp_path / "a.ome.tif") as tf:
        pixels = next(el for el in ET.fromstring(tf.ome_metadata).iter() if el.tag.endswith("Pixels"))
        np.testing.assert_array_equal(tf.asarray(), image[..., ::-1])
    assert float(pixels.attrib["PhysicalSizeX"]) == pytest.approx(0.325, rel=1e-12)
    assert float(pixels.attrib["PhysicalSizeY"]) == pytest.approx(0.5, rel=1e-12)
    assert pixels.attrib["PhysicalSizeXUnit"] == pixels.attrib["PhysicalSizeYUnit"] == "µm"
    with tifffile.TiffFile(tmp_path / "a.tif") as tf:
        page = tf.pages.first
        assert page.resolutionunit == tifffile.RESUNIT.CENTIMETER
        assert page.get_resolution() == pytest.approx((1e4 / 0.325, 1e4 / 0.5), rel=1e-9)
        np.testing.assert_array_equal(tf.asarray(), image[..., ::-1])


def test_large_tiffs_are_written_tiled_and_as_bigtiff(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    wide = np.zeros((16, tiff.TILE_ABOVE + 1), np.uint8)
    write_raster(tmp_path / "wide.tif", wide, ImageMeta())
    write_raster(tmp_path / "small.tif", wide[:, :100], ImageMeta())
    write_raster(tmp_path / "forced.tif", wide[:, :100], ImageMeta(), tiled=True)
    monkeypatch.setattr(tiff, "BIGTIFF_ABOVE", 1000)
    write_raster(tmp_path / "big.tif", wide[:, :100], ImageMeta())
    shown = {n: tifffile.TiffFile(tmp_path / f"{n}.tif") for n in ("wide", "small", "forced", "big")}
    assert [shown[n].pages.first.is_tiled for n in ("wide", "small", "forced")] == [True, False, True]
    assert [shown[n].is_bigtiff for n in ("small", "big")] == [False, True]
    np.testing.assert_array_equal(read_image(tmp_path / "wide.tif"), wide)
    for tf in shown.values():
        tf.close()


_WITHOUT_IMAGECODECS = """
import sys
sys.modules["imagecodecs"] = None
from pathlib import Path
import cv2, numpy as np
from infra.io import read_image
from infra.errors import MissingExtraError
lzw, pyramid = Path(sys.argv[1]), Path(sys.argv[2])
assert np.array_equal(read_image(lzw), cv2.imread(str(lzw), cv2.IMREAD_UNCHANGED))
try:
    read_image(pyramid, level=1)
except MissingExtraError as exc:
    print(exc)
"""


def test_without_imagecodecs_opencv_stands_in_or_the_extra_is_named(tmp_path: Path) -> None:
    image = RNG.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "lzw.tif"), image)  # OpenCV writes LZW
    pyramid = tmp_path / "lzw.ome.tif"
    with tifffile.TiffWriter(pyramid, ome=True) as tw:
        tw.write(image, subifds=1, photometric="rgb", compression="lzw")
        tw.write(image[::2, ::2], subfiletype=1, photometric="rgb", compression="lzw")
    root = str(Path(__file__).resolve().parents[2])
    run = subprocess.run(
        [sys.executable, "-c", _WITHOUT_IMAGECODECS, str(tmp_path / "lzw.tif"), str(pyramid)],
        capture_output=True,
        text=True,
        env={"PYTHONPATH": root},
        timeout=120,
        check=True,
    )
    assert run.stdout == (
        f"{pyramid}: reading its COMPRESSION.LZW compression needs imagecodecs, which is not installed: "
        "pip install 'ahfd[tiff]'\n"
    )
    assert run.stderr == ""


def _aperio(size: str, mpp: str = "0.4990") -> str:
    return f"Aperio Image Library v12.0.15 \r\n{size} (256x256) RAW/RGB|AppMag = 20|MPP = {mpp}|Filename = t"


def test_an_aperio_svs_gives_its_levels_and_its_microns_per_pixel(tmp_path: Path) -> None:
    """An SVS as Aperio lays it out (baseline, thumbnail, reduced levels by 4): tifffile's series,
    read by windows, and the pixel size from the description's MPP."""
    from infra.pyramid import open_pyramid

    rng = np.random.default_rng(3)
    base = rng.integers(0, 255, (1000, 1200, 3), dtype=np.uint8)
    levels = [base] + [
        cv2.resize(base, None, fx=4.0**-k, fy=4.0**-k, interpolation=cv2.INTER_AREA) for k in (1, 2)
    ]
    path = tmp_path / "slide.svs"
    with tifffile.TiffWriter(path) as tw:
        tw.write(
            base,
            tile=(256, 256),
            photometric="rgb",
            description=_aperio("1200x1000 [0,0 1200x1000]"),
            metadata=None,
        )
        tw.write(
            levels[2][:50, :60], photometric="rgb", description=_aperio("1200x1000 -> 60x50"), metadata=None
        )
        for lv in levels[1:]:
            size = f"1200x1000 -> {lv.shape[1]}x{lv.shape[0]}"
            tw.write(lv, tile=(256, 256), photometric="rgb", description=_aperio(size), metadata=None)
    with open_pyramid(path) as slide:
        assert slide.levels[:3] == ((1000, 1200), (250, 300), (62, 75))
        assert slide.meta.pixel_size == pytest.approx((0.499, 0.499)) and slide.meta.unit == "µm"
        np.testing.assert_array_equal(slide.read(1, (10, 90, 20, 200)), levels[1][10:90, 20:200, ::-1])
    raster = read_raster(path)
    assert raster.meta.pixel_size == pytest.approx((0.499, 0.499)) and raster.pixels.shape == (1000, 1200, 3)
    with pytest.raises(InvalidImageError):  # the thumbnail is series 1, not a level
        read_raster(path, level=3)
