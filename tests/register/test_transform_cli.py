"""``ahfd transform apply|points|export`` and the metadata ``ahfd register`` carries, through typer's runner.

Known answers: a moving image made from the fixed one by :data:`register_cases.KNOWN`, so every
mapping is checked against the truth, and the other tools (rasterio, tifffile, SimpleITK) read
the files back.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
from register_cases import KNOWN, make_moving
from typer.testing import CliRunner

from cli import app
from register.geometry import transform_points
from register.transform import Transform
from tests.infra.rasters import ome_pixel_size

runner = CliRunner()
PROBE = np.array([[100.0, 120.0], [300.5, 200.25], [250.0, 400.0], [420.0, 80.0]])


def invoke(*args: object) -> object:
    return runner.invoke(app, [str(a) for a in args])


def write_csv(path: Path, xy: np.ndarray, bom: bool = False) -> Path:
    with path.open("w", newline="", encoding="utf-8-sig" if bom else "utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["x", "y", "label"])
        w.writerows([[x, y, f"p{k}"] for k, (x, y) in enumerate(xy.tolist())])
    return path


def read_csv(path: Path) -> np.ndarray:
    with path.open(newline="", encoding="utf-8-sig") as fh:
        return np.array([(float(r["x"]), float(r["y"])) for r in csv.DictReader(fh)])


@pytest.fixture
def pair(tmp_path: Path, camera: np.ndarray) -> tuple[Path, Path]:
    fixed, moving = tmp_path / "f.png", tmp_path / "m.png"
    cv2.imwrite(str(fixed), camera)
    cv2.imwrite(str(moving), make_moving(camera, KNOWN))
    return fixed, moving


@pytest.fixture
def registered(tmp_path: Path, pair: tuple[Path, Path]) -> Path:
    t = tmp_path / "t.json"
    done = invoke("register", *pair, "--transform", t, "--local", "off")
    assert done.exit_code == 0, done.output
    return t


# ------------------------------------------------------------------ points


def test_points_map_moving_to_fixed_and_back(tmp_path: Path, registered: Path) -> None:
    src = write_csv(tmp_path / "in.csv", PROBE, bom=True)
    done = invoke("transform", "points", registered, src, "-o", tmp_path / "out.csv")
    assert done.exit_code == 0, done.output
    mapped = read_csv(tmp_path / "out.csv")
    np.testing.assert_allclose(mapped, transform_points(KNOWN, PROBE), atol=0.5)
    np.testing.assert_allclose(mapped, Transform.load(registered).map_points(PROBE), atol=1e-6)
    assert (tmp_path / "out.csv").read_text(encoding="utf-8").count("p3") == 1  # other columns kept
    done = invoke(
        "transform", "points", registered, tmp_path / "out.csv", "-o", tmp_path / "back.csv", "--inverse"
    )
    assert done.exit_code == 0, done.output
    np.testing.assert_allclose(read_csv(tmp_path / "back.csv"), PROBE, atol=1e-6)


def test_points_geojson_polygons_as_qupath_writes_them(tmp_path: Path, registered: Path) -> None:
    ring = [[10.0, 20.0], [200.0, 30.0], [180.0, 220.0], [10.0, 20.0]]
    doc = [
        {
            "type": "Feature",
            "geometry": {"type": "Polygon", "coordinates": [ring]},
            "properties": {"objectType": "annotation", "classification": {"name": "Tumor"}},
        }
    ]
    src = tmp_path / "a.geojson"
    src.write_text(json.dumps(doc), encoding="utf-8")
    done = invoke("transform", "points", registered, src, "-o", tmp_path / "b.geojson")
    assert done.exit_code == 0, done.output
    out = json.loads((tmp_path / "b.geojson").read_text(encoding="utf-8"))
    assert out[0]["properties"] == doc[0]["properties"]
    got = np.array(out[0]["geometry"]["coordinates"][0])
    np.testing.assert_allclose(got, transform_points(KNOWN, np.array(ring)), atol=0.5)


def test_points_refuse_another_layout_and_name_the_file(tmp_path: Path, registered: Path) -> None:
    src = write_csv(tmp_path / "in.csv", PROBE)
    done = invoke("transform", "points", registered, src, "-o", tmp_path / "out.geojson")
    assert done.exit_code == 2 and "out.geojson" in done.output and ".csv" in done.output
    (tmp_path / "latin.csv").write_bytes("x,y\n1,2\n\xe9".encode("latin-1"))
    done = invoke("transform", "points", registered, tmp_path / "latin.csv", "-o", tmp_path / "o.csv")
    assert done.exit_code == 2 and "latin.csv" in done.output and "UTF-8" in done.output
    done = invoke("transform", "points", tmp_path / "missing.json", src, "-o", tmp_path / "o.csv")
    assert done.exit_code == 2 and "missing.json" in done.output


def test_a_geojson_saved_as_csv_shows_its_first_line_as_written(tmp_path: Path, registered: Path) -> None:
    src = tmp_path / "cells.csv"
    src.write_text('{"type":"FeatureCollection","features":[]}', encoding="utf-8")
    done = invoke("transform", "points", registered, src, "-o", tmp_path / "o.csv")
    assert done.exit_code == 2 and not (tmp_path / "o.csv").exists()
    said = f"ahfd: error: {src}: first line '{src.read_text(encoding='utf-8')}'; the first line must name"
    assert done.stderr.startswith(said), done.stderr


# ------------------------------------------------------------------ what a transform file records


@pytest.mark.parametrize("use", ["apply", "points", "export"])
def test_a_failed_registration_has_no_transform_to_use(tmp_path: Path, use: str) -> None:
    failed = tmp_path / "failed.json"
    Transform(np.eye(3), "none", (64, 80), (64, 80), inliers=0, status="failed").save(failed)
    cv2.imwrite(str(tmp_path / "m.png"), np.zeros((64, 80), np.uint8))
    out = tmp_path / {"apply": "o.png", "points": "o.csv", "export": "o.tfm"}[use]
    given = {"apply": [tmp_path / "m.png"], "points": [write_csv(tmp_path / "in.csv", PROBE)], "export": []}
    done = invoke("transform", use, failed, *given[use], "-o", out)
    assert done.exit_code == 2, done.output
    assert done.stderr.startswith(f"ahfd: error: {failed}: the registration failed"), done.stderr
    assert "no transform to" in done.stderr and "register the images again" in done.stderr
    assert not out.exists()


def test_a_low_confidence_transform_is_used_with_a_warning(tmp_path: Path, registered: Path) -> None:
    doubtful = tmp_path / "doubtful.json"
    payload = json.loads(registered.read_text(encoding="utf-8")) | {"status": "low_confidence"}
    doubtful.write_text(json.dumps(payload), encoding="utf-8")
    src = write_csv(tmp_path / "in.csv", PROBE)
    done = invoke("transform", "points", doubtful, src, "-o", tmp_path / "out.csv")
    assert done.exit_code == 0, done.output
    assert f"ahfd: warning: {doubtful}: the registration is low_confidence" in done.stderr
    np.testing.assert_allclose(read_csv(tmp_path / "out.csv"), transform_points(KNOWN, PROBE), atol=0.5)


def test_a_registration_report_is_not_a_transform_file(tmp_path: Path, pair: tuple[Path, Path]) -> None:
    report = tmp_path / "report.json"
    done = invoke("register", *pair, "--report", report, "--local", "off")
    assert done.exit_code == 0, done.output
    done = invoke("transform", "apply", report, pair[1], "-o", tmp_path / "o.png")
    assert done.exit_code == 2 and not (tmp_path / "o.png").exists()
    said = f"ahfd: error: {report}: a registration report, not a transform file; give the transform.json"
    assert done.stderr.startswith(said), done.stderr


# ------------------------------------------------------------------ apply


def test_apply_to_the_full_resolution_original_of_a_reduced_registration(
    tmp_path: Path, camera: np.ndarray
) -> None:
    moving = make_moving(camera, KNOWN)
    small = {}
    for name, image in (("f", camera), ("m", moving)):
        cv2.imwrite(str(tmp_path / f"{name}_full.png"), image)
        small[name] = tmp_path / f"{name}_half.png"
        cv2.imwrite(str(small[name]), cv2.resize(image, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
    t = tmp_path / "half.json"
    assert invoke("register", small["f"], small["m"], "--transform", t, "--local", "off").exit_code == 0
    out = tmp_path / "warped.png"
    done = invoke(
        "transform", "apply", t, tmp_path / "m_full.png", "-o", out, "--like", tmp_path / "f_full.png"
    )
    assert done.exit_code == 0, done.output and "rescaled" in done.output
    warped = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert warped.shape == camera.shape
    truth = cv2.warpPerspective(moving, KNOWN, camera.shape[::-1])
    inside = cv2.erode((truth > 0).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    shift, _ = cv2.phaseCorrelate(warped.astype(np.float32) * inside, truth.astype(np.float32) * inside)
    assert np.hypot(*shift) < 1.0
    full = Transform.load(t).rescaled_to(moving.shape, camera.shape)
    corners = np.array([[0.0, 0.0], [511.0, 0.0], [511.0, 511.0], [0.0, 511.0]])
    assert np.abs(full.map_points(corners) - transform_points(KNOWN, corners)).max() < 2.0


def test_apply_keeps_every_channel_and_the_dtype(
    tmp_path: Path, registered: Path, camera: np.ndarray
) -> None:
    moving = make_moving(camera, KNOWN)
    stack = np.stack([moving.astype(np.uint16) * (k + 1) for k in range(5)], axis=2)
    tifffile.imwrite(tmp_path / "stack.tif", stack, photometric="minisblack", planarconfig="contig")
    out = tmp_path / "stack_on_fixed.tif"
    done = invoke("transform", "apply", registered, tmp_path / "stack.tif", "-o", out)
    assert done.exit_code == 0, done.output
    got = tifffile.imread(out)
    assert got.dtype == np.uint16 and got.shape == (*camera.shape, 5)
    # the same resampling for every channel: channel 5 is 5 x channel 1 up to each one's rounding
    assert np.abs(got[..., 4].astype(np.int64) - got[..., 0].astype(np.int64) * 5).max() <= 3
    assert got[..., 0].max() > 100


def test_apply_refuses_an_image_that_is_no_copy_of_the_moving_one(
    tmp_path: Path, registered: Path, camera: np.ndarray
) -> None:
    cv2.imwrite(str(tmp_path / "wide.png"), cv2.resize(camera, (600, 300)))
    done = invoke("transform", "apply", registered, tmp_path / "wide.png", "-o", tmp_path / "o.png")
    assert done.exit_code == 2 and "wide.png" in done.output and "aspect" in done.output
    assert not (tmp_path / "o.png").exists()


# ------------------------------------------------------------------ georeference and pixel size


def test_a_geotiff_pair_registers_onto_the_fixed_georeference(tmp_path: Path, camera: np.ndarray) -> None:
    rasterio = pytest.importorskip("rasterio")
    from tests.infra.rasters import TRANSFORM, make_geotiff

    fixed = make_geotiff(tmp_path / "f.tif", camera)
    off = (TRANSFORM[0], 0.0, TRANSFORM[2] + 30.0, 0.0, TRANSFORM[4], TRANSFORM[5] - 20.0)
    moving = make_geotiff(tmp_path / "m.tif", make_moving(camera, KNOWN), transform=off)
    out, report = tmp_path / "w.tif", tmp_path / "r.json"
    done = invoke(
        "register", fixed, moving, "-o", out, "--report", report, "--transform", tmp_path / "t.json"
    )
    assert done.exit_code == 0, done.output
    with rasterio.open(out) as a, rasterio.open(fixed) as b:
        assert a.crs == b.crs and a.transform.almost_equals(b.transform)
    shift = json.loads(report.read_text())["shift"]
    c = np.array([[(camera.shape[1] - 1) / 2, (camera.shape[0] - 1) / 2]])
    px = transform_points(KNOWN, c) - c
    # map shift = fixed map position of the centre's fixed pixel minus the moving georeference's
    expected = np.array([px[0, 0] * 10.0 - 30.0, -px[0, 1] * 10.0 + 20.0])
    assert shift["unit"] == "m" and "EPSG:32633" in shift["frame"]
    np.testing.assert_allclose(shift["physical"], expected, atol=3.0)  # 0.3 px at 10 m
    # apply keeps it too, and --like with a format that cannot hold it is an error
    done = invoke("transform", "apply", tmp_path / "t.json", moving, "-o", tmp_path / "a.tif")
    assert done.exit_code == 0, done.output
    with rasterio.open(tmp_path / "a.tif") as a, rasterio.open(fixed) as b:
        assert a.crs == b.crs and a.transform.almost_equals(b.transform)
    done = invoke(
        "transform", "apply", tmp_path / "t.json", moving, "-o", tmp_path / "a.png", "--like", fixed
    )
    assert done.exit_code == 2 and "georeference" in done.output and not (tmp_path / "a.png").exists()
    done = invoke("register", fixed, moving, "-o", tmp_path / "w.png")
    assert done.exit_code == 0 and "loses the fixed image's georeference" in done.output


def _ome(path: Path, image: np.ndarray, um: float) -> Path:
    meta = {"axes": "YX", "PhysicalSizeX": um, "PhysicalSizeY": um, "PhysicalSizeXUnit": "µm"}
    tifffile.imwrite(path, image, metadata=meta | {"PhysicalSizeYUnit": "µm"})
    return path


def test_an_ome_pair_keeps_its_pixel_size_and_exports_in_micrometres(
    tmp_path: Path, camera: np.ndarray
) -> None:
    sitk = pytest.importorskip("SimpleITK")
    fixed = _ome(tmp_path / "f.ome.tif", camera, 0.5)
    moving = _ome(tmp_path / "m.ome.tif", make_moving(camera, KNOWN), 0.5)
    out, t = tmp_path / "w.ome.tif", tmp_path / "t.json"
    done = invoke("register", fixed, moving, "-o", out, "--transform", t, "--report", tmp_path / "r.json")
    assert done.exit_code == 0, done.output
    assert ome_pixel_size(out) == pytest.approx((0.5, 0.5))
    assert json.loads((tmp_path / "r.json").read_text())["shift"]["unit"] == "µm"
    assert invoke("transform", "export", t, "-o", tmp_path / "t.tfm", "--physical").exit_code == 0
    itk = sitk.ReadTransform(str(tmp_path / "t.tfm"))
    ours = Transform.load(t).inverse_points(PROBE)
    theirs = np.array([itk.TransformPoint(tuple(p * 0.5)) for p in PROBE]) / 0.5
    np.testing.assert_allclose(theirs, ours, atol=0.01)


def test_export_physical_needs_recorded_pixel_sizes(tmp_path: Path, registered: Path) -> None:
    done = invoke("transform", "export", registered, "-o", tmp_path / "t.tfm", "--physical")
    assert done.exit_code == 2 and "--physical" in done.output and "t.json" in done.output
    assert not (tmp_path / "t.tfm").exists()


def test_export_refuses_to_overwrite_the_field_beside_it(tmp_path: Path) -> None:
    homography = KNOWN + np.array([[0, 0, 0], [0, 0, 0], [1e-4, -5e-5, 0]])
    Transform(homography, "homography", (64, 80), (64, 80)).save(tmp_path / "h.json")
    (tmp_path / "t_field.mha").write_text("keep", encoding="utf-8")
    done = invoke("transform", "export", tmp_path / "h.json", "-o", tmp_path / "t.tfm")
    assert done.exit_code == 2 and "t_field.mha" in done.output
    assert (tmp_path / "t_field.mha").read_text(encoding="utf-8") == "keep"
    assert invoke("transform", "export", tmp_path / "h.json", "-o", tmp_path / "t.tfm", "-f").exit_code == 0
    assert (tmp_path / "t_field.mha").read_bytes().startswith(b"ObjectType")
