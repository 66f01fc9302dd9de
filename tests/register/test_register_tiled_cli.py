"""``ahfd register --tiled``: coarse to fine on pyramids, the output written tile by tile (small images).

Checked against the truth of the synthetic pair and against the in-memory command on the same pair.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import tifffile
from pyramid_cases import fixed_image, moving_image, truth
from typer.testing import CliRunner

from cli import app
from register.transform import Transform

SIZE = (1200, 1600)
AMPLITUDE = 2.0


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("tiled")
    fixed = fixed_image(SIZE)
    moving = moving_image(fixed, AMPLITUDE)
    meta = {"PhysicalSizeX": 0.5, "PhysicalSizeY": 0.5, "PhysicalSizeXUnit": "µm", "PhysicalSizeYUnit": "µm"}
    paths = {"fixed": folder / "f.ome.tif", "moving": folder / "m.ome.tif"}
    tifffile.imwrite(paths["fixed"], fixed, metadata=meta, tile=(256, 256))
    tifffile.imwrite(paths["moving"], moving, metadata=meta, tile=(256, 256))
    rng = np.random.default_rng(5)
    xy_m = rng.uniform([100, 100], [SIZE[1] - 100, SIZE[0] - 100], (200, 2))
    for key, xy in (("points_moving", xy_m), ("points_fixed", truth(xy_m, SIZE, AMPLITUDE))):
        paths[key] = folder / f"{key}.csv"
        with paths[key].open("w", newline="") as fh:
            csv.writer(fh).writerows([["x", "y"], *xy.tolist()])
    return paths


def run(files: dict[str, Path], out: Path, tiled: str, *extra: str) -> object:
    args = [
        "register",
        files["fixed"],
        files["moving"],
        "-o",
        out / "w.ome.tif",
        "--transform",
        out / "t.json",
    ]
    args += ["--report", out / "r.json", "--points-fixed", files["points_fixed"]]
    args += ["--points-moving", files["points_moving"], "--tiled", tiled, *extra]
    return CliRunner().invoke(app, [str(a) for a in args])


def test_tiled_reaches_the_truth_and_writes_a_pyramid(files: dict[str, Path], tmp_path: Path) -> None:
    done = run(files, tmp_path, "on")
    assert done.exit_code in (0, 1), done.output
    summary = next(line for line in done.output.splitlines() if "tile by tile" in line)
    assert not summary.rstrip().endswith(",") and ("round 1:" in summary or "no patch rounds" in summary)
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["tiled"] and report["tre"]["median_px"] < 0.5
    with tifffile.TiffFile(tmp_path / "w.ome.tif") as tif:
        levels = tif.series[0].levels
        assert len(levels) >= 2 and levels[0].shape[:2] == SIZE
        assert levels[1].asarray().shape[:2] == ((SIZE[0] + 1) // 2, (SIZE[1] + 1) // 2)
    assert report["shift"]["unit"] == "µm"


def test_tiled_on_a_local_cluster_equals_in_memory(files: dict[str, Path], tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    tiled = run(files, tmp_path / "a", "on", "--workers", "2")
    whole = run(files, tmp_path / "b", "off")
    assert tiled.exit_code in (0, 1) and whole.exit_code in (0, 1), (tiled.output, whole.output)
    a, b = (Transform.load(tmp_path / k / "t.json") for k in ("a", "b"))
    grid = np.stack(np.meshgrid(np.linspace(0, 1599, 17), np.linspace(0, 1199, 13)), -1).reshape(-1, 2)
    assert np.abs(a.map_points(grid) - b.map_points(grid)).max() <= 0.01
    pixels = [tifffile.imread(tmp_path / k / "w.ome.tif").astype(np.int16) for k in ("a", "b")]
    assert pixels[0].shape == pixels[1].shape == SIZE
    assert np.abs(pixels[0] - pixels[1]).max() <= 1
    # and the transform is right: the pair's truth within a tenth of a pixel at the median
    right = truth(grid, SIZE, AMPLITUDE)
    inner = (grid[:, 0] > 100) & (grid[:, 0] < 1500) & (grid[:, 1] > 100) & (grid[:, 1] < 1100)
    assert np.median(np.linalg.norm(a.map_points(grid) - right, axis=1)[inner]) < 0.1


def test_cluster_options_need_the_tiled_path(files: dict[str, Path], tmp_path: Path) -> None:
    for extra in (["--workers", "2"], ["--scheduler", "tcp://127.0.0.1:1"]):
        done = run(files, tmp_path, "off", *extra)
        assert done.exit_code == 2 and extra[0] in done.output and "--tiled on" in done.output
        assert not list(tmp_path.iterdir())


def test_what_needs_whole_images_is_refused_tile_by_tile(files: dict[str, Path], tmp_path: Path) -> None:
    args = ["register", files["fixed"], files["moving"], "--tiled", "on", "--preview", tmp_path / "p.png"]
    done = CliRunner().invoke(app, [str(a) for a in args])
    assert done.exit_code == 2 and "--preview" in done.output and "--tiled off" in done.output


def test_a_disk_too_small_is_refused_before_the_work(
    files: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from collections import namedtuple

    from cli.commands import register_tiled
    from infra import tiled_writer

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(tiled_writer.shutil, "disk_usage", lambda _: usage(10**9, 10**9 - 10**5, 10**5))

    def no_work(*args: object, **kwargs: object) -> None:
        raise AssertionError("registered although the output cannot be written")

    monkeypatch.setattr(register_tiled, "register_pyramid", no_work)
    done = run(files, tmp_path, "on")
    assert done.exit_code == 2, done.output
    assert "w.ome.tif" in done.output and "free some space or write it elsewhere" in done.output
    assert not list(tmp_path.iterdir())
