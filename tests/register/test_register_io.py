"""Point files, the warped output's dtype and channels, and what a failed result writes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import KNOWN, make_moving

import register
from register.io import checkerboard, read_points, warp_moving, write_registration


def test_read_points(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("x,y,label\n1.5,2\n3,4.25,a\n")
    assert np.array_equal(read_points(p), [[1.5, 2.0], [3.0, 4.25]])
    (tmp_path / "empty.csv").write_text("x,y\n")
    assert read_points(tmp_path / "empty.csv").shape == (0, 2)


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
