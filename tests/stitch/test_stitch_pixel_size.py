"""The panorama's physical pixel size, from the inputs' (OME-TIFF) through the cameras."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import tifffile
from stitch_cases import CROP_H, CROP_W, OFFSETS
from typer.testing import CliRunner

from cli import app
from infra.meta import ImageMeta
from stitch import StitchConfig, Stitcher
from tests.infra.rasters import ome_pixel_size

UM = 0.5


def _write_ome(path: Path, bgr: np.ndarray, pixel: float = UM, unit: str = "µm") -> Path:
    meta = {"axes": "YXS", "PhysicalSizeX": pixel, "PhysicalSizeY": pixel}
    meta |= {"PhysicalSizeXUnit": unit, "PhysicalSizeYUnit": unit}
    tifffile.imwrite(path, np.ascontiguousarray(bgr[:, :, ::-1]), photometric="rgb", metadata=meta)
    return path


@pytest.fixture
def tiles(tmp_path: Path, crops: list[np.ndarray]) -> list[Path]:
    return [_write_ome(tmp_path / f"tile{k}.ome.tif", c) for k, c in enumerate(crops)]


def _scans(**kwargs: object) -> StitchConfig:
    return StitchConfig(mode="scans", **kwargs)  # type: ignore[arg-type]


def test_scans_keep_the_inputs_pixel_size(tiles: list[Path]) -> None:
    _, report = Stitcher(_scans()).stitch(tiles)
    assert report.pixel_size.unit == "µm" and not report.pixel_size.reason
    assert report.pixel_size.size == pytest.approx((UM, UM), rel=0.005)


def test_a_reduced_panorama_has_larger_pixels(tiles: list[Path]) -> None:
    area = sum(1 for _ in OFFSETS) * CROP_W * CROP_H / 1e6
    _, report = Stitcher(_scans(compose_megapix=area / 4 / len(OFFSETS))).stitch(tiles)
    assert report.canvas is not None
    expected = UM / report.canvas.compose_scale
    assert report.canvas.compose_scale == pytest.approx(0.5, abs=0.01)
    assert report.pixel_size.size == pytest.approx((expected, expected), rel=0.005)


def test_inputs_without_a_pixel_size_give_none_and_no_reason(crops: list[np.ndarray]) -> None:
    _, report = Stitcher(_scans()).stitch(crops)
    assert report.pixel_size.size is None and report.pixel_size.reason == ""
    assert report.pixel_size.meta == ImageMeta()


def test_disagreeing_pixel_sizes_give_none_and_say_why(tmp_path: Path, crops: list[np.ndarray]) -> None:
    paths = [_write_ome(tmp_path / f"t{k}.ome.tif", c, UM * (1 + 0.2 * k)) for k, c in enumerate(crops)]
    _, report = Stitcher(_scans()).stitch(paths)
    assert report.pixel_size.size is None and "apart" in report.pixel_size.reason


def test_mixed_units_give_none(tmp_path: Path, crops: list[np.ndarray]) -> None:
    paths = [
        _write_ome(tmp_path / "a.ome.tif", crops[0]),
        _write_ome(tmp_path / "b.ome.tif", crops[1], 0.0005, "mm"),
    ]
    paths.append(_write_ome(tmp_path / "c.ome.tif", crops[2]))
    _, report = Stitcher(_scans()).stitch(paths)
    assert report.pixel_size.size is None and "units" in report.pixel_size.reason


def test_the_command_writes_it_to_an_ome_tiff_and_warns_when_a_png_drops_it(
    tmp_path: Path, tiles: list[Path]
) -> None:
    runner = CliRunner()
    out = tmp_path / "mosaic.ome.tif"
    done = runner.invoke(app, ["stitch", *map(str, tiles), "--mode", "scans", "-o", str(out)])
    assert done.exit_code == 0, done.output
    assert ome_pixel_size(out) == pytest.approx((UM, UM), rel=0.005)
    png = tmp_path / "mosaic.png"
    done = runner.invoke(app, ["stitch", *map(str, tiles), "--mode", "scans", "-o", str(png)])
    assert done.exit_code == 0 and png.is_file()
    assert "loses the pixel size" in done.output and ".ome.tif" in done.output
