"""The benchmark end to end: execution in-process and on Dask, outputs, the command."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import pytest

from bench import figures, report
from bench.config import BenchConfig
from bench.run import run_bench

PNG = b"\x89PNG\r\n\x1a\n"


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
    names = [f.file for f in figures.FIGURES] if synthetic else []
    names += [figures.CURVE_FIGURE] if real else []
    for name in names:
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
