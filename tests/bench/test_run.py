"""The benchmark end to end: configuration, planning with bad inputs, execution, outputs, CLI."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data
import typer
from typer.testing import CliRunner

from bench import cli, report
from bench.run import DEFAULT_MANIFEST, BenchConfig, plan, run_bench

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def manifest(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A manifest with one good synthetic 'real' pair and one entry per kind of bad input."""
    root = tmp_path_factory.mktemp("pairs")
    gray = cv2.resize(skimage.data.camera(), (320, 320), interpolation=cv2.INTER_AREA)
    hom = np.array([[0.95, 0.12, 8.0], [-0.1, 0.97, 12.0], [2e-5, 1e-5, 1.0]])
    cv2.imwrite(str(root / "a.png"), gray)
    cv2.imwrite(str(root / "b.png"), cv2.warpPerspective(gray, hom, (320, 320)))
    (root / "truncated.png").write_bytes((root / "a.png").read_bytes()[:300])
    (root / "notes.png").write_text("not an image")
    good = {"name": "good", "kind": "test", "image1": "a.png", "image2": "b.png", "H_1to2": hom.tolist()}
    entries = [
        good,
        {**good, "name": "missing-file", "image2": "nowhere.png"},
        {**good, "name": "singular", "H_1to2": [[1, 0, 0], [2, 0, 0], [0, 0, 1]]},
        {**good, "name": "not-an-image", "image2": "notes.png"},
        {**good, "name": "truncated", "image2": "truncated.png"},
        {"name": "no-homography", "kind": "test", "image1": "a.png", "image2": "b.png"},
        {**good, "name": "good"},
    ]
    path = root / "pairs.json"
    path.write_text(json.dumps(entries))
    return path


def test_config_validates_and_normalises() -> None:
    c = BenchConfig(methods="ahfd, sift", manifest="x.json", sources=["camera"])  # type: ignore[arg-type]
    assert c.methods == ("ahfd", "sift") and c.manifest == Path("x.json") and c.sources == ("camera",)
    bad_fields = (
        {"workers": 0},
        {"ratio": 0.0},
        {"transforms": ("sv-99",)},
        {"protocols": ()},
        {"methods": ""},
    )
    for bad in bad_fields:
        with pytest.raises(ValueError, match="BenchConfig"):
            BenchConfig(**bad)  # type: ignore[arg-type]
    with pytest.raises(AttributeError):
        c.workers = 3  # type: ignore[misc]


def test_plan_names_every_bad_entry(manifest: Path) -> None:
    tasks, skipped = plan(BenchConfig(protocols=("real",), manifest=manifest))
    assert [t.name for t in tasks] == ["good", "truncated"]  # truncated passes the header check
    messages = "\n".join(s.message() for s in skipped)
    for name, why in (
        ("missing-file", "not found"),
        ("singular", "singular"),
        ("not-an-image", "not an image"),
        ("no-homography", "missing key"),
        ("good", "duplicate"),
    ):
        assert any(name in s.item and why in s.reason for s in skipped), (name, messages)


def test_missing_inputs_are_skipped_not_fatal(tmp_path: Path) -> None:
    tasks, skipped = plan(BenchConfig(manifest=tmp_path / "none.json", images=tmp_path / "no-dir"))
    assert tasks == () and len(skipped) == 2
    assert all("not run" in s.reason for s in skipped)
    tasks, skipped = plan(BenchConfig(protocols=("synthetic",), sources=("camera", "no_such_image")))
    assert len(tasks) == 7 and any("no_such_image" in s.item for s in skipped)


def test_quick_plan_takes_first_pair_of_each_kind_and_two_sources() -> None:
    if not DEFAULT_MANIFEST.is_file():
        pytest.skip("shared evaluation data is absent")
    tasks, skipped = plan(BenchConfig(quick=True))
    synthetic = [t for t in tasks if t.protocol == "synthetic"]
    real = [t for t in tasks if t.protocol == "real"]
    assert len(synthetic) == 14 and len({t.group for t in real}) == len(real) == 5
    assert not skipped


def test_real_pairs_in_process(manifest: Path) -> None:
    config = BenchConfig(protocols=("real",), manifest=manifest, methods=("sift", "bogus"), workers=1)
    result = run_bench(config)
    assert result.execution == "in-process" and result.cv_threads == 1
    assert [r.pair for r in result.rows] == ["good"]
    row = result.rows[0]
    assert row.metrics.corner_error < 1.0 and row.metrics.accuracy > 0.9 and row.descriptor_bytes == 512
    assert 0 < row.metrics.repeatability <= 1 and 0 < row.metrics.fmk <= 1
    assert any(s.item == "truncated" and "cannot build" in s.reason for s in result.skipped)
    assert any("bogus" in s.item and "unknown method" in s.reason for s in result.skipped)


def _check_outputs(out: Path, synthetic: bool, real: bool) -> dict:
    data = json.loads((out / "report.json").read_text())
    for name in ("report.md", "table_synthetic.md", "table_real.md"):
        assert (out / name).read_text().strip()
    for name in (
        "table_synthetic.csv",
        "table_synthetic_wide.csv",
        "table_synthetic_by_source.csv",
        "table_real.csv",
    ):
        with (out / name).open() as f:
            rows = list(csv.reader(f))
        assert rows and rows[0]
    figures = [f[0] for f in report.FIGURES] if synthetic else []
    figures += ["real_homography_accuracy.png"] if real else []
    for name in figures:
        assert (out / name).read_bytes()[:8] == PNG
    return data


def test_quick_bench_end_to_end(tmp_path: Path, manifest: Path) -> None:
    config = BenchConfig(
        quick=True,
        workers=1,
        sources=("astronaut",),
        transforms=("sv-30", "rot+45"),
        methods=("ahfd", "orb", "nope"),
        manifest=manifest,
    )
    seen: list[tuple[int, int]] = []
    result = run_bench(config, lambda done, total: seen.append((done, total)))
    assert seen[0] == (0, 3) and seen[-1] == (3, 3)
    assert {(r.pair, r.method) for r in result.rows} == {
        (p, m) for p in ("astronaut/sv-30", "astronaut/rot+45", "good") for m in ("ahfd", "orb")
    }
    out = tmp_path / "out"
    written = report.write_report(result, out)
    assert all(p.is_file() for p in written)
    data = _check_outputs(out, synthetic=True, real=True)
    assert len(data["rows"]) == 6 and data["run"]["pairs_at_once"] == 1
    assert {s["item"] for s in data["skipped"]} >= {"method nope"}
    assert "SV -30%" in (out / "table_synthetic.md").read_text()
    assert data["rows"][0]["metrics"]["repeatability"] <= 1.0
    with pytest.raises(FileExistsError, match="--force"):
        report.write_report(result, out)
    report.write_report(result, out, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary folder left behind


def test_dask_cluster_gives_the_in_process_results() -> None:
    config = BenchConfig(
        protocols=("synthetic",), sources=("camera",), transforms=("sv+30", "noise"), methods=("orb", "akaze")
    )
    local = run_bench(dataclasses.replace(config, workers=1))
    dask = run_bench(dataclasses.replace(config, workers=2))
    assert dask.execution.startswith("local Dask cluster") and dask.at_once == 2 and dask.cv_threads == 1
    assert [(r.pair, r.method) for r in dask.rows] == [(r.pair, r.method) for r in local.rows]
    assert [r.metrics for r in dask.rows] == [r.metrics for r in local.rows]


def test_cli_refuses_to_overwrite_and_runs(tmp_path: Path, manifest: Path) -> None:
    app = typer.Typer()
    app.command("bench")(cli.bench)
    app.command("other")(lambda: None)  # with two commands Typer keeps the "bench" name
    runner = CliRunner()
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("x")
    result = runner.invoke(app, ["bench", "--out", str(busy)])
    assert result.exit_code == 2 and "--force" in result.output
    images = tmp_path / "images"
    images.mkdir()
    cv2.imwrite(str(images / "cam.png"), cv2.resize(skimage.data.camera(), (256, 256)))
    out = tmp_path / "cli-out"
    args = ["bench", "--out", str(out), "--methods", "orb,unknown", "--workers", "1", "--quick"]
    result = runner.invoke(app, [*args, "--images", str(images), "--manifest", str(manifest)])
    assert result.exit_code == 0, result.output
    assert "unknown" in result.output and (out / "report.json").is_file()
    _check_outputs(out, synthetic=True, real=True)
