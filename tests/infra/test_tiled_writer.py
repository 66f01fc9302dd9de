"""infra.tiled_writer: tiled pyramids written from a tile function, read back by tifffile and rasterio."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from collections import namedtuple
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from infra import tiled_writer
from infra.errors import OutputError
from infra.meta import Georef, ImageMeta
from infra.tiled_writer import write_tiled
from tests.infra.rasters import EPSG, TRANSFORM, ome_pixel_size

ROOT = Path(__file__).resolve().parents[2]
RNG = np.random.default_rng(15)
OME_META = ImageMeta(pixel_size=(0.25, 0.25), unit="µm")
GEO_META = ImageMeta(georef=Georef(f"EPSG:{EPSG}", TRANSFORM))


def _image(h: int, w: int, channels: int, dtype: type = np.uint8) -> np.ndarray:
    shape = (h, w) if channels == 1 else (h, w, channels)
    noise = RNG.random(shape, dtype=np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 2)
    top = 255 if dtype == np.uint8 else 65535
    return (smooth * top).astype(dtype)


def _tiles_of(image: np.ndarray):  # type: ignore[no-untyped-def]
    def tile_fn(window: tuple[int, int, int, int]) -> np.ndarray:
        y0, y1, x0, x1 = window
        return image[y0:y1, x0:x1]

    return tile_fn


def _halvings(image: np.ndarray, count: int) -> list[np.ndarray]:
    out = [image]
    for _ in range(count - 1):
        h, w = out[-1].shape[:2]
        out.append(cv2.resize(out[-1], ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA))
    return out


def _tifffile_levels(path: Path) -> list[np.ndarray]:
    """Every level as tifffile itself reads it, in OpenCV's BGR order for 3/4 channels."""
    with tifffile.TiffFile(path) as tf:
        levels = [level.asarray() for level in tf.series[0].levels]
    return [
        lv[..., [2, 1, 0, *range(3, lv.shape[2])]] if lv.ndim == 3 and lv.shape[2] in (3, 4) else lv
        for lv in levels
    ]


Case = namedtuple("Case", "name shape channels dtype meta")
CASES = [
    Case("rgb.ome.tif", (1100, 1337), 3, np.uint8, OME_META),
    Case("grey16.tif", (1111, 1500), 1, np.uint16, OME_META),
    Case("bgra.tiff", (700, 2100), 4, np.uint8, ImageMeta()),
    Case("five.ome.tif", (600, 1200), 5, np.uint8, OME_META),
]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_every_level_reads_back_in_tifffile_as_inter_area_halvings(tmp_path: Path, case: Case) -> None:
    image = _image(*case.shape, case.channels, case.dtype)
    path = tmp_path / case.name
    write_tiled(path, case.shape, case.dtype, case.channels, _tiles_of(image), case.meta, tile=256)
    levels = _tifffile_levels(path)
    assert max(levels[-1].shape[:2]) <= 1024 < max(levels[-2].shape[:2])
    np.testing.assert_array_equal(levels[0], image)
    for got, expected in zip(levels, _halvings(image, len(levels)), strict=True):
        assert got.shape == expected.shape and got.dtype == expected.dtype
        assert np.abs(got.astype(np.int64) - expected).max() <= 1
    if case.name.endswith(".ome.tif"):
        np.testing.assert_allclose(ome_pixel_size(path), (0.25, 0.25))


def test_geotiff_is_a_cog_with_overviews_that_rasterio_reads_back(tmp_path: Path) -> None:
    rasterio = pytest.importorskip("rasterio")
    image = _image(1200, 2080, 3)
    path = tmp_path / "scene.tif"
    write_tiled(path, (1200, 2080), np.uint8, 3, _tiles_of(image), GEO_META, tile=256)
    with rasterio.open(path) as ds:
        assert ds.crs.to_epsg() == EPSG and tuple(ds.transform)[:6] == TRANSFORM
        assert ds.overviews(1) == [2, 4] and ds.block_shapes[0] == (256, 256)
        assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"  # GDAL's mark of a COG
        np.testing.assert_array_equal(np.moveaxis(ds.read(), 0, 2)[..., ::-1], image)
    assert [p.name for p in tmp_path.iterdir()] == ["scene.tif"]  # the intermediate GeoTIFF is gone
    for k, expected in enumerate(_halvings(image, 3)[1:]):
        with rasterio.open(path, overview_level=k) as ds:
            got = np.moveaxis(ds.read(), 0, 2)[..., ::-1]
            assert got.shape == expected.shape
            assert np.abs(got.astype(int) - expected).max() <= 1


@pytest.mark.filterwarnings("ignore:Dataset has no geotransform")
def test_rasterio_reads_the_plain_tiff_and_levels_arg(tmp_path: Path) -> None:
    rasterio = pytest.importorskip("rasterio")
    image = _image(900, 1000, 1)
    path = tmp_path / "plain.tif"
    write_tiled(path, (900, 1000), np.uint8, 1, _tiles_of(image), ImageMeta(), tile=128, levels=2)
    assert len(_tifffile_levels(path)) == 2
    with rasterio.open(path) as ds:
        np.testing.assert_array_equal(ds.read(1), image)


def test_a_thread_pool_writes_the_same_pixels(tmp_path: Path) -> None:
    image = _image(1000, 1300, 3)
    write_tiled(tmp_path / "serial.ome.tif", (1000, 1300), np.uint8, 3, _tiles_of(image), OME_META, tile=128)
    with ThreadPoolExecutor(2) as pool:
        write_tiled(
            tmp_path / "pool.ome.tif",
            (1000, 1300),
            np.uint8,
            3,
            _tiles_of(image),
            OME_META,
            tile=128,
            executor=pool,
        )
    for a, b in zip(
        _tifffile_levels(tmp_path / "serial.ome.tif"),
        _tifffile_levels(tmp_path / "pool.ome.tif"),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)


def test_progress_counts_every_tile_of_every_level(tmp_path: Path) -> None:
    calls: list[tuple[int, int]] = []
    image = _image(1100, 1200, 1)
    write_tiled(
        tmp_path / "p.tif",
        (1100, 1200),
        np.uint8,
        1,
        _tiles_of(image),
        ImageMeta(),
        tile=256,
        progress=lambda done, total: calls.append((done, total)),
    )
    # levels 1100x1200 (5 x 5 tiles) and 550x600 (3 x 3)
    assert calls[-1] == (34, 34)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
@pytest.mark.parametrize("name", ["fails.ome.tif", "fails.tif"])
def test_nothing_is_left_when_tile_fn_fails(tmp_path: Path, error: type[BaseException], name: str) -> None:
    calls = []

    def tile_fn(window: tuple[int, int, int, int]) -> np.ndarray:
        calls.append(window)
        if len(calls) > 20:  # in the third row of tiles
            raise error("tile_fn failed")
        return np.zeros((window[1] - window[0], window[3] - window[2]), np.uint8)

    meta = GEO_META if name == "fails.tif" else OME_META
    if name == "fails.tif":
        pytest.importorskip("rasterio")
    (tmp_path / "out").mkdir()
    with pytest.raises(error, match="tile_fn failed"):
        write_tiled(tmp_path / "out" / name, (1000, 1000), np.uint8, 1, tile_fn, meta, tile=128)
    assert list((tmp_path / "out").iterdir()) == []


def test_the_disk_space_is_checked_up_front(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(tiled_writer.shutil, "disk_usage", lambda _: usage(10**9, 10**9 - 10**6, 10**6))
    calls = []

    def tile_fn(window: tuple[int, int, int, int]) -> np.ndarray:
        calls.append(window)
        return np.zeros((window[1] - window[0], window[3] - window[2], 3), np.uint8)

    with pytest.raises(
        OutputError,
        match=r"big.ome.tif: a 40000x30000 image of 3 x uint8 needs up to 6.0 GB .* "
        r"has 0.0 GB free; free some space or write it elsewhere",
    ):
        write_tiled(tmp_path / "big.ome.tif", (30000, 40000), np.uint8, 3, tile_fn, OME_META)
    assert calls == [] and list(tmp_path.iterdir()) == []


def test_check_space_asks_the_nearest_folder_that_exists(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    usage = namedtuple("usage", "total used free")
    asked = []

    def disk_usage(folder: Path) -> object:
        asked.append(Path(folder))
        return usage(10**12, 0, 10**9)

    monkeypatch.setattr(tiled_writer.shutil, "disk_usage", disk_usage)
    tiled_writer.check_space(tmp_path / "new" / "small.tif", (1000, 1000), np.uint8, 1, ImageMeta())
    with pytest.raises(OutputError, match=r"w.tif: a 40000x30000 image of 1 x uint16 needs up to 4.0 GB"):
        tiled_writer.check_space(tmp_path / "new" / "w.tif", (30000, 40000), np.uint16, 1, ImageMeta())
    assert asked == [tmp_path, tmp_path] and not (tmp_path / "new").exists()


def test_bad_arguments_and_tiles_are_output_errors(tmp_path: Path) -> None:
    zeros = _tiles_of(np.zeros((100, 100), np.uint8))
    with pytest.raises(OutputError, match=r"multiple of 16"):
        write_tiled(tmp_path / "a.tif", (100, 100), np.uint8, 1, zeros, ImageMeta(), tile=100)
    with pytest.raises(OutputError, match=r"\.ome\.tif, \.tif or \.tiff; change the suffix"):
        write_tiled(tmp_path / "a.png", (100, 100), np.uint8, 1, zeros, ImageMeta())
    with pytest.raises(OutputError, match=r"integer or float pixels, not bool"):
        write_tiled(tmp_path / "a.tif", (100, 100), np.bool_, 1, zeros, ImageMeta())
    with pytest.raises(
        OutputError, match=r"levels=9 asked for, a 100x100 image halves into 8; ask for fewer"
    ):
        write_tiled(tmp_path / "a.tif", (100, 100), np.uint8, 1, zeros, ImageMeta(), levels=9)
    with pytest.raises(
        OutputError,
        match=r"tile_fn gave shape \(16, 16\) for the window \(0, 16, 0, 16\); "
        r"expected \(16, 16, 3\)",
    ):
        write_tiled(
            tmp_path / "a.tif",
            (16, 16),
            np.uint8,
            3,
            lambda w: np.zeros((16, 16), np.uint8),
            ImageMeta(),
            tile=16,
        )
    assert list(tmp_path.iterdir()) == []


_MEMORY_CHILD = textwrap.dedent(
    """
    import resource, sys
    import numpy as np
    from infra.meta import ImageMeta
    from infra.tiled_writer import write_tiled

    side, out = int(sys.argv[1]), sys.argv[2]

    def tile_fn(window):
        y0, y1, x0, x1 = window
        y = np.arange(y0, y1, dtype=np.float32)[:, None]
        x = np.arange(x0, x1, dtype=np.float32)[None, :]
        v = (127 + 60 * np.sin(x * 0.013) * np.cos(y * 0.007) + 60 * np.sin((x + y) * 0.05)).astype(np.uint8)
        return np.stack([v, 255 - v, v // 2], axis=2)

    write_tiled(out + ".warm.ome.tif", (600, 600), np.uint8, 3, tile_fn, ImageMeta())
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    write_tiled(out, (side, side), np.uint8, 3, tile_fn, ImageMeta())
    print(base, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    """
)


def test_peak_memory_is_a_few_tile_rows_not_the_image(tmp_path: Path) -> None:
    side = 6000  # 103 MiB of BGR; one row of 512 px tiles is 9 MiB
    result = subprocess.run(
        [sys.executable, "-c", _MEMORY_CHILD, str(side), str(tmp_path / "m.ome.tif")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
        timeout=120,
        check=True,
    )
    base_kb, peak_kb = (int(v) for v in result.stdout.split())
    image_kb = side * side * 3 / 1024
    assert (peak_kb - base_kb) < 0.7 * image_kb, (base_kb, peak_kb)
    assert len(_tifffile_levels(tmp_path / "m.ome.tif")) == 4
