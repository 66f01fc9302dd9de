"""``ahfd stitch`` through typer's CliRunner on samples/panorama."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from typer.testing import CliRunner

import cli
from cli.commands.demo import SAMPLES

FOLDER = SAMPLES / "panorama"
runner = CliRunner()


def invoke(*args: Any) -> Any:
    return runner.invoke(cli.app, [str(a) for a in args])


def test_stitch_folder_writes_panorama_and_report(tmp_path: Path) -> None:
    out, report = tmp_path / "pano.png", tmp_path / "report.json"
    result = invoke("stitch", FOLDER, "-o", out, "--report", report)
    assert result.exit_code == 0, result.output
    assert "ok: 3 images" in result.output
    pano = cv2.imread(str(out))
    data = json.loads(report.read_text())
    assert data["status"] == "ok" and data["size"] == list(pano.shape[:2])
    assert data["images_used"] == ["panorama_1.png", "panorama_2.png", "panorama_3.png"]
    assert data["output"] == str(out) and data["timings_s"]["total"] > 0
    assert len(data["pairs"]) == 3 and data["reprojection_error_px"] < 3


def test_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    out = tmp_path / "pano.png"
    out.write_bytes(b"keep me")
    result = invoke("stitch", FOLDER, "-o", out, "--mode", "scans", "--range-width", "1")
    assert result.exit_code == 2 and "--force" in result.output
    assert out.read_bytes() == b"keep me"
    result = invoke("stitch", FOLDER, "-o", out, "--mode", "scans", "--range-width", "1", "--force", "--crop")
    assert result.exit_code == 0, result.output
    assert cv2.imread(str(out)) is not None


def test_never_overwrites_an_input(tmp_path: Path) -> None:
    image = FOLDER / "panorama_1.png"
    before = image.read_bytes()
    result = invoke("stitch", image, FOLDER / "panorama_2.png", "-o", image, "--force")
    assert result.exit_code == 2 and "is an input" in result.output
    assert image.read_bytes() == before


def test_bad_inputs_give_one_line_errors(tmp_path: Path) -> None:
    result = invoke("stitch", FOLDER / "panorama_1.png", "-o", tmp_path / "p.png")
    assert result.exit_code == 2 and "at least two" in result.output
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    result = invoke("stitch", FOLDER / "panorama_1.png", empty, "-o", tmp_path / "p.png")
    assert result.exit_code == 2 and "empty.png" in result.output and "Traceback" not in result.output
    result = invoke("stitch", tmp_path / "nothing_here", FOLDER, "-o", tmp_path / "p.png")
    assert result.exit_code == 2 and "nothing_here" in result.output
    assert not (tmp_path / "p.png").exists()
    result = invoke("stitch", FOLDER, "-o", tmp_path / "p.png", "--work-megapix", "0")
    assert result.exit_code == 2 and "--work-megapix 0.0 is invalid" in result.stderr


def test_masks_by_order_and_by_name(tmp_path: Path) -> None:
    """An empty mask for panorama_3.png is refused up front, naming it (it was dropped as not overlapping)."""
    images = sorted(FOLDER.glob("panorama_*.png"))
    shape = cv2.imread(str(images[2])).shape[:2]
    full, empty = tmp_path / "full.png", tmp_path / "empty.png"
    cv2.imwrite(str(full), np.full(shape, 255, np.uint8))
    cv2.imwrite(str(empty), np.zeros(shape, np.uint8))
    out = tmp_path / "p.png"
    result = invoke("stitch", *images, "-o", out, "--mask", "panorama_3.png=" + str(empty))
    assert result.exit_code == 2 and "panorama_3.png: its mask covers nothing" in result.output
    assert not out.exists()
    report = tmp_path / "r.json"
    masks = [a for m in (full, full, full) for a in ("--mask", m)]
    result = invoke("stitch", *images, "-o", tmp_path / "q.png", "--report", report, *masks)
    assert result.exit_code == 0, result.output
    assert set(json.loads(report.read_text())["entropy_coverage"]) == {p.name for p in images}


def test_mask_errors(tmp_path: Path) -> None:
    images = sorted(FOLDER.glob("panorama_*.png"))
    out = tmp_path / "p.png"
    result = invoke("stitch", *images, "-o", out, "--mask", images[0])
    assert result.exit_code == 2 and "1 --mask files for 3 images" in result.output
    result = invoke("stitch", *images, "-o", out, "--mask", "nope.png=x.png")
    assert result.exit_code == 2 and "nope.png is not one of the images" in result.output
    result = invoke("stitch", *images, "-o", out, "--mask", "panorama_1.png=missing.png")
    assert result.exit_code == 2 and "missing.png" in result.output and "Traceback" not in result.output
    result = invoke("stitch", *images, "-o", images[0], "--mask", "panorama_1.png=" + str(images[0]))
    assert result.exit_code == 2 and "is an input" in result.output
    assert not out.exists()


def test_16_bit_images_give_a_16_bit_png_and_an_8_bit_jpeg(tmp_path: Path) -> None:
    paths = []
    for p in sorted(FOLDER.glob("panorama_*.png")):
        paths.append(tmp_path / p.name)
        cv2.imwrite(str(paths[-1]), cv2.imread(str(p)).astype(np.uint16) * np.uint16(257))
    result = invoke("stitch", *paths, "-o", tmp_path / "p16.png")
    assert result.exit_code == 0, result.output
    assert cv2.imread(str(tmp_path / "p16.png"), cv2.IMREAD_UNCHANGED).dtype == np.uint16
    result = invoke("stitch", *paths, "-o", tmp_path / "p8.jpg")
    assert result.exit_code == 0 and "written as 8-bit" in result.output
    assert cv2.imread(str(tmp_path / "p8.jpg"), cv2.IMREAD_UNCHANGED).dtype == np.uint8


def test_pto_is_written_beside_the_panorama_and_report(tmp_path: Path) -> None:
    out, report, project = tmp_path / "pano.png", tmp_path / "report.json", tmp_path / "hugin" / "pano.pto"
    result = invoke("stitch", FOLDER, "-o", out, "--report", report, "--pto", project)
    assert result.exit_code == 0, result.output
    assert f"wrote {project}" in result.output
    text = project.read_text()
    names = [line.rpartition('n"')[2].rstrip('"') for line in text.splitlines() if line.startswith("i ")]
    assert [(project.parent / n).resolve() for n in names] == sorted(
        p.resolve() for p in FOLDER.glob("*.png")
    )
    assert sum(line.startswith("c ") for line in text.splitlines()) > 20
    data = json.loads(report.read_text())
    assert [c["image"] for c in data["cameras"]] == data["images_used"]
    assert data["canvas"]["size"] == data["size"] and "control_points" not in data


def test_pto_is_refused_before_any_work_for_scans_and_other_names(tmp_path: Path) -> None:
    out = tmp_path / "pano.png"
    result = invoke("stitch", FOLDER, "-o", out, "--pto", tmp_path / "p.pto", "--mode", "scans")
    assert result.exit_code == 2 and "--pto needs --mode panorama" in result.output
    result = invoke("stitch", FOLDER, "-o", out, "--pto", tmp_path / "p.pto", "--warper", "paniniA2B1")
    assert result.exit_code == 2 and "--warper" in result.output and "cylindrical" in result.output
    result = invoke("stitch", FOLDER, "-o", out, "--pto", tmp_path / "p.txt")
    assert result.exit_code == 2 and ".pto" in result.output
    assert not out.exists() and not list(tmp_path.iterdir())


def test_transparent_inputs_give_a_panorama_with_alpha_or_a_warning(tmp_path: Path, crops: list) -> None:
    paths = []
    for k, crop in enumerate(crops):
        bgra = cv2.cvtColor(crop, cv2.COLOR_BGR2BGRA)
        if k == 2:
            bgra[:, -30:] = (255, 255, 255, 0)
        paths.append(tmp_path / f"c{k}.png")
        cv2.imwrite(str(paths[-1]), bgra)
    result = invoke("stitch", *paths, "--mode", "scans", "-o", tmp_path / "p.png")
    assert result.exit_code == 0, result.output
    pano = cv2.imread(str(tmp_path / "p.png"), cv2.IMREAD_UNCHANGED)
    assert pano.shape[2] == 4 and (pano[:, :, 3] == 0).any() and (pano[:, :, 3] == 255).any()
    result = invoke("stitch", *paths, "--mode", "scans", "-o", tmp_path / "p.jpg")
    assert result.exit_code == 0 and "no alpha channel" in result.output
    assert cv2.imread(str(tmp_path / "p.jpg"), cv2.IMREAD_UNCHANGED).shape[2] == 3


def test_images_that_do_not_overlap_get_only_remedies_not_already_given(tmp_path: Path) -> None:
    import skimage.data

    wide = cv2.resize(cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR), (1200, 500))
    left, right = tmp_path / "left.png", tmp_path / "right.png"
    cv2.imwrite(str(left), wide[:, :450])
    cv2.imwrite(str(right), wide[:, 600:1050])  # 150 px apart
    scans, every_pair = "try --mode scans", "omit --range-width"
    cases = {  # extra flags: (remedies offered, remedies withheld)
        (): ([scans], [every_pair]),
        ("--mode", "scans"): ([], [scans, every_pair]),
        ("--mode", "scans", "--range-width", "1"): ([every_pair], [scans]),
    }
    for extra, (offered, withheld) in cases.items():
        result = invoke("stitch", left, right, "-o", tmp_path / "p.png", *extra)
        assert result.exit_code == 2 and "overlap enough to stitch" in result.stderr, result.output
        assert "check they overlap" in result.stderr, result.stderr
        assert all(r in result.stderr for r in offered), (extra, result.stderr)
        assert not any(r in result.stderr for r in withheld), (extra, result.stderr)


def test_errors_name_images_as_typed_like_the_given_twice_error(tmp_path: Path, monkeypatch: Any) -> None:
    import skimage.data

    monkeypatch.chdir(tmp_path)
    (tmp_path / "shots").mkdir()
    wide = cv2.resize(cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR), (1200, 500))
    cv2.imwrite("shots/left.png", wide[:, :450])
    cv2.imwrite("shots/right.png", wide[:, 600:1050])  # 150 px apart
    (tmp_path / "shots" / "broken.png").write_bytes(b"not an image")
    said = {
        ("shots/left.png", "shots/left.png"): "ahfd: error: shots/left.png: given twice",
        ("shots/left.png",): "(given: shots/left.png)",
        ("shots/left.png", "shots/right.png"): "no two of the images shots/left.png, shots/right.png",
        ("shots/left.png", "shots/broken.png"): "; or leave shots/broken.png out",
    }
    for images, words in said.items():
        result = invoke("stitch", *images, "-o", "p.png")
        assert result.exit_code == 2 and words in result.stderr, (images, result.stderr)
    # the report keeps file names: test_stitch_folder_writes_panorama_and_report
