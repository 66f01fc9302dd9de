"""The ``ahfd`` command line, driven through typer's CliRunner on the embedded samples."""

import dataclasses
import json
import os
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

import ahfd
import cli
from ahfd.config import CORNER_METHODS, AHFDConfig, MatchConfig
from bench.metrics import corner_error
from cli.commands.demo import SAMPLES
from infra.output import write_json
from pair import load_homography
from pair.draw import DRAWING_MAX_SIDE

PAIR = SAMPLES / "pair"
IMAGE1, IMAGE2 = PAIR / "image1.png", PAIR / "image2.png"
H_TRUE = load_homography(PAIR / "H_1to2.json")

runner = CliRunner()


def invoke(*args: Any) -> Any:
    """Run ``ahfd ARGS...`` in-process; paths may be given as Path."""
    return runner.invoke(cli.app, [str(a) for a in args])


def files_in(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


@pytest.fixture
def spy_extract(monkeypatch: pytest.MonkeyPatch) -> list[AHFDConfig]:
    """Record the config of every ``ahfd.extract`` call the CLI makes."""
    seen: list[AHFDConfig] = []
    real = ahfd.extract

    def extract(
        image: np.ndarray, config: AHFDConfig | None = None, mask: Any = None, **kw: Any
    ) -> ahfd.Features:
        seen.append(config)
        return real(image, config, mask, **kw)

    monkeypatch.setattr(ahfd, "extract", extract)
    return seen


# ---------------------------------------------------------------------------- demo


def test_demo_finds_the_known_homography(tmp_path: Path) -> None:
    out = tmp_path / "drawings" / "demo.png"
    panorama = tmp_path / "panorama.png"
    result = invoke("demo", "--out", out, "--panorama", panorama)
    assert result.exit_code == 0, result.output
    error = float(re.search(r"corner error: ([0-9.]+) px", result.stdout).group(1))
    assert error < 3.0
    for word in ("corners", "blobs", "noise sigma", "smoothing sigma", "T_H", "blocks", "tau", "inliers"):
        assert word in result.stdout
    drawing = cv2.imread(str(out))
    assert drawing is not None and max(drawing.shape[:2]) <= DRAWING_MAX_SIDE
    assert files_in(out.parent) == {"demo.png"}
    # The sample panorama is stitched with every crop, larger than any one crop.
    assert re.search(r"^ok: 3 images", result.stdout, re.MULTILINE)
    stitched = cv2.imread(str(panorama))
    crop = cv2.imread(str(SAMPLES / "panorama" / "panorama_1.png"))
    assert stitched.shape[1] > 1.5 * crop.shape[1]


# ---------------------------------------------------------------------------- detect


def test_detect_writes_keypoints_descriptors_and_drawing(tmp_path: Path) -> None:
    out, npy, png = tmp_path / "kp.json", tmp_path / "d.npy", tmp_path / "kp.png"
    result = invoke("detect", IMAGE1, "-o", out, "--descriptors", npy, "--draw", png, "--max-keypoints", 800)
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    expected = ahfd.extract(
        cv2.imread(str(IMAGE1), cv2.IMREAD_UNCHANGED), AHFDConfig.from_options(max_keypoints=800)
    )
    kp = doc["keypoints"]
    assert doc["count"] == len(expected) == len(kp["xy"]) == len(kp["scale"]) == len(kp["branch"])
    assert doc["counts"] == expected.counts()
    np.testing.assert_array_equal(np.float32(kp["xy"]), expected.xy)  # float32 values round-trip exactly
    assert set(kp) == {"xy", "scale", "angle", "response", "branch"}
    assert set(doc["adaptive"]) >= {"noise_sigma", "smoothing_sigma", "entropy_threshold", "blocks_selected"}
    assert doc["config"]["max_keypoints"] == 800
    assert np.load(npy).shape == expected.descriptors.shape
    assert doc["descriptor"]["file"] == str(npy)
    assert cv2.imread(str(png)).shape[:2] == expected.image_size
    assert files_in(tmp_path) == {"kp.json", "d.npy", "kp.png"}


def test_detect_defaults_are_the_config_defaults(tmp_path: Path, spy_extract: list[AHFDConfig]) -> None:
    assert invoke("detect", IMAGE1).exit_code == 0
    assert spy_extract == [AHFDConfig()]


@pytest.mark.parametrize("corners", CORNER_METHODS)
def test_every_registered_corner_method_is_accepted(corners: str, spy_extract: list[AHFDConfig]) -> None:
    result = invoke("detect", IMAGE1, "--corners", corners, "--upright", "--contrast", "equalize")
    assert result.exit_code == 0, result.output
    assert spy_extract[0] == AHFDConfig.from_options(corners=corners, upright=True, contrast="equalize")


def test_unknown_corner_method_is_rejected(tmp_path: Path) -> None:
    result = invoke("detect", IMAGE1, "--corners", "sift", "-o", tmp_path / "kp.json")
    assert result.exit_code == 2
    assert "--corners" in result.output and "sift" in result.output
    assert files_in(tmp_path) == set()


def test_out_of_range_value_is_a_one_line_error() -> None:
    result = invoke("detect", IMAGE1, "--sigma", "-1")
    assert result.exit_code == 2
    assert result.stderr.count("\n") == 1 and "sigma" in result.stderr
    assert "Traceback" not in result.output


# ---------------------------------------------------------------------------- match


def test_match_writes_h_close_to_the_truth(tmp_path: Path) -> None:
    out, png = tmp_path / "m.json", tmp_path / "m.png"
    result = invoke("match", IMAGE1, IMAGE2, "-o", out, "--draw", png, "--mutual", "--ratio", 0.8)
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    h = np.array(doc["H"])
    assert h.shape == (3, 3) and h[2, 2] == pytest.approx(1.0)
    assert corner_error(h, H_TRUE, (512, 512)) < 3.0
    assert doc["verified"] and 4 <= doc["inliers"] <= doc["matches"] <= doc["candidates"]
    assert doc["tau"] >= 0.8 and doc["match_config"] == dataclasses.asdict(
        MatchConfig(ratio=0.8, mutual=True)
    )
    assert cv2.imread(str(png)) is not None
    assert files_in(tmp_path) == {"m.json", "m.png"}


def test_match_without_a_homography_exits_1(tmp_path: Path) -> None:
    flat = tmp_path / "flat.png"
    cv2.imwrite(str(flat), np.full((64, 64), 128, np.uint8))
    result = invoke("match", flat, flat, "-o", tmp_path / "m.json")
    assert result.exit_code == 1
    doc = json.loads((tmp_path / "m.json").read_text())
    assert doc["H"] is None and doc["verified"] is False and doc["matches"] == 0


def test_match_of_images_that_do_not_overlap_is_unverified(tmp_path: Path) -> None:
    panorama = SAMPLES / "panorama"
    out = tmp_path / "m.json"
    result = invoke("match", panorama / "panorama_1.png", panorama / "panorama_3.png", "-o", out)
    assert result.exit_code == 1 and "unverified" in result.stdout
    assert json.loads(out.read_text())["verified"] is False


# ---------------------------------------------------------------------------- outputs


def test_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    out = tmp_path / "kp.json"
    out.write_text("keep me")
    result = invoke("detect", IMAGE1, "-o", out)
    assert result.exit_code == 2
    assert str(out) in result.stderr and "--force" in result.stderr
    assert out.read_text() == "keep me"

    result = invoke("detect", IMAGE1, "-o", out, "--force")
    assert result.exit_code == 0, result.output
    assert json.loads(out.read_text())["count"] > 0
    assert files_in(tmp_path) == {"kp.json"}


def test_never_writes_over_an_input(tmp_path: Path) -> None:
    image = tmp_path / "in.png"
    image.write_bytes(IMAGE1.read_bytes())
    result = invoke("detect", image, "--draw", image, "--force")
    assert result.exit_code == 2 and str(image) in result.stderr
    assert image.read_bytes() == IMAGE1.read_bytes()


def test_failed_write_leaves_no_temporary_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken_replace(src: str, dst: str) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    out = tmp_path / "kp.json"
    result = invoke("detect", IMAGE1, "-o", out)
    assert result.exit_code == 2 and str(out) in result.stderr and "No space" in result.stderr
    assert files_in(tmp_path) == set()


def test_atomic_write_replaces_in_one_step(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b.json"
    write_json(out, {"x": [1.5, float("nan")]})
    write_json(out, {"x": [2.5]})
    assert json.loads(out.read_text()) == {"x": [2.5]}
    assert files_in(out.parent) == {"b.json"}
    assert (out.stat().st_mode & 0o777) == 0o666 & ~_umask()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# ---------------------------------------------------------------------------- inputs


def _text_file(folder: Path) -> Path:
    path = folder / "notes.png"
    path.write_text("not an image\n")
    return path


def _empty_file(folder: Path) -> Path:
    path = folder / "empty.png"
    path.touch()
    return path


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda d: d / "missing.png", "no such file"),
        (_empty_file, "empty (0 bytes)"),
        (_text_file, "not an image"),
        (lambda d: d, "is a folder"),
    ],
)
def test_bad_input_is_a_one_line_error_naming_the_file(tmp_path: Path, make: Any, words: str) -> None:
    bad = make(tmp_path)
    for args in (("detect", bad), ("match", IMAGE1, bad)):
        result = invoke(*args)
        assert result.exit_code == 2, result.output
        assert result.stderr.startswith(f"ahfd: error: {bad}: ") and words in result.stderr
        assert result.stderr.count("\n") == 1 and "Traceback" not in result.output


def test_version() -> None:
    result = invoke("--version")
    assert result.exit_code == 0 and ahfd.__version__ in result.stdout


def test_an_output_under_a_file_is_refused_before_any_work(tmp_path: Path, spy_extract: list) -> None:
    out = tmp_path / "k.json"
    out.write_text("{}")
    result = invoke("detect", IMAGE1, "--draw", out / "d.png")
    assert result.exit_code == 2, result.output
    said = f"ahfd: error: {out / 'd.png'}: {out} is a file, not a folder; write the output elsewhere\n"
    assert result.stderr == said
    assert not spy_extract  # refused before detection, not when the drawing was written


@pytest.mark.parametrize(
    ("make", "says"),
    [
        (lambda d: os.mkfifo(d / "out.json"), "is not a regular file"),  # was replaced by a file
        (lambda d: None, "file systems take at most 255"),
    ],
    ids=["pipe", "long name"],
)
def test_an_output_that_is_not_a_regular_file_or_too_long_is_refused(
    tmp_path: Path, make: Any, says: str, spy_extract: list
) -> None:
    make(tmp_path)
    out = tmp_path / "out.json" if "regular" in says else tmp_path / ("n" * 300 + ".json")
    result = invoke("detect", IMAGE1, "-o", out, "--force")
    assert (
        result.exit_code == 2 and result.stderr.startswith(f"ahfd: error: {out}: ") and says in result.stderr
    )
    left = [(p.name, p.is_file()) for p in tmp_path.iterdir()]
    assert not spy_extract and left == ([("out.json", False)] if "regular" in says else [])


@pytest.mark.parametrize(
    ("pixels", "says"),
    [
        (np.zeros((64, 64), np.int16), "dtype int16 is not supported"),  # was "moving: dtype int16 ..."
        (np.zeros((64, 64, 5), np.uint8), r"shape (64, 64, 5) is not an image"),  # without --channel
    ],
    ids=["int16", "5 channels"],
)
def test_register_names_an_unusable_image_by_its_file(tmp_path: Path, pixels: np.ndarray, says: str) -> None:
    import tifffile

    odd = tmp_path / "odd.tif"
    tifffile.imwrite(odd, pixels, photometric="minisblack", planarconfig="contig")
    result = invoke("register", IMAGE1, odd)
    assert result.exit_code == 2 and result.stderr.startswith(f"ahfd: error: {odd}: {says}"), result.stderr


def test_register_batch_refuses_an_out_folder_under_a_file(tmp_path: Path) -> None:
    manifest = tmp_path / "m.json"
    manifest.write_text(json.dumps([{"name": "p", "fixed": str(IMAGE1), "moving": str(IMAGE2)}]))
    result = invoke("register-batch", manifest, "-o", IMAGE1.parent / "image1.png" / "out")
    assert result.exit_code == 2 and "image1.png is a file, not a folder" in result.stderr
    assert result.stderr.count("\n") == 1  # the workers' "Compute Failed" lines came after the work


@pytest.mark.parametrize("flag", ["--images", "--manifest"])
def test_bench_refuses_a_source_given_that_does_not_exist(tmp_path: Path, flag: str) -> None:
    result = invoke("bench", "--quick", flag, tmp_path / "nothing", "-o", tmp_path / "bench")
    assert result.exit_code == 2 and result.stderr.startswith(f"ahfd: error: {flag} {tmp_path / 'nothing'}: ")
    assert not (tmp_path / "bench").exists()  # it ran, skipped the source and wrote a report
