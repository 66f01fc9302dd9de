"""Exported transforms read by the other tools themselves: SimpleITK's ReadTransform and Resample,
cv2.FileStorage and cv2.remap; the table of formats by suffix."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from register_cases import KNOWN

from register.errors import RegisterError
from register.export import EXPORT_FORMATS, ExportOptions, export_transform, field_path
from register.local_models.tps import ThinPlateSpline
from register.transform import Transform
from register.warp import remap_maps

SIZE = (400, 500)
PERSPECTIVE = np.array([[0.95, -0.08, 20.0], [0.06, 1.02, -8.0], [2e-4, -1e-4, 1.0]])
PHYSICAL = ExportOptions(
    fixed_spacing=(0.5, 0.25), moving_spacing=(2.0, 1.5), fixed_origin=(10.0, -5.0), moving_origin=(3.0, 4.0)
)


def spline() -> ThinPlateSpline:
    rng = np.random.default_rng(0)
    q = rng.uniform(0, 500, (400, 2))
    return ThinPlateSpline.fit(KNOWN, q, 4 * np.c_[np.sin(q[:, 1] / 41), np.cos(q[:, 0] / 41)], 1.0, 6.4, 2.5)


TRANSFORMS = {
    "affine": lambda: Transform(KNOWN, "affine", SIZE, (420, 480)),
    "homography": lambda: Transform(PERSPECTIVE, "homography", SIZE, (380, 520)),
    "spline": lambda: Transform(KNOWN, "affine", SIZE, SIZE, spline()),
    "inverted spline": lambda: Transform(KNOWN, "affine", SIZE, SIZE, spline()).inverse(),
}
#: How far (moving pixels) ITK's transform may lie from our inverse: the affine is exact, a field is
#: bilinear between its grid points.
ITK_TOLERANCE = {"affine": 0.01, "homography": 0.05, "spline": 0.05, "inverted spline": 0.05}


@pytest.fixture(params=list(TRANSFORMS))
def case(request) -> tuple[str, Transform]:
    return request.param, TRANSFORMS[request.param]()


def physical(options: ExportOptions, which: str, xy: np.ndarray) -> np.ndarray:
    m = options.physical(which)
    return xy @ m[:2, :2].T + m[:2, 2]


@pytest.mark.parametrize("options", [ExportOptions(), PHYSICAL], ids=["pixels", "physical"])
def test_simpleitk_reads_the_tfm_and_maps_fixed_points_to_moving_points(tmp_path, case, options):
    sitk = pytest.importorskip("SimpleITK")
    name, transform = case
    files = export_transform(transform, tmp_path / "t.tfm", options)
    itk = sitk.ReadTransform(str(files[0]))
    assert itk.GetName() == ("AffineTransform" if name == "affine" else "DisplacementFieldTransform")
    xf = np.random.default_rng(3).uniform(2, 395, (300, 2))
    grid = np.array([[0.0, 0.0], [8.0, 16.0], [496.0, 392.0]])  # grid points of the field (step 8)
    for points in (xf, grid):
        got = np.array([itk.TransformPoint(tuple(p)) for p in physical(options, "fixed", points)])
        want = physical(options, "moving", transform.inverse_points(points))
        err = np.abs(got - want) / np.diag(options.physical("moving"))[:2]
        assert err.max() < ITK_TOLERANCE[name]
    if name != "affine":  # the field beside it, as a displacement image
        assert files[1] == field_path(tmp_path / "t.tfm")
        image = sitk.ReadImage(str(files[1]))
        field = sitk.DisplacementFieldTransform(sitk.Cast(image, sitk.sitkVectorFloat64))
        got = np.array([field.TransformPoint(tuple(p)) for p in physical(options, "fixed", xf)])
        want = physical(options, "moving", transform.inverse_points(xf))
        assert (np.abs(got - want) / np.diag(options.physical("moving"))[:2]).max() < ITK_TOLERANCE[name]


def test_simpleitk_resample_matches_our_warp(tmp_path, camera, case):
    sitk = pytest.importorskip("SimpleITK")
    _, transform = case
    moving = np.ascontiguousarray(camera[: transform.moving_size[0], : transform.moving_size[1]])
    files = export_transform(transform, tmp_path / "t.txt")
    reference = sitk.Image(transform.fixed_size[1], transform.fixed_size[0], sitk.sitkUInt8)
    itk = sitk.Resample(
        sitk.GetImageFromArray(moving), reference, sitk.ReadTransform(str(files[0])), sitk.sitkLinear, 0
    )
    theirs = sitk.GetArrayFromImage(itk).astype(int)
    ours = transform.warp(moving).astype(int)
    inside = transform.warp(np.full_like(moving, 255)) == 255
    inside = (
        cv2.erode(inside.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    )  # ITK and OpenCV borders differ
    close = np.abs(theirs - ours)[inside] <= 1
    assert inside.mean() > 0.5 and close.mean() >= 0.99


def test_opencv_filestorage_reads_back(tmp_path, camera, case):
    _, transform = case
    for suffix in (".yml", ".yaml", ".xml"):
        path = tmp_path / f"t{suffix}"
        export_transform(transform, path)
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        assert fs.getNode("model").string() == transform.model
        assert tuple(fs.getNode("fixed_size").mat().ravel()) == transform.fixed_size
        assert tuple(fs.getNode("moving_size").mat().ravel()) == transform.moving_size
        matrix = fs.getNode("matrix").mat()
        if transform.local is None:
            np.testing.assert_allclose(matrix, transform.matrix / transform.matrix[2, 2], atol=1e-12)
            assert fs.getNode("local").string() == "none"
            continue
        step = int(fs.getNode("map_step").real())
        grid = np.dstack([fs.getNode("map_x").mat(), fs.getNode("map_y").mat()])
        map_x, map_y = remap_maps(grid, step, (0, SIZE[0]), (0, SIZE[1]))
        warped = cv2.remap(camera[: SIZE[0], : SIZE[1]], map_x, map_y, cv2.INTER_LINEAR)
        np.testing.assert_array_equal(warped, transform.warp(camera[: SIZE[0], : SIZE[1]]))


def test_full_opencv_maps_are_remap_ready(tmp_path, camera):
    transform = TRANSFORMS["spline"]()
    export_transform(transform, tmp_path / "t.yml", ExportOptions(map_step=1))
    fs = cv2.FileStorage(str(tmp_path / "t.yml"), cv2.FILE_STORAGE_READ)
    map_x, map_y = fs.getNode("map_x").mat(), fs.getNode("map_y").mat()
    assert map_x.shape == SIZE and map_x.dtype == np.float32
    xf = np.random.default_rng(5).integers(40, 360, (50, 2))
    back = transform.map_points(
        np.c_[map_x[xf[:, 1], xf[:, 0]], map_y[xf[:, 1], xf[:, 0]]].astype(np.float64)
    )
    assert np.abs(back - xf).max() < 0.02


def test_unknown_suffixes_and_options_are_refused(tmp_path):
    transform = TRANSFORMS["affine"]()
    with pytest.raises(RegisterError, match=r"\.tfm, \.txt, \.yml, \.yaml, \.xml"):
        export_transform(transform, tmp_path / "t.mat")
    assert set(EXPORT_FORMATS) == {".tfm", ".txt", ".yml", ".yaml", ".xml"}
    with pytest.raises(RegisterError, match="fixed_spacing"):
        ExportOptions(fixed_spacing=(0.0, 1.0))
    with pytest.raises(RegisterError, match="field_step"):
        ExportOptions(field_step=0)


@pytest.mark.parametrize(
    ("transform", "options"),
    [
        (
            Transform(
                np.array([[1.0, 0.1, 5.0], [-0.05, 0.9, 3.0], [8e-4, 5e-4, 1.0]]), "homography", SIZE, SIZE
            ),
            None,
        ),
        (TRANSFORMS["spline"](), ExportOptions(field_step=2)),
    ],
    ids=["strong homography", "spline, 2 px field"],
)
def test_the_field_is_refined_until_bilinear_reproduces_the_mapping(tmp_path, transform, options):
    """Between grid points (cell centres, the worst place) ITK's field is within 0.01 px of the mapping."""
    sitk = pytest.importorskip("SimpleITK")
    itk = sitk.ReadTransform(str(export_transform(transform, tmp_path / "t.tfm", options)[0]))
    step = 8 if options is None else 2
    gy, gx = np.mgrid[0 : SIZE[0] - step : 24, 0 : SIZE[1] - step : 24] + step / 2
    xf = np.c_[gx.ravel(), gy.ravel()] + 0.37 * step  # not aligned with any grid of the refinement
    got = np.array([itk.TransformPoint(tuple(p)) for p in xf])
    assert np.abs(got - transform.inverse_points(xf)).max() < 0.012
    spacing = itk.GetFixedParameters()[4:6]
    assert max(spacing) < 8  # finer than the warp's grid: the refinement (or the option) took it
