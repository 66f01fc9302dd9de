"""``--rerun`` on every command: recordings that hold what the command reported, clear errors, warnings."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

import cli
from cli import prestart
from cli.commands.demo import SAMPLES
from infra import rerun_observer
from infra.rerun_observer import recording_contents

PAIR = SAMPLES / "pair"
IMAGE1, IMAGE2 = PAIR / "image1.png", PAIR / "image2.png"
DOCS = Path(__file__).resolve().parents[2] / "docs" / "rerun.md"
RERUN = Path(sys.executable).parent / "rerun"

runner = CliRunner()


def invoke(*args: Any) -> Any:
    return runner.invoke(cli.app, [str(a) for a in args])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def documented(**names: str) -> dict[str, str]:
    """``{entity: archetype}`` from the tables of docs/rerun.md, placeholders filled in."""
    rows = re.findall(r"^\| `([a-z_{}/0-9]+)` \| `(\w+)`", DOCS.read_text(encoding="utf-8"), re.M)
    found = {}
    for entity, archetype in rows:
        for key, value in names.items():
            entity = entity.replace(f"{{{key}}}", value)
        found[entity] = archetype
    return found


def same_entities(contents: dict[str, dict[str, int]], expected: dict[str, str]) -> bool:
    """The recording holds exactly the expected entities, each with its documented archetype."""
    return set(contents) == set(expected) and all(expected[e] in contents[e] for e in expected)


@pytest.fixture(scope="module")
def match_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, dict[str, Any], Path]:
    folder = tmp_path_factory.mktemp("match")
    rrd, out = folder / "match.rrd", folder / "match.json"
    result = invoke("match", IMAGE1, IMAGE2, "-o", out, "--rerun", f"save:{rrd}")
    return result, json.loads(out.read_text()), rrd


def scoped(expected: dict[str, str], *prefixes: str) -> dict[str, str]:
    """The entities of ``expected`` under one of ``prefixes``."""
    return {e: a for e, a in expected.items() if e.startswith(prefixes)}


def test_every_command_offers_rerun() -> None:
    for command in ("demo", "detect", "match", "stitch", "bench", "register", "register-batch"):
        result = invoke(command, "--help")
        text = re.sub(r"\s+", " ", re.sub(r"[│╭╮╰╯─]", " ", result.output))
        assert result.exit_code == 0 and "--rerun" in text and "save:PATH.rrd" in text, command


def test_detect_records_the_documented_entities_with_its_counts(tmp_path: Path) -> None:
    rrd, out = tmp_path / "runs" / "detect.rrd", tmp_path / "kp.json"
    result = invoke("detect", IMAGE1, "-o", out, "--rerun", f"save:{rrd}")
    assert result.exit_code == 0, result.output
    assert f"wrote {rrd}" in result.stdout
    doc = json.loads(out.read_text())
    contents = recording_contents(rrd)
    expected = {e: a for e, a in documented(image="image").items() if e.startswith("detect/")}
    assert same_entities(contents, expected), sorted(contents)
    assert contents["detect/image/keypoints/corner"]["Points2D"] == doc["counts"]["corner"]
    assert contents["detect/image/keypoints/blob"]["Points2D"] == doc["counts"]["blob"]
    assert contents["detect/image/entropy/selected"]["Boxes2D"] == doc["adaptive"]["blocks_selected"]


def test_match_records_both_images_and_the_pair(match_run: tuple[Any, dict[str, Any], Path]) -> None:
    result, doc, rrd = match_run
    assert result.exit_code == 0, result.output
    contents = recording_contents(rrd)
    expected = documented(image="image1", pair="pair") | documented(image="image2", pair="pair")
    assert same_entities(contents, scoped(expected, "detect/", "match/")), sorted(contents)
    for n in ("1", "2"):
        counts = doc["features"][f"image{n}"]["counts"]
        assert contents[f"detect/image{n}/keypoints/corner"]["Points2D"] == counts["corner"]
        assert contents[f"detect/image{n}/keypoints/blob"]["Points2D"] == counts["blob"]
    assert contents["match/pair/inliers"]["LineStrips2D"] == doc["inliers"]
    assert contents["match/pair/outliers"]["LineStrips2D"] == doc["matches"] - doc["inliers"]
    assert contents["match/pair/outline"]["LineStrips2D"] == 1


def test_rerun_rrd_print_lists_the_entities(match_run: tuple[Any, dict[str, Any], Path]) -> None:
    _, _, rrd = match_run
    printed = subprocess.run(
        [str(RERUN), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=60
    )
    assert printed.returncode == 0, printed.stderr
    for entity, archetype in {
        "/detect/image1/keypoints/corner": "Points2D:positions",
        "/detect/image2/entropy/selected": "Boxes2D:",
        "/match/pair/inliers": "LineStrips2D:strips",
        "/match/pair/images": "Image:buffer",
    }.items():
        assert re.search(rf" - {re.escape(entity)} - data columns: \[[^\]]*{archetype}", printed.stdout), (
            entity
        )


def test_demo_records_the_sample_pair(tmp_path: Path) -> None:
    rrd = tmp_path / "demo.rrd"
    result = invoke(
        "demo", "--out", tmp_path / "demo.png", "--panorama", tmp_path / "pano.png", "--rerun", f"save:{rrd}"
    )
    assert result.exit_code == 0, result.output
    assert {"detect/image1/input", "detect/image2/keypoints/blob", "match/pair/outline"} <= set(
        recording_contents(rrd)
    )


def test_stitch_records_the_documented_entities_with_its_counts(tmp_path: Path) -> None:
    rrd, out, report = tmp_path / "pano.rrd", tmp_path / "pano.png", tmp_path / "report.json"
    result = invoke("stitch", SAMPLES / "panorama", "-o", out, "--report", report, "--rerun", f"save:{rrd}")
    assert result.exit_code == 0, result.output
    assert f"wrote {rrd}" in result.stdout
    doc = json.loads(report.read_text())
    stages = [k for k in doc["timings_s"] if k != "total"]
    expected: dict[str, str] = {}
    for image in doc["images_used"]:
        expected |= scoped(documented(image=image), "detect/")
    for stage in stages:
        expected |= scoped(documented(stage=stage), "stitch/")
    assert same_entities(recording_contents(rrd), expected), sorted(recording_contents(rrd))
    contents, rows = recording_contents(rrd), rerun_observer.recording_rows(rrd, timeline="pair")
    assert contents["stitch/panorama/footprints"]["LineStrips2D"] == len(doc["images_used"]) == 3
    assert contents["stitch/panorama/graph/nodes"]["Points2D"] == len(doc["images_used"])
    with_inliers = [p for p in doc["pairs"] if p["inliers"] > 0]
    assert contents["stitch/panorama/graph/edges"]["LineStrips2D"] == len(with_inliers)
    for name in ("matches", "inliers", "confidence"):
        assert rows[f"stitch/pairs/{name}"] == {"Scalars": len(doc["pairs"])}
    assert {e for e in rerun_observer.recording_rows(rrd, timeline="stage")} == {
        f"stitch/timings/{k}" for k in stages
    }
    for image in doc["images_used"]:
        assert contents[f"detect/{image}/keypoints/corner"]["Points2D"] > 0
    from rerun.chunk import RrdReader

    assert RrdReader(str(rrd)).blueprints(), "the stitch layout is in the recording"


@pytest.fixture
def small_bench(monkeypatch: pytest.MonkeyPatch) -> tuple[str, ...]:
    """``ahfd bench`` on three synthetic pairs of one source (the CLI has no flags for that)."""
    import functools

    import cli.commands.bench
    from bench.config import BenchConfig
    from bench.transforms import TRANSFORMS

    transforms = tuple(TRANSFORMS)[:3]
    small = functools.partial(
        BenchConfig, sources=("camera",), transforms=transforms, protocols=("synthetic",)
    )
    monkeypatch.setattr(cli.commands.bench, "BenchConfig", small)
    return transforms


def test_bench_records_a_scalar_per_pair_method_and_metric(
    tmp_path: Path, small_bench: tuple[str, ...]
) -> None:
    rrd, out = tmp_path / "rec" / "bench.rrd", tmp_path / "out"
    methods = ("orb", "sift")
    result = invoke(
        "bench", "--workers", "1", "--methods", ",".join(methods), "--out", out, "--rerun", f"save:{rrd}"
    )
    assert result.exit_code == 0, result.output
    assert f"wrote {rrd}" in result.stdout
    report = json.loads((out / "report.json").read_text())
    pairs = {r["pair"] for r in report["rows"]}
    assert len(pairs) == len(small_bench)
    rows = rerun_observer.recording_rows(rrd, timeline="pair")
    for metric in ("keypoints1", "matches", "inliers", "repeatability", "seconds", "cpu_seconds"):
        for method in methods:
            assert rows[f"bench/{metric}/{method}"] == {"Scalars": len(pairs)}, (metric, method)
    contents = recording_contents(rrd)
    documented_bench = scoped(documented(), "bench/")
    assert {"bench/pairs"} <= set(contents) and set(documented_bench) >= {"bench/pairs", "bench/skipped"}
    assert all(e == "bench/pairs" or e.count("/") == 2 for e in contents)


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("bogus", "--rerun 'bogus' is invalid"),
        ("save:{out}/in.rrd", "inside --out"),
        ("save:{old}", "exists"),
    ],
)
def test_bench_refuses_a_bad_recording_before_any_work(tmp_path: Path, spec: str, says: str) -> None:
    out, old = tmp_path / "out", tmp_path / "old.rrd"
    old.write_bytes(b"old")
    result = invoke(
        "bench", "--quick", "--workers", "1", "--out", out, "--rerun", spec.format(out=out, old=old)
    )
    assert result.exit_code == 2 and says in result.stderr
    assert not out.exists() and old.read_bytes() == b"old"


@pytest.mark.parametrize("spec", ["bogus", "save:run.txt", "connect:http://127.0.0.1:9876/proxy", "spawn:1"])
def test_a_bad_spec_is_a_usage_error_naming_the_forms(tmp_path: Path, spec: str) -> None:
    result = invoke("detect", IMAGE1, "-o", tmp_path / "kp.json", "--rerun", spec)
    assert result.exit_code == 2
    assert result.stderr.startswith("ahfd: error: --rerun ") and result.stderr.count("\n") == 1
    assert "rerun+http://" in result.stderr or ".rrd" in result.stderr
    assert "Traceback" not in result.output and list(tmp_path.iterdir()) == []


def test_connect_to_nothing_warns_and_the_command_completes(tmp_path: Path) -> None:
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    result = invoke("match", IMAGE1, IMAGE2, "-o", tmp_path / "m.json", "--rerun", f"connect:{url}")
    assert result.exit_code == 0, result.output  # the probe's bounded wait: tests/infra
    assert "ahfd: warning: rerun: no viewer at" in result.stderr and url in result.stderr
    assert "homography:" in result.stdout and (tmp_path / "m.json").exists()


def test_spawn_without_a_display_warns_and_the_command_completes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rerun_observer, "reachable", lambda *a, **k: "Connection refused")
    monkeypatch.setattr(rerun_observer, "has_display", lambda: False)
    result = invoke("detect", IMAGE1, "--rerun", "spawn")
    assert result.exit_code == 0, result.output
    assert "ahfd: warning: rerun: cannot spawn a viewer" in result.stderr and "keypoints" in result.stdout


def test_an_existing_recording_needs_force(tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"old")
    result = invoke("detect", IMAGE1, "--rerun", f"save:{rrd}")
    assert result.exit_code == 2 and "already exists" in result.stderr and rrd.read_bytes() == b"old"
    result = invoke("demo", "--rerun", f"save:{rrd}")  # the demo's own --force does not cover it
    assert result.exit_code == 2 and rrd.read_bytes() == b"old"
    result = invoke("detect", IMAGE1, "--rerun", f"save:{rrd}", "--force")
    assert result.exit_code == 0, result.output
    assert "detect/image/input" in recording_contents(rrd)


def test_a_failed_command_leaves_no_recording(tmp_path: Path) -> None:
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"not a png")
    result = invoke("detect", broken, "--rerun", f"save:{tmp_path / 'run.rrd'}")
    assert result.exit_code == 2 and "not an image" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.png"]


def test_an_unverified_match_keeps_its_recording(tmp_path: Path) -> None:
    panorama = SAMPLES / "panorama"  # crops 1 and 3 barely overlap
    rrd, out = tmp_path / "m.rrd", tmp_path / "m.json"
    result = invoke(
        "match", panorama / "panorama_1.png", panorama / "panorama_3.png", "-o", out, "--rerun", f"save:{rrd}"
    )
    assert result.exit_code == 1 and f"wrote {rrd}" in result.stdout
    doc, contents = json.loads(out.read_text()), recording_contents(rrd)
    assert contents["match/pair/inliers"]["LineStrips2D"] == doc["inliers"]
    assert contents["match/pair/outliers"]["LineStrips2D"] == doc["matches"] - doc["inliers"]


def test_connect_streams_to_a_running_server(tmp_path: Path) -> None:
    port = free_port()
    server = subprocess.Popen(  # .venv/bin/rerun runs the real binary as its child: own process group
        [str(RERUN), "--serve-grpc", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 10
        while rerun_observer.reachable("127.0.0.1", port, timeout=0.2) is not None:
            if time.monotonic() > deadline or server.poll() is not None:
                pytest.skip("the rerun gRPC server did not start")
            time.sleep(0.1)
        result = invoke("detect", IMAGE1, "--rerun", f"connect:127.0.0.1:{port}")
        assert result.exit_code == 0, result.output
        assert "warning" not in result.stderr and "keypoints" in result.stdout
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)


def test_register_records_the_documented_entities_with_its_counts(tmp_path: Path) -> None:
    import cv2
    import numpy as np
    from skimage import data

    fixed = data.camera()
    known = np.array([[0.97, -0.1, 20.0], [0.09, 0.99, -10.0], [0.0, 0.0, 1.0]])
    moving = cv2.warpPerspective(
        fixed, known, fixed.shape[::-1], flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    )
    cv2.imwrite(str(tmp_path / "f.png"), fixed)
    cv2.imwrite(str(tmp_path / "m.png"), moving)
    rrd, report = tmp_path / "reg.rrd", tmp_path / "r.json"
    result = invoke(
        "register", tmp_path / "f.png", tmp_path / "m.png", "--report", report, "--rerun", f"save:{rrd}"
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(report.read_text())
    expected = scoped(documented(), "register/")
    contents = recording_contents(rrd)
    assert same_entities(contents, expected), sorted(contents)
    assert contents["register/fixed/inliers"]["Points2D"] == doc["inliers"] > 0
    assert contents["register/moving/inliers"]["Points2D"] == doc["inliers"]
    from rerun.chunk import RrdReader

    assert RrdReader(str(rrd)).blueprints(), "the register layout is in the recording"


def test_register_batch_records_a_scalar_per_pair(tmp_path: Path) -> None:
    import cv2
    from skimage import data

    cv2.imwrite(str(tmp_path / "f.png"), data.camera())
    (tmp_path / "m.csv").write_text(
        "name,kind,fixed,moving\na,same image,f.png,f.png\nb,same image,f.png,f.png\n"
    )
    rrd = tmp_path / "batch.rrd"
    result = invoke(
        "register-batch",
        tmp_path / "m.csv",
        "--out",
        tmp_path / "out",
        "--workers",
        1,
        "--rerun",
        f"save:{rrd}",
    )
    assert result.exit_code == 0, result.output
    expected = scoped(documented(kind="same_image"), "register_batch/")
    del expected["register_batch/median_tre_px/same_image"]  # no points in this manifest
    contents, rows = recording_contents(rrd), rerun_observer.recording_rows(rrd, timeline="pair")
    assert same_entities(contents, expected), sorted(contents)
    assert rows["register_batch/time_s/same_image"] == {"Scalars": 2}


@pytest.mark.parametrize(
    ("argv", "starts"),
    [
        (["stitch", "a", "b"], False),
        (["stitch", "--rerun", "off", "a"], False),
        (["stitch", "--rerun=off"], False),
        (["stitch", "--rerun"], False),
        (["stitch", "--rerun", "save:x.rrd", "a"], True),
        (["detect", "a", "--rerun=spawn"], True),
    ],
)
def test_the_logging_process_starts_before_the_imports_only_when_asked(
    argv: list[str], starts: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(prestart.PRESTARTED, raising=False)
    process = prestart.launch_rerun(argv)
    assert (process is not None) == starts
    assert prestart.launch_rerun(argv) is None, "a process it spawns (a Dask worker) starts none"
    if process is not None:
        rerun_observer.adopt_process(process)  # used, or ended when one is running already
        assert process.poll() is not None or rerun_observer._Worker.get()._process is process


def test_the_command_records_through_the_process_it_started_first(tmp_path: Path) -> None:
    rrd = tmp_path / "pair.rrd"
    argv = [str(Path(sys.executable).parent / "ahfd"), "detect", str(SAMPLES / "pair" / "image1.png")]
    argv += ["-o", str(tmp_path / "k.json"), "--rerun", f"save:{rrd}"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "warning" not in done.stderr
    kept = json.loads((tmp_path / "k.json").read_text())
    corners = recording_contents(rrd)["detect/image/keypoints/corner"]["Points2D"]
    assert corners == kept["counts"]["corner"] > 0
