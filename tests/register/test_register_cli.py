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


# ------------------------------------------------------------------ refusals name what was typed


def _pair_here(tmp_path, monkeypatch, camera):
    """f.png and m.png in tmp_path, which becomes the working folder (names typed relative)."""
    monkeypatch.chdir(tmp_path)
    cv2.imwrite("f.png", camera)
    cv2.imwrite("m.png", make_moving(camera, KNOWN))


def test_a_mask_of_another_size_names_the_option_and_the_file(tmp_path, monkeypatch, camera):
    import numpy as np

    _pair_here(tmp_path, monkeypatch, camera)
    (tmp_path / "masks").mkdir()
    cv2.imwrite("masks/small.png", np.full((100, 120), 255, np.uint8))
    cv2.imwrite("masks/empty.png", np.zeros(camera.shape, np.uint8))
    r = runner.invoke(app, ["register", "f.png", "m.png", "--moving-mask", "masks/small.png"])
    said = "ahfd: error: --moving-mask masks/small.png: 120x100 px, but the image it masks, m.png, is"
    assert r.exit_code == 2 and r.stderr.startswith(said), r.stderr
    r = runner.invoke(app, ["register", "f.png", "m.png", "--fixed-mask", "masks/empty.png"])
    assert r.exit_code == 2 and r.stderr.startswith(
        "ahfd: error: --fixed-mask masks/empty.png: covers nothing"
    )


def test_point_files_of_different_lengths_are_both_named(tmp_path, monkeypatch, camera):
    _pair_here(tmp_path, monkeypatch, camera)
    (tmp_path / "pf.csv").write_text("x,y\n1,2\n3,4\n5,6\n", encoding="utf-8")
    (tmp_path / "pm.csv").write_text("x,y\n1,2\n3,4\n", encoding="utf-8")
    r = runner.invoke(
        app, ["register", "f.png", "m.png", "--points-fixed", "pf.csv", "--points-moving", "pm.csv"]
    )
    said = "ahfd: error: --points-fixed pf.csv: 3 points, but --points-moving pm.csv has 2; row i of both"
    assert r.exit_code == 2 and r.stderr.startswith(said), r.stderr


def test_what_tiles_cannot_do_says_why_the_pair_is_tiled(tmp_path, monkeypatch, camera):
    import cli.commands.register as command

    _pair_here(tmp_path, monkeypatch, camera)
    r = runner.invoke(app, ["register", "f.png", "m.png", "--tiled", "on", "--preview", "p.png"])
    said = (
        "ahfd: error: --preview: not available tile by tile (--tiled on); leave it out, or give --tiled off"
    )
    assert r.exit_code == 2 and r.stderr.startswith(said) and "MP" not in r.stderr, r.stderr
    monkeypatch.setattr(command, "needs_tiles", lambda fixed, moving, tiled: True)  # as over 100 MP
    r = runner.invoke(app, ["register", "f.png", "m.png", "--preview", "p.png", "--level", "1"])
    said = "ahfd: error: --preview, --level: not available tile by tile (an image exceeds 100 MP); leave them"
    assert r.exit_code == 2 and r.stderr.startswith(said), r.stderr
    assert not (tmp_path / "p.png").exists()


def test_a_channel_out_of_range_says_to_leave_channel_out(tmp_path, monkeypatch, camera, astronaut_bgr):
    import pytest

    import register
    from ahfd.errors import InvalidParameterError

    monkeypatch.chdir(tmp_path)
    cv2.imwrite("f.png", astronaut_bgr)
    cv2.imwrite("m.png", astronaut_bgr[:, ::-1])
    for channel in ("5", "3"):  # beyond any image's channels; beyond these BGR images' three
        r = runner.invoke(app, ["register", "f.png", "m.png", "--channel", channel])
        assert r.exit_code == 2 and "leave --channel out for luminance" in r.stderr, r.stderr
        assert f"--channel {channel}" in r.stderr and "None" not in r.stderr, r.stderr
    with pytest.raises(InvalidParameterError, match=r"channel=5 .* leave RegisterConfig.channel out"):
        register.RegisterConfig(channel=5)
