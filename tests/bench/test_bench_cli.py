"""``ahfd bench --quick`` end to end, through the project's CLI."""

import json
from pathlib import Path

import cv2
import skimage.data
from typer.testing import CliRunner

import ahfd
import cli
from bench.methods import METHODS
from infra.output import SCHEMA_VERSION

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "homography" / "pairs.json"


def test_quick_bench_writes_every_output(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    # The smoke run as a user types it (every method), in-process so the test needs no cluster.
    args = ["bench", "--quick", "--workers", "1", "--out", str(out)]
    if DATA.exists():
        args += ["--manifest", str(DATA)]
    result = CliRunner().invoke(cli.app, args)
    assert result.exit_code == 0, result.output
    for name in (
        "report.md",
        "report.json",
        "table_synthetic.md",
        "table_synthetic.csv",
        "fig7_keypoints.png",
    ):
        assert (out / name).stat().st_size > 0, name
    document = json.loads((out / "report.json").read_text())
    assert document["ahfd_version"] == ahfd.__version__ and document["schema_version"] == SCHEMA_VERSION
    rows = document["rows"]
    methods = {r["method"] for r in rows}
    assert methods == set(METHODS)
    assert all(r["metrics"]["keypoints1"] > 0 for r in rows)
    if DATA.exists():
        assert (out / "table_real.md").exists()
        assert any(r["protocol"] == "real" for r in rows)


def test_bench_refuses_to_overwrite_a_report_without_force(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    out.mkdir()
    (out / "report.md").write_text("earlier run")
    result = CliRunner().invoke(cli.app, ["bench", "--quick", "--workers", "1", "--out", str(out)])
    assert result.exit_code == 2
    assert (out / "report.md").read_text() == "earlier run"


def test_unknown_methods_are_a_warning_and_the_bar_stays_off_stdout(tmp_path: Path) -> None:
    images = tmp_path / "images"
    images.mkdir()
    cv2.imwrite(str(images / "cam.png"), cv2.resize(skimage.data.camera(), (256, 256)))
    out = tmp_path / "out"
    args = ["bench", "-o", str(out), "--methods", "orb,unknown", "--workers", "1", "--quick"]
    result = CliRunner().invoke(cli.app, [*args, "--images", str(images)])
    assert result.exit_code == 0, result.output
    assert "ahfd: warning: unknown method 'unknown' skipped" in result.stderr
    assert result.stdout.count("\n") == 1 and result.stdout.startswith(
        f"{len(json.loads((out / 'report.json').read_text())['rows'])} method-pair results"
    )
