"""The tiled compositing path (``stitch.tiled``, ``Stitcher.stitch_to``) against the in-memory one."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
import tifffile
from stitch_cases import CROP_H, CROP_W, OFFSETS
from typer.testing import CliRunner

import cli
import stitch.tiled
import stitch.warp
from stitch import StitchConfig, Stitcher, StitchError
from stitch.load import ImageInput

#: Small blocks, so that the crops' panorama (about 560 x 313 px) is many blocks.
BLOCK = 64


def tiled_panorama(path: Path) -> np.ndarray:
    """A written panorama as BGR (the TIFF holds RGB), with its levels' shapes checked."""
    with tifffile.TiffFile(path) as tif:
        levels = tif.series[0].levels
        pixels = levels[0].asarray()
        assert all(lv.shape[0] <= pixels.shape[0] for lv in levels)
    return pixels[..., [2, 1, 0, *range(3, pixels.shape[2])]]


def differences(
    crops: Sequence[ImageInput], tmp_path: Path, config: StitchConfig, block: int = BLOCK
) -> tuple[np.ndarray, np.ndarray]:
    """The in-memory panorama and the absolute difference of the tiled one from it."""
    ref, _ = Stitcher(config).stitch(crops)
    out = tmp_path / "pano.tif"
    report = Stitcher(config.replace(tiled="on", tile_size=block)).stitch_to(out, crops)
    got = tiled_panorama(out)
    assert got.shape == ref.shape and report.size == ref.shape[:2] and report.output == str(out)
    return ref, np.abs(got.astype(np.int32) - ref.astype(np.int32))


@pytest.mark.parametrize("mode", ["scans", "panorama"])
@pytest.mark.parametrize("blender", ["feather", "multiband", "none"])
def test_tiled_equals_in_memory(crops: list[np.ndarray], tmp_path: Path, mode: str, blender: str) -> None:
    # Measured: feather and none 0 levels off; multiband at most 2, 0.005 on average.
    _, diff = differences(crops, tmp_path, StitchConfig(mode=mode, blender=blender))
    assert diff.max() <= (0 if blender != "multiband" else 3)
    assert diff.mean() < 0.05


@pytest.mark.parametrize("mode", ["scans", "panorama"])
def test_tiled_large_image_paths(
    crops: list[np.ndarray], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mode: str
) -> None:
    """As for images of a megapixel or more: scans through the inverse affine of each block,
    panoramas through the warper's maps of each block (in memory: coarse maps, within 0.002 px)."""
    monkeypatch.setattr(stitch.warp, "COARSE_MAPS_MIN_PIXELS", 1000)
    monkeypatch.setattr(stitch.tiled, "COARSE_MAPS_MIN_PIXELS", 1000)
    for blender in ("feather", "multiband"):
        _, diff = differences(crops, tmp_path, StitchConfig(mode=mode, blender=blender))
        # Measured: at most 1 level off but on 5 of 520,000 values (panorama, feather: 5 levels,
        # where the in-memory maps' interpolation moves a mask edge by a pixel).
        assert np.count_nonzero(diff > 2) <= 20
        assert diff.mean() < 0.05


def test_block_borders_do_not_show(crops: list[np.ndarray], tmp_path: Path) -> None:
    """Blocks of 64 and 96 px (borders in other places) agree within 2 levels everywhere."""
    config = StitchConfig(mode="scans", tiled="on")
    a, b = tmp_path / "a.tif", tmp_path / "b.tif"
    Stitcher(config.replace(tile_size=64)).stitch_to(a, crops)
    Stitcher(config.replace(tile_size=96)).stitch_to(b, crops)
    diff = np.abs(tiled_panorama(a).astype(np.int32) - tiled_panorama(b).astype(np.int32))
    assert diff.max() <= 2


@pytest.mark.parametrize("suffix", [".tif", ".png"])
def test_files_read_again_by_windows(crops: list[np.ndarray], tmp_path: Path, suffix: str) -> None:
    """Files not kept at load time are read window by window (TIFF) or decoded again (PNG)."""
    import cv2

    paths = []
    for k, c in enumerate(crops):
        paths.append(tmp_path / f"crop{k}{suffix}")
        if suffix == ".tif":
            tifffile.imwrite(paths[-1], c[..., ::-1], tile=(64, 64), photometric="rgb")
        else:
            cv2.imwrite(str(paths[-1]), c)
    _, diff = differences(paths, tmp_path, StitchConfig(mode="scans", keep_megapix=0))
    assert diff.max() <= 3 and diff.mean() < 0.05


def test_sixteen_bit_and_claims(crops: list[np.ndarray], tmp_path: Path) -> None:
    deep = [c.astype(np.uint16) * np.uint16(257) for c in crops]
    ref, diff = differences(deep, tmp_path, StitchConfig(mode="scans", blender="feather"))
    assert ref.dtype == np.uint16 and diff.max() <= 2


def test_canvas_limit_no_longer_refuses_in_auto_mode(crops: list[np.ndarray], tmp_path: Path) -> None:
    config = StitchConfig(mode="scans", max_canvas_megapix=0.05, tile_size=128)
    with pytest.raises(StitchError, match="stitch_to"):
        Stitcher(config).stitch(crops)
    with pytest.raises(StitchError, match="would be"):  # as before with tiled off
        Stitcher(config.replace(tiled="off")).stitch(crops)
    out = tmp_path / "pano.ome.tif"
    report = Stitcher(config).stitch_to(out, crops)
    ref, _ = Stitcher(StitchConfig(mode="scans")).stitch(crops)
    got = tiled_panorama(out)
    assert got.shape == ref.shape and report.size == ref.shape[:2]
    assert np.abs(got.astype(np.int32) - ref.astype(np.int32)).max() <= 3


def test_stitch_to_in_memory_writes_the_panorama(crops: list[np.ndarray], tmp_path: Path) -> None:
    import cv2

    out = tmp_path / "pano.png"
    report = Stitcher(StitchConfig(mode="scans")).stitch_to(out, crops)
    ref, _ = Stitcher(StitchConfig(mode="scans")).stitch(crops)
    assert report.output == str(out)
    np.testing.assert_array_equal(cv2.imread(str(out)), ref)


def test_tiled_refusals(crops: list[np.ndarray], tmp_path: Path) -> None:
    on = StitchConfig(mode="scans", tiled="on")
    with pytest.raises(StitchError, match="stitch_to"):
        Stitcher(on).stitch(crops)
    with pytest.raises(StitchError, match=r"-o NAME\.tif"):
        Stitcher(on).stitch_to(tmp_path / "pano.png", crops)
    with pytest.raises(StitchError, match="omit --crop"):
        Stitcher(on.replace(crop=True)).stitch_to(tmp_path / "pano.tif", crops)
    with pytest.raises(StitchError, match="--compose-megapix"):
        Stitcher(on.replace(compose_megapix=0.02)).stitch_to(tmp_path / "pano.tif", crops)
    assert not list(tmp_path.iterdir())


def test_cli_tiled_option(crops: list[np.ndarray], tmp_path: Path) -> None:
    import cv2

    for k, c in enumerate(crops):
        cv2.imwrite(str(tmp_path / f"crop{k}.png"), c)
    out = tmp_path / "pano.tif"
    args = ["stitch", *(str(tmp_path / f"crop{k}.png") for k in range(len(crops)))]
    result = CliRunner().invoke(cli.app, [*args, "-o", str(out), "--mode", "scans", "--tiled", "on"])
    assert result.exit_code == 0, result.output
    ref, _ = Stitcher(StitchConfig(mode="scans")).stitch(crops)
    assert tiled_panorama(out).shape == ref.shape
    result = CliRunner().invoke(cli.app, [*args, "-o", str(tmp_path / "x.png"), "--tiled", "on"])
    assert result.exit_code == 2 and "NAME.tif" in result.output


def test_large_tiff_inputs_are_read_from_their_levels_never_whole(
    crops: list[np.ndarray], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Inputs over ``WHOLE_INPUT_PIXELS`` (here: all) load from the pyramid level the work and seam
    scales need (level 1 at these scales) and compose from windows of level 0: the panorama is
    the one from inputs decoded whole."""
    import cv2

    import stitch.load
    from tests.infra.rasters import make_ome_pyramid

    big = [cv2.resize(c, None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC) for c in crops]
    paths = [make_ome_pyramid(tmp_path / f"crop{k}.ome.tif", c) for k, c in enumerate(big)]
    config = StitchConfig(mode="scans", tiled="on", tile_size=256, work_megapix=0.15, seam_megapix=0.05)
    whole = Stitcher(config).stitch_to(tmp_path / "whole.tif", paths)
    levels_read: list[tuple[int, object]] = []

    def spying_open(path: Path) -> object:
        pyramid = open_pyramid(path)
        read = pyramid.read

        def spy(level: int = 0, window: tuple[int, int, int, int] | None = None) -> np.ndarray:
            levels_read.append((level, window))
            return read(level, window)

        pyramid.read = spy  # type: ignore[method-assign]
        return pyramid

    from infra.pyramid import open_pyramid

    monkeypatch.setattr(stitch.load, "WHOLE_INPUT_PIXELS", 1000)
    monkeypatch.setattr(stitch.load, "open_pyramid", spying_open)

    def no_whole_read(*args: object, **kwargs: object) -> None:
        raise AssertionError("an input was decoded whole")

    monkeypatch.setattr(stitch.load, "read_raster", no_whole_read)
    by_levels = Stitcher(config).stitch_to(tmp_path / "levels.tif", paths)
    assert sorted({level for level, _ in levels_read}) == [1]  # loaded from level 1, whole
    assert by_levels.status == whole.status == "ok"
    # the work images differ a little (INTER_AREA from level 1, not from level 0): both
    # panoramas are as near the truth, three times the crops' union
    truth = np.array([3 * (max(y for _, y in OFFSETS) + CROP_H), 3 * (max(x for x, _ in OFFSETS) + CROP_W)])
    print(f"panorama {by_levels.size} from levels, {whole.size} read whole; truth {tuple(truth)}")
    for report in (by_levels, whole):
        assert np.all(np.abs(np.array(report.size) - truth) <= 0.01 * truth)
    assert tiled_panorama(tmp_path / "levels.tif").shape[:2] == by_levels.size
