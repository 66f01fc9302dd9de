"""infra.pyramid: windowed, lazy reading of levels, every backend against the in-memory truth."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from ahfd.errors import InvalidImageError
from infra import levels as levels_module
from infra.halve import Halver, halve
from infra.meta import scale_matrix
from infra.pyramid import Pyramid, array_pyramid, open_pyramid
from infra.raster import read_raster
from tests.infra.rasters import astronaut_bgr, make_geotiff, make_ome_pyramid

RNG = np.random.default_rng(14)
#: Windows inside, across the edges of, and covering a level (clipped to it).
WINDOWS = [(10, 100, 37, 200), (-5, 77, 3, 91), (0, 10**6, 0, 10**6), (100, 101, 60, 61)]


def _image(h: int = 1100, w: int = 1500) -> np.ndarray:
    """Detail at every scale: the astronaut resized plus noise (BGR uint8)."""
    smooth = cv2.resize(astronaut_bgr(), (w, h), interpolation=cv2.INTER_LINEAR).astype(np.int16)
    noise = RNG.integers(-20, 21, (h, w, 3), dtype=np.int16)
    return np.clip(smooth + noise, 0, 255).astype(np.uint8)


def _cv_levels(image: np.ndarray, count: int) -> list[np.ndarray]:
    out = [image]
    for _ in range(count - 1):
        h, w = out[-1].shape[:2]
        out.append(cv2.resize(out[-1], ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA))
    return out


def _check_against(pyr: Pyramid, truth: list[np.ndarray], tol: int = 0) -> None:
    assert len(pyr.levels) == len(truth)
    for k, expected in enumerate(truth):
        assert pyr.levels[k] == expected.shape[:2]
        full = pyr.read(k)
        assert full.dtype == expected.dtype and full.shape == expected.shape
        assert np.abs(full.astype(np.int64) - expected).max() <= tol, k
        for y0, y1, x0, x1 in WINDOWS:
            got = pyr.read(k, (y0, y1, x0, x1))
            np.testing.assert_array_equal(got, full[max(y0, 0) : y1, max(x0, 0) : x1])
        h, w = pyr.levels[k]
        h0, w0 = truth[0].shape[:2]
        np.testing.assert_allclose(pyr.level_to_full(k), scale_matrix(w / w0, h / h0))


def test_array_pyramid_levels_are_cv2_resize_halvings() -> None:
    image = _image(1100, 1501)
    pyr = array_pyramid(image)
    assert pyr.levels == ((1100, 1501), (550, 751), (275, 376))  # next: 138 < 256
    _check_against(pyr, _cv_levels(image, 3))
    assert pyr.channels == 3 and pyr.dtype == np.uint8
    assert isinstance(pyr, Pyramid)


def test_level_to_full_maps_a_level_pixel_centre_to_level_0() -> None:
    pyr = array_pyramid(_image(1024, 1024))
    # A level-1 pixel covers level-0 pixels 2x, 2x+1: its centre is at 2x + 0.5.
    np.testing.assert_allclose(pyr.level_to_full(1) @ [10, 20, 1], [20.5, 40.5, 1])
    np.testing.assert_allclose(pyr.level_to_full(2) @ [0, 0, 1], [1.5, 1.5, 1])
    assert pyr.level_for(1024 * 1024) == 0
    assert pyr.level_for(512 * 512) == 1
    assert pyr.level_for(10) == len(pyr.levels) - 1


SHAPES = [(37, 53, 1), (64, 48, 3), (65, 64, 1), (101, 99, 5), (1, 7, 1)]


@pytest.mark.parametrize(("h", "w", "channels"), SHAPES)
@pytest.mark.parametrize("band", [1, 3, 1000])
def test_halver_streams_what_cv2_resize_gives(h: int, w: int, channels: int, band: int) -> None:
    image = RNG.integers(0, 256, (h, w) if channels == 1 else (h, w, channels), dtype=np.uint8)
    halver = Halver(h, w)
    out = np.concatenate([halver.push(image[y : y + band]) for y in range(0, h, band)])
    assert halver.done
    if channels <= 4:
        expected = cv2.resize(image, ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA)
        expected = expected.reshape(out.shape)
    else:  # beyond OpenCV's 4 channels: channel by channel
        expected = np.stack([halve(image[..., c]) for c in range(channels)], axis=2)
    assert out.shape == expected.shape
    assert np.abs(out.astype(int) - expected).max() <= 1


def test_ome_pyramid_levels_and_windows(ome_pyramid: Path) -> None:
    truth = [read_raster(ome_pyramid, level=k).pixels for k in range(3)]
    with open_pyramid(ome_pyramid) as pyr:
        assert type(pyr).__name__ == "TiffPyramid"
        _check_against(pyr, truth)
        assert pyr.meta.pixel_size == (0.5, 0.5) and pyr.meta.unit == "µm"


def test_geotiff_through_rasterio_windows_and_overviews(geotiff: Path) -> None:
    truth = [read_raster(geotiff, level=k).pixels for k in range(3)]
    with open_pyramid(geotiff) as pyr:
        assert type(pyr).__name__ == "GeoTiffPyramid"
        _check_against(pyr, truth)
        assert pyr.meta.georef is not None and pyr.meta.georef.name == "EPSG:32633"


def test_rgb_geotiff_is_bgr_like_read_raster(tmp_path: Path) -> None:
    pytest.importorskip("rasterio")
    image = _image(300, 400)
    path = make_geotiff(tmp_path / "rgb.tif", image)
    with open_pyramid(path) as pyr:
        assert pyr.channels == 3
        np.testing.assert_array_equal(pyr.read(0, (5, 50, 7, 90)), image[5:50, 7:90])


@pytest.mark.parametrize(
    "options",
    [
        {"tile": (64, 64), "compression": "zlib"},
        {"rowsperstrip": 13, "compression": "zlib"},
        {"rowsperstrip": 7, "planarconfig": "separate"},
    ],
    ids=["tiled", "strips", "planar"],
)
@pytest.mark.parametrize("in_memory", [True, False], ids=["levels-in-memory", "levels-on-disk"])
def test_tiff_without_pyramid_builds_its_levels_by_streaming(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, options: dict, in_memory: bool
) -> None:
    if not in_memory:
        monkeypatch.setattr(levels_module, "IN_MEMORY_BYTES", 1000)
    monkeypatch.setattr(levels_module, "BAND_BYTES", 50_000)  # many bands
    image = _image(1100, 1501)
    rgb = image[..., ::-1]
    data = np.moveaxis(rgb, 2, 0) if options.get("planarconfig") == "separate" else rgb
    path = tmp_path / "plain.tif"
    tifffile.imwrite(path, data, photometric="rgb", **options)
    with open_pyramid(path) as pyr:
        _check_against(pyr, _cv_levels(image, 3))


def test_grey_16_bit_tiff_and_a_png(tmp_path: Path) -> None:
    grey = (RNG.random((700, 900)) * 65535).astype(np.uint16)
    tifffile.imwrite(tmp_path / "grey.tif", grey, tile=(32, 48))
    with open_pyramid(tmp_path / "grey.tif") as pyr:
        assert pyr.channels == 1
        _check_against(pyr, _cv_levels(grey, 2))
    image = _image(600, 520)
    cv2.imwrite(str(tmp_path / "x.png"), image)
    with open_pyramid(tmp_path / "x.png") as pyr:
        assert pyr.path == tmp_path / "x.png"
        _check_against(pyr, _cv_levels(image, 2))


def test_ome_channel_planes_are_channels(tmp_path: Path) -> None:
    planes = RNG.integers(0, 4096, (2, 300, 280), dtype=np.uint16)
    path = tmp_path / "two.ome.tif"
    tifffile.imwrite(path, planes, ome=True, metadata={"axes": "CYX"}, tile=(64, 64))
    with open_pyramid(path) as pyr:
        assert pyr.channels == 2
        np.testing.assert_array_equal(pyr.read(0, (10, 50, 20, 99)), np.moveaxis(planes, 0, 2)[10:50, 20:99])


def test_an_oriented_tiff_is_read_whole_as_read_raster_does(tmp_path: Path) -> None:
    image = _image(200, 300)
    path = tmp_path / "turned.tif"
    tifffile.imwrite(path, image[..., ::-1], photometric="rgb", extratags=[(274, 3, 1, 6, True)])
    with open_pyramid(path) as pyr:
        np.testing.assert_array_equal(pyr.read(0), read_raster(path).pixels)


def test_errors_name_the_file(tmp_path: Path, ome_pyramid: Path) -> None:
    with open_pyramid(ome_pyramid) as pyr:
        with pytest.raises(InvalidImageError, match=r"astronaut.ome.tif: level 3 asked for, it has 3"):
            pyr.read(3)
        with pytest.raises(InvalidImageError, match=r"level -1 asked for"):
            pyr.level_to_full(-1)
        with pytest.raises(InvalidImageError, match=r"window .* is empty or outside level 1 \(256x256\)"):
            pyr.read(1, (300, 400, 0, 10))
        with pytest.raises(InvalidImageError, match=r"is empty or outside"):
            pyr.read(0, (10, 10, 0, 10))
        with pytest.raises(InvalidImageError, match=r"four integers"):
            pyr.read(0, (1, 2))  # type: ignore[arg-type]
    with pytest.raises(InvalidImageError, match=r"series 2 asked for"):
        open_pyramid(ome_pyramid, series=2)
    with pytest.raises(InvalidImageError, match=r"no such file"):
        open_pyramid(tmp_path / "missing.tif")
    broken = tmp_path / "broken.tif"
    broken.write_bytes(b"II*\0" + b"\0" * 20)
    with pytest.raises(InvalidImageError, match=r"broken.tif: not a TIFF that can be read"):
        open_pyramid(broken)


def test_a_corrupt_tile_is_an_error_naming_the_file(tmp_path: Path) -> None:
    path = tmp_path / "corrupt.tif"
    tifffile.imwrite(path, _image(256, 256)[..., 0], tile=(64, 64), compression="zlib")
    with tifffile.TiffFile(path) as tf:
        offset = tf.pages[0].dataoffsets[5]
    data = bytearray(path.read_bytes())
    data[offset : offset + 20] = b"\xff" * 20
    path.write_bytes(bytes(data))
    with open_pyramid(path) as pyr:
        pyr.read(0, (0, 60, 0, 60))  # tile 0 is sound
        with pytest.raises(InvalidImageError, match=r"corrupt.tif: a tile or strip cannot be decoded"):
            pyr.read(0, (64, 128, 64, 128))


def test_make_ome_pyramid_grey_levels(tmp_path: Path) -> None:
    grey = _image(512, 512)[..., 1]
    path = make_ome_pyramid(tmp_path / "grey.ome.tif", grey, levels=2)
    with open_pyramid(path) as pyr:
        assert pyr.channels == 1 and len(pyr.levels) == 2
        np.testing.assert_array_equal(pyr.read(1), read_raster(path, level=1).pixels)


def test_windows_read_from_two_threads_at_once_are_right(tmp_path) -> None:
    """One file handle, two threads: each window must still be its own (tifffile's lock on)."""
    from concurrent.futures import ThreadPoolExecutor

    from infra.pyramid import open_pyramid

    image = (np.random.default_rng(7).random((1024, 1024)) * 255).astype(np.uint8)
    tifffile.imwrite(tmp_path / "t.tif", image, tile=(64, 64), compression="zlib")
    windows = [(y, y + 200, x, x + 300) for y in range(0, 800, 37) for x in range(0, 700, 53)]
    with open_pyramid(tmp_path / "t.tif") as pyramid, ThreadPoolExecutor(2) as pool:
        for _ in range(3):
            got = list(pool.map(lambda w: pyramid.read(0, w), windows))
            for (y0, y1, x0, x1), part in zip(windows, got, strict=True):
                np.testing.assert_array_equal(part, image[y0:y1, x0:x1])


@pytest.mark.parametrize("kind", ["ome_pyramid", "geotiff"])
def test_a_file_pyramid_pickles_as_its_file(kind: str, request: pytest.FixtureRequest) -> None:
    import pickle

    path = request.getfixturevalue(kind)
    with open_pyramid(path) as pyr:
        data = pickle.dumps(pyr)
        assert len(data) < 4096  # the path, not the pixels or a file handle
        with pickle.loads(data) as again:
            assert type(again) is type(pyr) and again.levels == pyr.levels and again.meta == pyr.meta
            for level, window in ((0, (3, 170, 250, 511)), (1, (0, 40, 7, 90))):
                np.testing.assert_array_equal(again.read(level, window), pyr.read(level, window))
