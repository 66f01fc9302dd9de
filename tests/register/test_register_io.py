"""Point files, the warped output's dtype and channels, and what a failed result writes."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, make_moving

import register
from register import RegisterConfig
from register.io import check_suffix, checkerboard, read_points, warp_moving, write_registration
from register.local import LocalFit
from register.local_models.tps import ThinPlateSpline


def test_read_points(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("x,y,label\n1.5,2\n3,4.25,a\n")
    assert np.array_equal(read_points(p), [[1.5, 2.0], [3.0, 4.25]])
    (tmp_path / "empty.csv").write_text("x,y\n")
    with pytest.raises(register.RegisterError, match="no points"):
        read_points(tmp_path / "empty.csv")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a,b\n1,2\n", "must name the columns x and y"),
        ("x,y\n1,z\n", "line 2"),
        ("x,y\n1,nan\n", "non-finite"),
    ],
)
def test_read_points_errors_name_the_file_and_line(tmp_path, text, message):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(register.RegisterError, match=message):
        read_points(p)
    with pytest.raises(register.RegisterError, match="not found"):
        read_points(tmp_path / "missing.csv")


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("channels", [0, 1, 3, 4])
def test_warp_keeps_dtype_and_channels(camera, dtype, channels):
    fixed = camera.astype(dtype)
    moving = make_moving(camera, KNOWN).astype(dtype)
    if channels:
        moving = np.repeat(moving[:, :, None], channels, axis=2)
    r = register.register(camera, make_moving(camera, KNOWN))
    out = warp_moving(moving, r)
    assert out.dtype == moving.dtype and out.shape[:2] == fixed.shape and out.ndim == moving.ndim
    if channels:
        assert out.shape[2] == channels


def test_failed_result_writes_report_but_no_image(tmp_path):
    flat = np.full((100, 120), 50, np.uint8)
    r = register.register(flat, flat)
    (tmp_path / "w.png").write_bytes(
        b"an earlier run's image"
    )  # replaced: it must not stand beside a failure
    write_registration(
        r,
        flat,
        flat,
        warped=tmp_path / "w.png",
        transform=tmp_path / "t.json",
        report=tmp_path / "r.json",
        preview=tmp_path / "p.png",
    )
    assert not (tmp_path / "w.png").exists() and not (tmp_path / "p.png").exists()
    assert json.loads((tmp_path / "r.json").read_text())["status"] == "failed"
    t = json.loads((tmp_path / "t.json").read_text())
    assert t["matrix"] == np.eye(3).tolist() and t["status"] == "failed"


def test_checkerboard_alternates(camera):
    board = checkerboard(camera, 255 - camera, tiles=4)
    assert np.array_equal(board[:128, :128], camera[:128, :128])
    assert np.array_equal(board[:128, 128:256], 255 - camera[:128, 128:256])


@pytest.mark.parametrize(
    ("dtype", "channels", "suffix", "ok"),
    [
        (np.uint8, 3, ".jpg", True),
        (np.uint16, 1, ".png", True),
        (np.uint16, 3, ".jpg", False),
        (np.float32, 1, ".tif", True),
        (np.float32, 1, ".png", False),
        (np.uint8, 4, ".jpg", False),
        (np.uint16, 4, ".tif", True),
    ],
)
def test_check_suffix_refuses_lossy_outputs(tmp_path, dtype, channels, suffix, ok):
    image = np.zeros((8, 8, channels) if channels > 1 else (8, 8), dtype)
    if ok:
        check_suffix(tmp_path / f"w{suffix}", image)
    else:
        with pytest.raises(register.RegisterError, match=f"w\\{suffix}"):
            check_suffix(tmp_path / f"w{suffix}", image)


def test_warped_pixels_match_the_truth_at_16_bits(camera):
    fixed16 = camera.astype(np.uint16) * 257
    moving16 = make_moving(fixed16, KNOWN)
    r = register.register(fixed16, moving16)
    out = warp_moving(moving16, r)
    inside = warp_moving(np.full_like(moving16, 65535), r) == 65535
    inside &= cv2.erode(inside.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    diff = np.abs(out.astype(np.int32) - fixed16.astype(np.int32))[inside]
    assert np.median(diff) < 3 * 257  # within 3 grey levels of the fixed image where both have content


def test_a_very_wide_image_is_warped_through_the_spline_in_tiles():
    rng = np.random.default_rng(6)
    wide = rng.integers(0, 255, (200, 40000), np.uint8)
    q = np.c_[rng.uniform(0, 40000, 300), rng.uniform(0, 200, 300)]
    shift = np.tile([3.0, 0.0], (300, 1))
    warp = ThinPlateSpline.fit(np.eye(3), q, shift, 1.0, 400.0, None)
    fit = LocalFit(warp, "test", correspondences=300)
    result = register.register(wide[:, :512], wide[:, :512], RegisterConfig(local="off"))
    result = dataclasses.replace(result, matrix=np.eye(3), fixed_size=(200, 40000), local=fit)
    out = warp_moving(wide, result)
    assert out.shape == wide.shape
    np.testing.assert_array_equal(out[:, 100:-100], wide[:, 97:-103])  # moved 3 px right
