"""Compositing (:mod:`stitch.compose`): 16-bit panoramas, inputs read again when composed, and
inputs above 10000 px a side."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from stitch_cases import CROP_H, CROP_W

from stitch import StitchConfig, Stitcher
from stitch.load import load


def test_16_bit_inputs_give_a_16_bit_panorama(source: np.ndarray, crops: list[np.ndarray]) -> None:
    """The crops as 16 bit: a 16-bit panorama, at least as close to the source as the 8-bit one."""
    config = StitchConfig(mode="scans")
    pano8, report8 = Stitcher(config).stitch(crops)
    pano16, report16 = Stitcher(config).stitch([c.astype(np.uint16) * np.uint16(257) for c in crops])
    assert pano16.dtype == np.uint16 and pano16.shape == pano8.shape
    assert report16.images_used == report8.images_used
    assert (pano16 % 257 != 0).mean() > 0.5  # values between the 8-bit levels: 16 bits are used
    # Where the source sits in the panorama (the same registration for both).
    truth = source[0 : CROP_H + 14, 0 : 300 + CROP_W]
    scores = cv2.matchTemplate(pano8, truth[4:-4, 4:-4], cv2.TM_CCOEFF_NORMED)
    _, best, _, (dx, dy) = cv2.minMaxLoc(scores)
    assert best > 0.9
    inner = np.s_[dy + 16 : dy + CROP_H - 24, dx + 16 : dx + 300 + CROP_W - 24]
    expected = truth[20 : CROP_H - 20, 20 : 300 + CROP_W - 20].astype(np.float64)
    error8 = np.abs(pano8[inner] - expected).mean()
    error16 = np.abs(pano16[inner] / 257.0 - expected).mean()
    assert error16 <= error8 + 0.05 and abs(pano16[inner] / 257.0 - pano8[inner]).mean() < 2.5


def test_mixed_depths_compose_at_16_bits(crops: list[np.ndarray]) -> None:
    pano, report = Stitcher(StitchConfig(mode="scans")).stitch(
        [crops[0].astype(np.uint16) * np.uint16(257), crops[1]]
    )
    assert report.status == "ok" and pano.dtype == np.uint16


def test_files_read_again_when_composed_give_the_same_panorama(
    tmp_path: Path, crops: list[np.ndarray]
) -> None:
    paths = []
    for k, crop in enumerate(crops):
        paths.append(tmp_path / f"crop{k}.png")
        cv2.imwrite(str(paths[-1]), crop)
    streamed = StitchConfig(mode="scans", keep_megapix=0)
    megapix = (0.6, 0.1, None)
    assert all(f is None for f in load(paths, None, None, megapix, 0).full)
    assert all(f is not None for f in load(paths, None, None, megapix, 100).full)
    assert all(f is not None for f in load(crops, None, None, megapix, 0).full)  # arrays: kept
    kept, _ = Stitcher(StitchConfig(mode="scans")).stitch(paths)
    again, _ = Stitcher(streamed).stitch(paths)
    assert np.array_equal(kept, again)


def texture(h: int, w: int) -> np.ndarray:
    """Deterministic blobs at three scales, grey as BGR."""
    rng = np.random.default_rng(0)
    out = np.zeros((h, w), np.float32)
    for cell in (97, 23, 6):
        small = rng.random((h // cell + 2, w // cell + 2)).astype(np.float32)
        out += cv2.resize(small, None, fx=cell, fy=cell, interpolation=cv2.INTER_CUBIC)[:h, :w] * cell**0.5
    out = (out - out.min()) * (255.0 / (out.max() - out.min()))
    return cv2.cvtColor(out.astype(np.uint8), cv2.COLOR_GRAY2BGR)


def test_inputs_above_10000_px_a_side() -> None:
    """Two 10400 x 900 scans overlapping by 400 rows: the known 10400 x 1400 mosaic."""
    source = texture(1400, 10400)
    top, bottom = source[:900], source[500:]
    pano, report = Stitcher(StitchConfig(mode="scans")).stitch([top, bottom])
    assert report.status == "ok" and report.reprojection_error_px < 1.5
    assert abs(pano.shape[0] - 1400) <= 3 and abs(pano.shape[1] - 10400) <= 3
    h, w = min(pano.shape[0], 1400) - 8, min(pano.shape[1], 10400) - 8
    core = cv2.cvtColor(source[4 : 4 + h, 4 : 4 + w], cv2.COLOR_BGR2GRAY)
    scores = cv2.matchTemplate(cv2.cvtColor(pano, cv2.COLOR_BGR2GRAY), core, cv2.TM_CCOEFF_NORMED)
    _, best, _, (dx, dy) = cv2.minMaxLoc(scores)
    assert best > 0.95 and abs(dx - 4) <= 3 and abs(dy - 4) <= 3
