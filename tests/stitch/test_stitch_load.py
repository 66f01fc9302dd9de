"""Loading (:mod:`stitch.load`): depths, channels, masks, scales, and inputs that cannot be stitched."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from stitch import Stitcher, StitchError, to_bgr8
from stitch.load import load, read_mask, scale_for, scales_for, to_bgr


def test_to_bgr_keeps_8_and_16_bits_and_converts_the_rest() -> None:
    grey16 = np.full((4, 5), 0x1234, np.uint16)
    assert to_bgr(grey16).shape == (4, 5, 3) and to_bgr(grey16).dtype == np.uint16
    # by the values' bit depth: 0x1234 needs 14 bits, so its top 8 of 14
    assert to_bgr8(grey16).tolist() == np.full((4, 5, 3), 0x1234 >> 6, np.uint8).tolist()
    full16 = np.full((4, 5), 0xF234, np.uint16)
    assert to_bgr8(full16).tolist() == np.full((4, 5, 3), 0xF2, np.uint8).tolist()
    bgra = np.zeros((2, 2, 4), np.uint8)
    bgra[..., 2] = 200
    assert to_bgr(bgra)[0, 0].tolist() == [0, 0, 200]
    unit = np.array([[0.0, 0.5, 1.0]] * 16)  # float in [0, 1]: 16 bits (the detector's range)
    assert to_bgr(unit)[0, :, 0].tolist() == [0, 32768, 65535]
    assert to_bgr8(unit)[0, :, 0].tolist() == [0, 128, 255]


def test_read_mask_takes_the_maximum_channel_and_checks_the_size() -> None:
    colour = np.zeros((3, 4, 3), np.uint8)
    colour[0, 0, 1] = 7
    colour[2, 3, 2] = 1
    mask = read_mask(colour, "m", (3, 4))
    assert mask.dtype == np.uint8 and sorted(zip(*np.nonzero(mask), strict=True)) == [(0, 0), (2, 3)]
    assert mask.max() == 255
    assert read_mask(np.eye(3, 4, dtype=bool), "m", (3, 4)).sum() == 3 * 255
    with pytest.raises(StitchError, match=r"m: cannot use its mask: its mask: shape \(3, 4\) does not match"):
        read_mask(colour, "m", (3, 5))


@pytest.mark.parametrize(
    ("mask", "says"),
    [
        (np.full((3, 4), "x"), "dtype <U1 is not a mask"),  # was numpy's UFuncTypeError
        (np.full((3, 4), np.nan), "NaN or infinite values"),  # was "covers nothing"
        (np.zeros((3, 4, 2), np.uint8), r"shape \(3, 4, 2\) does not match"),
    ],
    ids=["text", "nan", "2 channels"],
)
def test_read_mask_refuses_what_the_detector_refuses_with_its_message(mask: np.ndarray, says: str) -> None:
    with pytest.raises(StitchError, match=rf"m: cannot use its mask: its mask: {says}"):
        read_mask(mask, "m", (3, 4))


def test_scales_come_from_the_first_image() -> None:
    assert scale_for((1000, 2000), 0.5) == pytest.approx(0.5)
    assert scale_for((100, 200), 0.5) == 1.0 and scale_for((1000, 2000), None) == 1.0
    scales = scales_for((1000, 2000), 0.5, 0.02, None)
    assert (scales.work, scales.seam, scales.compose) == pytest.approx((0.5, 0.1, 1.0))


def test_load_makes_work_and_seam_images(crops: list[np.ndarray]) -> None:
    loaded = load(crops, None, None, (0.02, 0.005, None), 1)
    assert loaded.names == ("image1", "image2", "image3") and loaded.depth == np.uint8
    assert loaded.sizes == ((300, 260),) * 3 and loaded.scales.work == pytest.approx(np.sqrt(0.02e6 / 78000))
    assert all(abs(w.shape[0] * w.shape[1] - 20000) < 600 for w in loaded.work)
    assert all(abs(s.shape[0] * s.shape[1] - 5000) < 300 for s in loaded.seam)


@pytest.mark.parametrize("images", [[], ["only"]])
def test_fewer_than_two_images(images: list[str], crops: list[np.ndarray]) -> None:
    given = [crops[0] for _ in images]
    with pytest.raises(StitchError, match="at least two"):
        Stitcher().stitch(given, names=images)


def test_unreadable_and_empty_files(tmp_path: Path, crops: list[np.ndarray]) -> None:
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), crops[0])
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.jpg"
    junk.write_bytes(b"not an image at all")
    with pytest.raises(StitchError, match=r"empty\.png.*empty"):
        Stitcher().stitch([good, empty])
    with pytest.raises(StitchError, match=r"junk\.jpg"):
        Stitcher().stitch([good, junk])
    with pytest.raises(StitchError, match=r"missing\.png"):
        Stitcher().stitch([good, tmp_path / "missing.png"])


def test_mask_of_wrong_size(crops: list[np.ndarray]) -> None:
    with pytest.raises(StitchError, match="mask"):
        Stitcher().stitch(crops[:2], masks=[np.ones((10, 10), np.uint8), None])


@pytest.mark.parametrize(
    ("bad", "says"),
    [
        (np.full((64, 64), np.nan, np.float32), "4096 NaN or infinite values"),
        (np.zeros((64, 64), bool), "dtype bool is not supported"),
        (np.zeros((8, 8, 3), np.uint8), "8x8 px is smaller"),
        (np.zeros((64, 64, 2), np.uint8), "is not an image"),
    ],
)
def test_arrays_get_the_detectors_checks_before_any_work(
    crops: list[np.ndarray], bad: np.ndarray, says: str
) -> None:
    with pytest.raises(StitchError, match=rf"image2: .*{says}.*leave image2 out"):
        Stitcher().stitch([crops[0], bad])


def test_an_all_zero_mask_is_named_not_blamed_on_the_overlap(crops: list[np.ndarray]) -> None:
    with pytest.raises(StitchError, match=r"image2: its mask covers nothing"):
        Stitcher().stitch(crops, masks=[None, np.zeros(crops[1].shape[:2], np.uint8), None])


def test_a_tiff_the_windowed_reader_decodes_whole_is_decoded_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An oriented TIFF is decoded whole by infra.pyramid (to learn its size); load uses those pixels
    rather than decoding the file a second time."""
    import tifffile

    import infra.raster

    rng = np.random.default_rng(4)
    image = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    paths = [tmp_path / f"o{k}.tif" for k in range(2)]
    for p in paths:
        tifffile.imwrite(p, image[..., ::-1], photometric="rgb", extratags=[(274, 3, 1, 6, True)])
    expected = infra.raster.read_raster(paths[0]).pixels
    calls = []
    real = infra.raster.read_raster

    def counted(*args: object, **kwargs: object) -> object:
        calls.append(args[0])
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(infra.raster, "read_raster", counted)
    monkeypatch.setattr("stitch.load.read_raster", counted)
    loaded = load(paths, None, None, (0.6, 0.1, None), keep_megapix=100.0)
    assert sorted(map(str, calls)) == sorted(map(str, paths))  # once each
    assert loaded.full[0] is not None and loaded.full[0].shape == expected.shape == (80, 60, 3)
    np.testing.assert_array_equal(loaded.full[0], expected)
