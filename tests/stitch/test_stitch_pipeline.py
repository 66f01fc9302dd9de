"""Known-answer and bad-input tests of :mod:`stitch.pipeline`."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data
from stitch_cases import CROP_H, CROP_W, OFFSETS

from stitch import StitchConfig, Stitcher, StitchError
from stitch.pipeline import crop_rectangle


@pytest.fixture(scope="module")
def scans(crops: list[np.ndarray]):
    config = StitchConfig(mode="scans", blend_strength=0.0)
    return Stitcher(config).stitch(crops, names=["a.png", "b.png", "c.png"])


def ncc(a: np.ndarray, b: np.ndarray) -> float:
    a = a.astype(np.float64).ravel() - a.mean()
    b = b.astype(np.float64).ravel() - b.mean()
    return float(a @ b / np.sqrt((a @ a) * (b @ b)))


def test_scans_reassembles_translated_crops(source: np.ndarray, scans) -> None:
    pano, report = scans
    x1 = max(x for x, _ in OFFSETS) + CROP_W
    y0, y1 = min(y for _, y in OFFSETS), max(y for _, y in OFFSETS) + CROP_H
    assert report.status == "ok" and report.images_used == ("a.png", "b.png", "c.png")
    assert abs(pano.shape[1] - x1) <= 3 and abs(pano.shape[0] - (y1 - y0)) <= 3
    assert report.reprojection_error_px < 1.0
    # The panorama's frame is the union of the crops up to a shift of a few pixels: find it.
    truth = source[y0:y1, 0:x1]
    h, w = min(pano.shape[0], truth.shape[0]) - 8, min(pano.shape[1], truth.shape[1]) - 8
    scores = cv2.matchTemplate(pano, truth[4 : 4 + h, 4 : 4 + w], cv2.TM_CCOEFF_NORMED)
    _, best, _, (dx, dy) = cv2.minMaxLoc(scores)
    assert best > 0.9 and abs(dx - 4) <= 3 and abs(dy - 4) <= 3
    # Each crop's content sits at its known offset in the panorama.
    for x, y in OFFSETS:
        px, py = x + dx - 4, y - y0 + dy - 4
        region = pano[py + 5 : py + CROP_H - 5, px + 5 : px + CROP_W - 5]
        assert ncc(region, source[y + 5 : y + CROP_H - 5, x + 5 : x + CROP_W - 5]) > 0.9


def test_report_fields(scans) -> None:
    _, report = scans
    assert report.size == scans[0].shape[:2]
    assert {p.images for p in report.pairs} == {("a.png", "b.png"), ("a.png", "c.png"), ("b.png", "c.png")}
    assert all(p.inliers <= p.matches for p in report.pairs)
    assert report.timings_s["total"] >= report.timings_s["features"] > 0
    assert report.to_dict()["images_dropped"] == []


def test_panorama_mode_on_samples() -> None:
    folder = Path(__file__).resolve().parents[2] / "samples" / "panorama"
    paths = sorted(folder.glob("panorama_*.png"))
    pano, report = Stitcher(StitchConfig(mode="panorama", crop=True)).stitch(paths)
    assert report.status == "ok" and len(report.images_used) == 3
    assert report.reprojection_error_px < 3.0
    assert pano.shape[1] > 500 and pano.shape[0] > 250
    assert (pano.max(axis=2) > 0).mean() > 0.97  # cropped: hardly any empty pixels


def test_range_width_limits_pairs(crops: list[np.ndarray]) -> None:
    _, report = Stitcher(StitchConfig(mode="scans", range_width=1)).stitch(crops)
    assert [p.images for p in report.pairs] == [("image1", "image2"), ("image2", "image3")]


def test_unrelated_image_is_dropped(crops: list[np.ndarray]) -> None:
    noise = np.random.default_rng(0).integers(0, 256, (CROP_H, CROP_W, 3), dtype=np.uint8)
    _, report = Stitcher(StitchConfig(mode="scans")).stitch([*crops[:2], noise], names=["a", "b", "noise"])
    assert report.status == "partial" and report.images_used == ("a", "b")
    assert [d.image for d in report.images_dropped] == ["noise"]


def test_duplicate_is_dropped(crops: list[np.ndarray]) -> None:
    _, report = Stitcher(StitchConfig(mode="scans")).stitch(
        [crops[0], crops[1], crops[1].copy()], names=["a", "b", "b2"]
    )
    assert report.images_used == ("a", "b")
    assert "duplicate of b" in report.images_dropped[0].reason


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


def test_no_overlap_names_images() -> None:
    astro = cv2.resize(skimage.data.astronaut(), (256, 256))
    rocket = cv2.resize(skimage.data.rocket(), (256, 256))
    with pytest.raises(StitchError, match=r"astro\.png, rocket\.png.*overlap"):
        Stitcher(StitchConfig(mode="scans")).stitch([astro, rocket], names=["astro.png", "rocket.png"])


def test_oversized_canvas_is_refused(crops: list[np.ndarray]) -> None:
    with pytest.raises(StitchError, match=r"image1, image2, image3.*would be"):
        Stitcher(StitchConfig(mode="scans", max_canvas_side=300)).stitch(crops)


def test_mask_of_wrong_size(crops: list[np.ndarray]) -> None:
    with pytest.raises(StitchError, match="mask"):
        Stitcher().stitch(crops[:2], masks=[np.ones((10, 10), np.uint8), None])


def test_invalid_config() -> None:
    with pytest.raises(ValueError, match="mode"):
        StitchConfig(mode="sphere")
    with pytest.raises(ValueError, match="work_megapix"):
        StitchConfig(work_megapix=0)


def test_crop_rectangle_is_inside_mask() -> None:
    mask = np.zeros((100, 200), np.uint8)
    cv2.fillConvexPoly(mask, np.array([[10, 20], [190, 5], [195, 90], [5, 95]], np.int32), 255)
    x, y, w, h = crop_rectangle(mask)
    assert (mask[y : y + h, x : x + w] == 255).all() and w * h > 0.7 * 180 * 70


def test_entropy_coverage_is_bench_metric_on_work_images(crops: list[np.ndarray], scans) -> None:
    """Known answer: the crops are their own work images (under 0.6 megapixel)."""
    import ahfd
    from ahfd.entropy import entropy_coverage

    _, report = scans
    config = StitchConfig()
    assert list(report.entropy_coverage) == ["a.png", "b.png", "c.png"]
    for crop, value in zip(crops, report.entropy_coverage.values(), strict=True):
        gray = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
        expected = entropy_coverage(gray, ahfd.extract(crop, config.features).xy, 32)
        assert value == pytest.approx(expected, abs=1e-4) and 0.5 < value <= 1.0
    assert report.to_dict()["entropy_coverage"] == report.entropy_coverage


def test_masks_restrict_features_and_coverage(crops: list[np.ndarray]) -> None:
    """A mask hiding all but the left 40 px of the middle crop: its coverage is taken inside
    the mask; hiding it all leaves the middle crop without features, so it is dropped."""
    left = np.zeros((CROP_H, CROP_W), np.uint8)
    left[:, :40] = 255
    config = StitchConfig(mode="scans")
    _, free = Stitcher(config).stitch(crops)
    _, masked = Stitcher(config).stitch(crops, masks=[None, left, None])
    with_mask = [p.matches for p in masked.pairs if "image2" in p.images]
    without = [p.matches for p in free.pairs if "image2" in p.images]
    assert all(m < n for m, n in zip(with_mask, without, strict=True))
    assert masked.entropy_coverage["image2"] > 0.5
    with pytest.raises(StitchError, match="overlap"):
        Stitcher(config).stitch(crops[:2], masks=[None, np.zeros((CROP_H, CROP_W), np.uint8)])


@pytest.mark.parametrize("seam_finder", ["dp_color", "voronoi"])
def test_other_seam_finders(crops: list[np.ndarray], seam_finder: str) -> None:
    """Every seam finder places every crop (voronoi used to crash OpenCV's binding)."""
    pano, report = Stitcher(StitchConfig(mode="scans", seam_finder=seam_finder)).stitch(crops)
    assert report.status == "ok" and abs(pano.shape[1] - 560) <= 3
