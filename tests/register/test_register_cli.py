"""``ahfd register`` and ``ahfd register-batch`` through typer's runner."""

from __future__ import annotations

import json

import cv2
from register_cases import KNOWN, make_moving
from typer.testing import CliRunner

from cli import app

runner = CliRunner()


def test_register_writes_outputs_and_refuses_overwrite(tmp_path, camera):
    cv2.imwrite(str(tmp_path / "f.png"), camera)
    cv2.imwrite(str(tmp_path / "m.png"), make_moving(camera, KNOWN))
    args = [
        "register",
        str(tmp_path / "f.png"),
        str(tmp_path / "m.png"),
        "-o",
        str(tmp_path / "w.png"),
        "--transform",
        str(tmp_path / "t.json"),
        "--report",
        str(tmp_path / "r.json"),
        "--preview",
        str(tmp_path / "p.png"),
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "ok" in result.output
    assert json.loads((tmp_path / "t.json").read_text())["model"] in ("affine", "similarity", "homography")
    assert json.loads((tmp_path / "r.json").read_text())["status"] == "ok"
    assert cv2.imread(str(tmp_path / "w.png")).shape[:2] == camera.shape
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "--force" in again.output
    assert runner.invoke(app, [*args, "--force"]).exit_code == 0


def test_register_bad_input(tmp_path, camera):
    cv2.imwrite(str(tmp_path / "f.png"), camera)
    r = runner.invoke(app, ["register", str(tmp_path / "f.png"), str(tmp_path / "none.png")])
    assert r.exit_code == 2 and "none.png" in r.output
    r = runner.invoke(
        app,
        [
            "register",
            str(tmp_path / "f.png"),
            str(tmp_path / "f.png"),
            "--points-fixed",
            str(tmp_path / "p.csv"),
        ],
    )
    assert r.exit_code == 2 and "both" in r.output
    r = runner.invoke(
        app, ["register", str(tmp_path / "f.png"), str(tmp_path / "f.png"), "--model", "spline"]
    )
    assert r.exit_code == 2


def test_register_batch_cli(tmp_path, camera):
    cv2.imwrite(str(tmp_path / "f.png"), camera)
    cv2.imwrite(str(tmp_path / "m.png"), make_moving(camera, KNOWN))
    (tmp_path / "pairs.csv").write_text("name,kind,fixed,moving\np1,synthetic,f.png,m.png\n")
    r = runner.invoke(
        app, ["register-batch", str(tmp_path / "pairs.csv"), "--out", str(tmp_path / "out"), "--workers", "1"]
    )
    assert r.exit_code == 0, r.output
    assert "1 ok" in r.output and (tmp_path / "out/summary.md").is_file()
    r = runner.invoke(
        app, ["register-batch", str(tmp_path / "pairs.csv"), "--out", str(tmp_path / "out"), "--workers", "1"]
    )
    assert "(1 already done)" in r.output
    report = tmp_path / "out" / "p1" / "report.json"
    report.write_text(report.read_text().replace('"inliers"', '"inliers_before"', 1))  # marks the old one
    r = runner.invoke(
        app,
        [
            "register-batch",
            str(tmp_path / "pairs.csv"),
            "--out",
            str(tmp_path / "out"),
            "--workers",
            "1",
            "-f",
        ],
    )
    assert r.exit_code == 0, r.output
    assert "(0 already done)" in r.output and '"inliers_before"' not in report.read_text()


def test_register_refuses_a_suffix_that_loses_bits_before_any_work(tmp_path, camera):
    import numpy as np

    cv2.imwrite(str(tmp_path / "f.png"), camera)
    cv2.imwrite(str(tmp_path / "m16.png"), make_moving(camera, KNOWN).astype(np.uint16) * 257)
    r = runner.invoke(
        app, ["register", str(tmp_path / "f.png"), str(tmp_path / "m16.png"), "-o", str(tmp_path / "w.jpg")]
    )
    assert r.exit_code == 2 and "16-bit" in r.output and ".png" in r.output
    assert not (tmp_path / "w.jpg").exists()
    r = runner.invoke(
        app, ["register", str(tmp_path / "f.png"), str(tmp_path / "m16.png"), "-o", str(tmp_path / "w.png")]
    )
    assert r.exit_code == 0, r.output
    assert cv2.imread(str(tmp_path / "w.png"), cv2.IMREAD_UNCHANGED).dtype == np.uint16
