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


def run(files: dict[str, Path], out: Path, tiled: str) -> object:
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
    args += ["--points-moving", files["points_moving"], "--tiled", tiled]
    return CliRunner().invoke(app, [str(a) for a in args])


def test_tiled_reaches_the_truth_and_writes_a_pyramid(files: dict[str, Path], tmp_path: Path) -> None:
    done = run(files, tmp_path, "on")
    assert done.exit_code in (0, 1), done.output
    assert "tile by tile" in done.output
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["tiled"] and report["tre"]["median_px"] < 0.5
    with tifffile.TiffFile(tmp_path / "w.ome.tif") as tif:
        levels = tif.series[0].levels
        assert len(levels) >= 2 and levels[0].shape[:2] == SIZE
        assert levels[1].asarray().shape[:2] == ((SIZE[0] + 1) // 2, (SIZE[1] + 1) // 2)
    assert report["shift"]["unit"] == "µm"


def test_tiled_and_in_memory_agree(files: dict[str, Path], tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    tiled, whole = run(files, tmp_path / "a", "on"), run(files, tmp_path / "b", "off")
    assert tiled.exit_code in (0, 1) and whole.exit_code in (0, 1), (tiled.output, whole.output)
    a, b = (Transform.load(tmp_path / k / "t.json") for k in ("a", "b"))
    grid = np.stack(np.meshgrid(np.linspace(200, 1400, 7), np.linspace(200, 1000, 5)), -1).reshape(-1, 2)
    right = truth(grid, SIZE, AMPLITUDE)
    # both near the truth; the tiled one no worse than the in-memory one by more than 0.5 px
    err_a = np.linalg.norm(a.map_points(grid) - right, axis=1)
    err_b = np.linalg.norm(b.map_points(grid) - right, axis=1)
    assert np.median(err_a) < 0.5 and np.median(err_a) <= np.median(err_b) + 0.5


def test_what_needs_whole_images_is_refused_tile_by_tile(files: dict[str, Path], tmp_path: Path) -> None:
    args = ["register", files["fixed"], files["moving"], "--tiled", "on", "--preview", tmp_path / "p.png"]
    done = CliRunner().invoke(app, [str(a) for a in args])
    assert done.exit_code == 2 and "--preview" in done.output and "--tiled off" in done.output
