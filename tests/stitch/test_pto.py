"""Hugin projects (:mod:`stitch.pto`): known cameras give known ``i`` lines, every projection of
the table lands where Hugin's ``pano_trafo`` puts it, and ``nona`` renders the sample panorama's
project onto our panorama (the tests needing Hugin's tools skip without them)."""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from cli.commands.demo import SAMPLES
from stitch import StitchConfig, Stitcher, StitchError
from stitch.cameras import hugin_angles
from stitch.pto import PROJECTIONS, check_pto, hugin_layout, parse_pto, pto_text, pto_warpers
from stitch.types import Camera, Canvas, ControlPoints, StitchReport

FOLDER = SAMPLES / "panorama"
#: Known orientations (yaw, pitch, roll in degrees) of a synthetic set of three cameras.
ANGLES = [(-25.0, 4.0, 2.5), (0.0, -3.0, -1.0), (22.0, 8.0, 6.0)]
SIZE = (480, 640)  # (height, width)
FOCAL = 700.0


def rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """``Ry(yaw) Rx(pitch) Rz(roll)`` in OpenCV's frame, angles in degrees (Hugin's order)."""
    y, p, r = (math.radians(a) for a in (yaw, pitch, roll))
    ry = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    rz = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    return ry @ rx @ rz


def kmat(camera: Camera) -> np.ndarray:
    (cx, cy), f = camera.principal_point, camera.focal_px
    return np.array([[f, 0, cx], [0, f * camera.aspect, cy], [0, 0, 1]], np.float32)


def synthetic(surface: str, principal: tuple[float, float] = (321.5, 236.0)) -> StitchReport:
    """A report of three known cameras on ``surface`` at the scale of the focal length, its
    canvas the union of their rois, one control point per pair at its image centre."""
    rows = [tuple((a, b, c) for a, b, c in rotation(*angles).tolist()) for angles in ANGLES]
    cameras = tuple(
        Camera(f"im{k}.png", k, SIZE, FOCAL, principal, 1.0, r, a)
        for k, (r, a) in enumerate(zip(rows, ANGLES, strict=True))
    )
    warper = cv2.PyRotationWarper(surface, FOCAL)
    rois = [warper.warpRoi((SIZE[1], SIZE[0]), kmat(c), np.array(c.rotation, np.float32)) for c in cameras]
    x0, y0 = min(r[0] for r in rois), min(r[1] for r in rois)
    x1, y1 = max(r[0] + r[2] for r in rois), max(r[1] + r[3] for r in rois)
    centre = np.array([[319.5, 239.5]])
    points = tuple(ControlPoints((k, k + 1), centre, centre + 1) for k in range(2))
    return StitchReport(
        status="ok",
        mode="panorama",
        warper=surface,
        images_used=tuple(c.image for c in cameras),
        images_dropped=(),
        pairs=(),
        reprojection_error_px=0.0,
        entropy_coverage={},
        size=(y1 - y0, x1 - x0),
        cameras=cameras,
        canvas=Canvas(FOCAL, 1.0, (x0, y0), (y1 - y0, x1 - x0)),
        control_points=points,
    )


def test_hugin_angles_invert_known_rotations() -> None:
    rng = np.random.default_rng(3)
    for yaw, pitch, roll in rng.uniform([-179, -89, -179], [179, 89, 179], (50, 3)):
        got = hugin_angles(rotation(yaw, pitch, roll))
        assert np.allclose(got, (yaw, pitch, roll), atol=1e-9)


def test_image_lines_hold_the_known_cameras() -> None:
    report = synthetic("spherical")
    parsed = parse_pto(pto_text(report, ["a.png", "b.png", "c.png"]))
    (pano,) = parsed["p"]
    assert pano["f"] == "2" and [i["n"] for i in parsed["i"]] == ["a.png", "b.png", "c.png"]
    left, right, top, bottom = (int(v) for v in pano["S"].split(","))
    assert (bottom - top, right - left) == report.size
    assert int(pano["w"]) % 2 == 0  # Hugin's equirectangular widths are even
    # equirectangular: the canvas is our width, its field of view width / scale
    assert float(pano["v"]) == pytest.approx(math.degrees(int(pano["w"]) / FOCAL), abs=1e-6)
    yaws = []
    for line, angles in zip(parsed["i"], ANGLES, strict=True):
        assert (line["w"], line["h"], line["f"]) == ("640", "480", "0")
        assert float(line["v"]) == pytest.approx(math.degrees(2 * math.atan(320 / FOCAL)), abs=1e-6)
        assert float(line["p"]) == pytest.approx(angles[1], abs=1e-6)
        assert float(line["r"]) == pytest.approx(angles[2], abs=1e-6)
        assert float(line["d"]) == pytest.approx(2.0) and float(line["e"]) == pytest.approx(-3.5)
        yaws.append(float(line["y"]))
    # the yaws are ours turned by one angle that centres the canvas
    assert np.allclose(np.diff(yaws), np.diff([a[0] for a in ANGLES]), atol=1e-6)
    assert [v for v in parsed["v"] if v] == [{"y": "1", "p": "1", "r": "1"}, {"y": "2", "p": "2", "r": "2"}]
    assert [(c["n"], c["N"], c["x"], c["X"]) for c in parsed["c"]] == [
        ("0", "1", "319.5", "320.5"),
        ("1", "2", "319.5", "320.5"),
    ]


def test_layout_puts_the_crop_inside_the_canvas() -> None:
    for surface, projection in PROJECTIONS.items():
        report = synthetic(surface)
        assert report.canvas is not None
        layout = hugin_layout(projection, report.canvas)
        left, right, top, bottom = layout.crop
        assert 0 <= left < right <= layout.width and 0 <= top < bottom <= layout.height, surface
        assert layout.residual_px <= 0.25


@pytest.mark.skipif(shutil.which("pano_trafo") is None, reason="needs Hugin's pano_trafo (hugin-tools)")
@pytest.mark.parametrize("surface", list(PROJECTIONS))
def test_hugin_maps_image_points_where_our_warper_does(surface: str, tmp_path: Path) -> None:
    report = synthetic(surface)
    text = pto_text(report, ["a.png", "b.png", "c.png"])
    project = tmp_path / "p.pto"
    project.write_text(text)
    assert report.canvas is not None
    left, _, top, _ = (int(v) for v in parse_pto(text)["p"][0]["S"].split(","))
    layout = hugin_layout(PROJECTIONS[surface], report.canvas)
    warper = cv2.PyRotationWarper(surface, report.canvas.scale)
    h, w = SIZE
    points = np.array([[0, 0], [w - 1, 0], [w / 2, h / 2], [0, h - 1], [w - 1, h - 1], [100, 350]], float)
    for n, camera in enumerate(report.cameras):
        rot = np.array(camera.rotation, np.float32)
        ours = np.array([warper.warpPoint(tuple(p), kmat(camera), rot) for p in points.tolist()])
        ours -= report.canvas.corner
        lines = "\n".join(f"{x} {y}" for x, y in points)
        out = subprocess.run(
            ["pano_trafo", str(project), str(n)], input=lines, capture_output=True, text=True, check=True
        ).stdout
        hugin = np.array([[float(v) for v in row.split()] for row in out.splitlines() if row.strip()])
        hugin -= [left, top]
        assert np.abs(hugin - ours).max() <= layout.residual_px + 1e-3, (surface, n)


def test_scans_and_warpers_hugin_lacks_are_refused() -> None:
    with pytest.raises(StitchError, match="--pto needs --mode panorama"):
        check_pto("scans", None)
    with pytest.raises(StitchError, match=r"--warper fisheye.*spherical"):
        check_pto("panorama", "fisheye")
    assert {"spherical", "equirectangular", "rectilinear", "plane"} <= set(pto_warpers())
    assert check_pto("panorama", "equirectangular") is PROJECTIONS["spherical"]
    with pytest.raises(StitchError, match="2 files for 3 cameras"):
        pto_text(synthetic("plane"), ["a.png", "b.png"])


def test_report_holds_cameras_and_canvas_but_not_control_points() -> None:
    report = synthetic("cylindrical")
    data = report.to_dict()
    assert "control_points" not in data and data["canvas"]["corner"] == list(report.canvas.corner)  # type: ignore[union-attr]
    assert data["cameras"][2]["yaw_pitch_roll_deg"] == list(ANGLES[2])


def ncc(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float(a @ b / np.sqrt((a @ a) * (b @ b)))


@pytest.mark.skipif(shutil.which("nona") is None, reason="needs Hugin's nona (hugin-tools)")
def test_nona_renders_the_sample_panorama_onto_ours(tmp_path: Path) -> None:
    paths = sorted(FOLDER.glob("*.png"))
    panorama, report = Stitcher(StitchConfig()).stitch(paths)
    assert len(report.cameras) == 3 and all(c.yaw_pitch_roll_deg is not None for c in report.cameras)
    assert all(len(cp.first) <= 40 for cp in report.control_points) and report.control_points
    project = tmp_path / "sample.pto"
    project.write_text(pto_text(report, [str(paths[c.index]) for c in report.cameras]))
    subprocess.run(["nona", "-o", str(tmp_path / "hugin"), "-m", "TIFF", str(project)], check=True)
    hugin = cv2.imread(str(tmp_path / "hugin.tif"), cv2.IMREAD_GRAYSCALE)
    assert hugin is not None
    ours = cv2.cvtColor(panorama, cv2.COLOR_BGR2GRAY)
    assert abs(hugin.shape[0] / ours.shape[0] - 1) <= 0.02 and abs(hugin.shape[1] / ours.shape[1] - 1) <= 0.02
    hugin = cv2.resize(hugin, (ours.shape[1], ours.shape[0]), interpolation=cv2.INTER_AREA)
    both = cv2.erode(((ours > 0) & (hugin > 0)).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert both.mean() > 0.8
    assert ncc(ours[both].astype(np.float64), hugin[both].astype(np.float64)) >= 0.9
    if shutil.which("autooptimiser"):
        optimised = tmp_path / "optimised.pto"
        subprocess.run(
            ["autooptimiser", "-a", "-o", str(optimised), str(project)], check=True, capture_output=True
        )
        assert len(parse_pto(optimised.read_text())["i"]) == 3
