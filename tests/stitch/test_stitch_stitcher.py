"""The whole stitcher (:mod:`stitch.stitcher`): known answers on translated crops and the samples."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from stitch_cases import CROP_H, CROP_W, OFFSETS

import stitch
from stitch import StitchConfig, Stitcher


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


def test_stitch_is_the_stitchers_shorthand(crops: list[np.ndarray], scans) -> None:
    pano, report = stitch.stitch(
        crops, StitchConfig(mode="scans", blend_strength=0.0), names=["a.png", "b.png", "c.png"]
    )
    assert np.array_equal(pano, scans[0]) and report.images_used == scans[1].images_used
    assert report.reprojection_error_px == pytest.approx(scans[1].reprojection_error_px, abs=1e-3)


def test_transparent_pixels_are_left_out_and_the_panorama_carries_alpha(crops: list[np.ndarray]) -> None:
    """The last crop's right 30 columns (where no other image reaches) are transparent and white."""
    last = cv2.cvtColor(crops[2], cv2.COLOR_BGR2BGRA)
    last[:, -30:] = (255, 255, 255, 0)
    white = lambda image: int(np.all(image[..., :3] >= 250, axis=-1).sum())  # noqa: E731
    assert white(np.stack(crops)) < 200  # the source has almost no pure white
    panorama, report = Stitcher(StitchConfig(mode="scans")).stitch([crops[0], crops[1], last])
    shown = panorama[panorama[:, :, 3] > 0] if panorama.shape[2] == 4 else panorama.reshape(-1, 3)
    assert report.status == "ok" and white(shown) < 300  # 9,000 when the alpha was dropped
    assert panorama.shape[2] == 4
    assert (panorama[:, :, 3] == 0).any() and set(np.unique(panorama[:, :, 3])) <= {0, 255}
    opaque, _ = Stitcher(StitchConfig(mode="scans")).stitch(crops)
    assert opaque.shape[2] == 3  # no alpha without transparent inputs


def test_float_inputs_are_scaled_as_the_detector_does_and_the_report_says_so(crops: list[np.ndarray]) -> None:
    """Values in [0, 1000] were clipped to white (only [0, 1] was expected); now 16 bits, with a warning."""
    floats = [c.astype(np.float32) * (1000.0 / 255.0) for c in crops]
    panorama, report = Stitcher(StitchConfig(mode="scans")).stitch(floats)
    assert report.status == "ok" and panorama.dtype == np.uint16
    inside = panorama[panorama.max(axis=2) > 0]
    assert np.median(inside) < 50000  # not saturated
    plain, _ = Stitcher(StitchConfig(mode="scans")).stitch(crops)
    assert panorama.shape == plain.shape
    both = (panorama.max(axis=2) > 0) & (plain.max(axis=2) > 0)
    assert np.corrcoef(panorama[both].ravel(), plain[both].ravel())[0, 1] > 0.98
    assert len(report.warnings) == 3 and "float32" in report.warnings[0] and "16-bit" in report.warnings[0]
