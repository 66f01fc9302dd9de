from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import pytest
import threadpoolctl
from hypothesis import event, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

import ahfd
from ahfd import AHFDConfig, AHFDError, InvalidImageError, InvalidMaskError, MatchConfig
from ahfd.config import DESCRIPTORS
from ahfd.pipeline import extract_at
from ahfd.preprocess import estimate_noise

FIELDS = ("xy", "scale", "angle", "response", "branch", "descriptors")
BINARY = AHFDConfig.from_options(descriptor="binary")


@pytest.fixture(scope="module")
def features(camera):
    return ahfd.extract(camera)


def _shared_fraction(a, b, tol=0.5):
    """Fraction of a's keypoints that b has at the same place (within tol px) and scale."""
    if len(a) == 0 or len(b) == 0:
        return 0.0
    d, j = cKDTree(b.xy).query(a.xy)
    return float(np.mean((d < tol) & (np.abs(np.log(b.scale[j] / a.scale)) < 0.05)))


@pytest.mark.parametrize(
    ("config", "width", "dtype"), [(None, 64, np.float32), (BINARY, 32, np.uint8)], ids=["surf", "binary"]
)
@pytest.mark.parametrize("value", [0, 128, 255])
def test_constant_image_gives_typed_empty_features(config, width, dtype, value):
    f = ahfd.extract(np.full((80, 100), value, np.uint8), config)
    assert len(f) == 0
    assert f.xy.shape == (0, 2) and f.xy.dtype == np.float32
    for name in ("scale", "angle", "response"):
        assert getattr(f, name).shape == (0,) and getattr(f, name).dtype == np.float32
    assert f.branch.shape == (0,) and f.branch.dtype == np.uint8
    assert f.descriptors.shape == (0, width) and f.descriptors.dtype == dtype
    assert f.keypoints() == [] and f.counts() == {"corner": 0, "blob": 0}
    assert f.adaptive.blocks_selected == 0 and f.adaptive.blocks_total == 3 * 4


def test_features_have_documented_shapes_and_ranges(features, camera):
    f = features
    n = len(f)
    assert n > 100
    assert f.xy.shape == (n, 2) and f.xy.dtype == np.float32
    assert np.all((f.xy >= 0) & (f.xy <= np.array(camera.shape[::-1]) - 1))
    assert np.all(f.scale > 0)
    assert np.all((f.response > 0) & (f.response <= 1))
    assert set(np.unique(f.branch).tolist()) == {ahfd.CORNER, ahfd.BLOB}
    assert f.norm == cv2.NORM_L2 and f.image_size == camera.shape


def test_angles_are_in_opencv_degree_range(features):
    assert np.all((features.angle >= 0) & (features.angle <= 360))
    assert np.ptp(features.angle) > 180  # not all upright


def test_features_are_strongest_first(features):
    assert np.all(np.diff(features.response) <= 0)


def test_descriptors_are_unit_length(features):
    assert features.descriptors.shape == (len(features), 64) and features.descriptors.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(features.descriptors, axis=1), 1.0, atol=1e-5)


def test_counts_split_by_branch(features):
    counts = features.counts()
    assert counts["blob"] == np.count_nonzero(features.branch == ahfd.BLOB)
    assert counts["corner"] + counts["blob"] == len(features)


def test_adaptive_reports_the_noise_and_blocks(features, camera):
    a = features.adaptive
    assert a.noise_sigma == pytest.approx(estimate_noise(camera.astype(np.float32) / 255), rel=1e-4)
    assert a.smoothing_sigma == pytest.approx(min(2.5, 60 * a.noise_sigma), rel=1e-4)
    assert a.contrast == "clahe" and a.blocks_total == 8 * 8 and 0 < a.blocks_selected <= 64


def test_noisier_image_gets_more_smoothing(camera, rng):
    noisy = np.clip(camera / 255.0 + rng.normal(0, 0.03, camera.shape), 0, 1).astype(np.float32)
    clean, dirty = ahfd.extract(camera).adaptive, ahfd.extract(noisy).adaptive
    assert dirty.noise_sigma == pytest.approx(np.hypot(clean.noise_sigma, 0.03), rel=0.15)
    assert dirty.smoothing_sigma > clean.smoothing_sigma


def test_max_keypoints_is_respected(camera):
    assert 0 < len(ahfd.extract(camera, AHFDConfig.from_options(max_keypoints=25))) <= 25


def test_binary_descriptor_option(camera):
    f = ahfd.extract(camera, BINARY)
    assert len(f) > 0 and f.descriptors.shape == (len(f), 32) and f.descriptors.dtype == np.uint8
    assert f.norm == cv2.NORM_HAMMING


@pytest.mark.parametrize(
    "convert",
    [
        lambda u8: u8.astype(np.uint16) * 257,
        lambda u8: u8.astype(np.float32) / 255,
        lambda u8: u8.astype(np.float64) / 255,
    ],
    ids=["uint16", "float32", "float64"],
)
def test_dtypes_of_the_same_picture_give_the_same_keypoints(camera, features, convert):
    other = ahfd.extract(convert(camera))
    assert abs(len(other) - len(features)) <= 0.02 * len(features)
    assert _shared_fraction(features, other) > 0.95


def test_bgr_gives_nearly_the_keypoints_of_its_grey(astronaut_bgr):
    grey = cv2.cvtColor(astronaut_bgr, cv2.COLOR_BGR2GRAY)
    assert _shared_fraction(ahfd.extract(grey), ahfd.extract(astronaut_bgr)) > 0.8


def test_bgra_and_single_channel_equal_their_plain_versions(astronaut_bgr, camera, features):
    bgr = ahfd.extract(astronaut_bgr)
    bgra = ahfd.extract(cv2.cvtColor(astronaut_bgr, cv2.COLOR_BGR2BGRA))
    np.testing.assert_allclose(bgra.xy, bgr.xy, rtol=0, atol=1e-3)
    np.testing.assert_array_equal(ahfd.extract(camera[:, :, None]).descriptors, features.descriptors)


def test_mask_restricts_keypoints_to_the_mask(camera):
    mask = np.zeros(camera.shape, np.uint8)
    cv2.circle(mask, (128, 128), 80, 255, -1)
    f = ahfd.extract(camera, mask=mask)
    col, row = np.rint(f.xy).astype(int).T
    assert len(f) > 0 and np.all(mask[row, col] > 0)
    g = ahfd.extract(camera, mask=mask.astype(bool))
    np.testing.assert_array_equal(f.xy, g.xy)


def test_empty_mask_gives_no_keypoints(camera):
    f = ahfd.extract(camera, mask=np.zeros(camera.shape, bool))
    assert len(f) == 0 and f.descriptors.shape == (0, 64)


def test_mask_of_the_wrong_size_is_rejected(camera):
    with pytest.raises(InvalidMaskError, match=r"shape \(128, 128\) does not match the image \(256, 256\)"):
        ahfd.extract(camera, mask=np.ones((128, 128), np.uint8))


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.zeros((8, 8), np.uint8), "8x8 px is smaller"),
        (np.zeros((32, 32, 2), np.uint8), "is not an image"),
        (np.full((32, 32), np.nan), "NaN or infinite"),
        (np.zeros((32, 32), np.int64), "dtype int64 is not supported"),
        ([[1, 2], [3, 4]], "expected a numpy array"),
    ],
)
def test_extract_rejects_bad_images(image, message):
    with pytest.raises(InvalidImageError, match=message):
        ahfd.extract(image)


def test_extraction_is_deterministic(camera, features):
    again = ahfd.extract(camera)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(again, name), getattr(features, name))


@pytest.mark.parametrize("config", [None, BINARY], ids=["surf", "binary"])
def test_results_do_not_depend_on_the_thread_count(astronaut_bgr, config, restore_threads):
    default = ahfd.extract(astronaut_bgr, config)
    cv2.setNumThreads(1)
    serial = ahfd.extract(astronaut_bgr, config)
    cv2.setNumThreads(restore_threads)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(serial, name), getattr(default, name))


def test_extract_at_describes_the_given_points(camera, features):
    f = extract_at(camera, features.xy[:40], features.scale[:40])
    np.testing.assert_array_equal(f.xy, features.xy[:40])
    np.testing.assert_array_equal(f.branch, ahfd.BLOB)
    np.testing.assert_array_equal(f.response, 1.0)
    assert f.adaptive is not None and np.isnan(f.adaptive.entropy_threshold)
    np.testing.assert_allclose(f.descriptors, features.descriptors[:40], atol=1e-5)


def _rotated_pairs(f, g, width):
    """Index pairs (i in f, j in g) of keypoints that np.rot90 maps onto each other."""
    back = np.stack([width - 1 - g.xy[:, 1], g.xy[:, 0]], axis=1)  # g's points in f's frame
    d, i = cKDTree(f.xy).query(back)
    ok = (d < 0.5) & (np.abs(np.log(f.scale[i] / g.scale)) < 0.05) & (f.branch[i] == g.branch)
    return i[ok], np.nonzero(ok)[0]


def test_rot90_shifts_keypoint_angles_by_90_degrees(camera, features):
    rotated = ahfd.extract(np.ascontiguousarray(np.rot90(camera)))
    i, j = _rotated_pairs(features, rotated, camera.shape[1])
    assert len(i) > 0.8 * len(features)
    d = np.mod(rotated.angle[j] - (features.angle[i] - 90.0), 360.0)
    d = np.minimum(d, 360.0 - d)
    assert np.mean(d < 10.0) > 0.9
    descriptor_distance = np.linalg.norm(rotated.descriptors[j] - features.descriptors[i], axis=1)
    assert np.median(descriptor_distance) < 0.1


@pytest.fixture(scope="module")
def warped_pair(astronaut_gray_384, similarity_homography):
    h, w = astronaut_gray_384.shape
    homography = similarity_homography(w, h, 30.0, 0.8)
    return astronaut_gray_384, cv2.warpPerspective(astronaut_gray_384, homography, (w, h)), homography


@pytest.mark.parametrize("config", [None, BINARY], ids=["surf", "binary"])
def test_rotation_and_scale_recover_the_homography(warped_pair, config, fit_homography, corner_error):
    image1, image2, truth = warped_pair
    f1, f2 = ahfd.extract(image1, config), ahfd.extract(image2, config)
    m = ahfd.match(f1, f2, MatchConfig(ratio=0.8))
    estimate, inliers = fit_homography(*m.points(f1, f2))
    assert inliers >= 30
    assert corner_error(estimate, truth, *image1.shape[::-1]) < 2.0


def test_surf_baseline_recovers_the_homography(warped_pair, fit_homography, corner_error):
    image1, image2, truth = warped_pair
    surf = ahfd.SURF()
    k1, d1 = surf.detectAndCompute(image1, None)
    k2, d2 = surf.detectAndCompute(image2, None)
    m = ahfd.match_descriptors(d1, d2, surf.defaultNorm(), MatchConfig(ratio=0.8))
    p1 = np.float32([k1[q].pt for q in m.query])
    p2 = np.float32([k2[t].pt for t in m.train])
    estimate, inliers = fit_homography(p1, p2)
    assert inliers >= 30
    assert corner_error(estimate, truth, *image1.shape[::-1]) < 2.0


def test_extract_leaves_the_blas_thread_setting_as_it_was(camera):
    def blas_threads():
        return [
            (p["filepath"], p["num_threads"])
            for p in threadpoolctl.threadpool_info()
            if p["user_api"] == "blas"
        ]

    before = blas_threads()
    ahfd.extract(camera)
    assert blas_threads() == before


def test_concurrent_extractions_equal_serial_ones(camera, astronaut_bgr):
    images = [camera, astronaut_bgr, np.ascontiguousarray(camera[::-1])]
    serial = [ahfd.extract(im) for im in images]
    with ThreadPoolExecutor(3) as pool:
        parallel = list(pool.map(ahfd.extract, images * 2))
    for expected, got in zip(serial * 2, parallel, strict=True):
        np.testing.assert_array_equal(got.xy, expected.xy)
        np.testing.assert_array_equal(got.descriptors, expected.descriptors)


@pytest.mark.parametrize("shape", [(16, 16), (16, 300), (300, 16), (31, 47, 3)])
def test_the_smallest_images_are_processed(rng, shape):
    image = (rng.random(shape) * 255).astype(np.uint8)
    f = ahfd.extract(image)
    assert len(f) > 0 and f.descriptors.shape == (len(f), 64)
    assert np.all((f.xy >= 0) & (f.xy <= np.array(shape[1::-1]) - 1))


def test_fused_orientation_and_descriptor_tasks_equal_the_separate_stages(camera):
    from ahfd.describe import IntensityPyramid, orientations, surf_descriptors
    from ahfd.pipeline import describe
    from ahfd.preprocess import preprocess

    pre = preprocess(ahfd.image.to_gray_float(camera))
    det = ahfd.detect.detect(pre.image_u8, pre.image_u8)
    f = describe(pre, det.xy, det.scale, det.response, det.branch)
    pyr = IntensityPyramid(pre.image)
    angle = orientations(pyr, det.xy, det.scale)
    np.testing.assert_allclose(f.angle, angle, rtol=0, atol=1e-4)
    separate = surf_descriptors(pyr, det.xy, det.scale, angle)
    np.testing.assert_allclose(f.descriptors, separate, rtol=0, atol=1e-6)


def test_contrast_none_runs_the_blob_branch_on_the_float_image(camera):
    f = ahfd.extract(camera, ahfd.AHFDConfig.from_options(contrast="none"))
    assert len(f) > 100


# Property test: whatever array comes in (dtype, layout, size, channels, values), extract
# returns Features or raises an AHFDError, and valid images always give Features.

_RANGES = {np.uint8: 255, np.uint16: 65535, np.float32: 1.0, np.float64: 1.0}


def _pattern(kind, shape, gen):
    """Values in [0, 1] of the given shape: noise, blobs a few pixels wide, constant or a ramp."""
    h, w = shape[:2]
    if kind == "noise" or min(h, w) == 0:
        return gen.random(shape)
    if kind == "blobs":  # a coarse random grid, upsampled
        plane = cv2.resize(
            gen.random((max(h // 6, 1), max(w // 6, 1))), (w, h), interpolation=cv2.INTER_CUBIC
        )
    elif kind == "constant":
        plane = np.full((h, w), gen.random())
    else:
        plane = np.broadcast_to(np.linspace(0.0, 1.0, w), (h, w))
    return np.broadcast_to(plane.reshape(plane.shape + (1,) * (len(shape) - 2)), shape)


@st.composite
def _images(draw):
    dtype = draw(st.sampled_from(list(_RANGES)))
    side = st.integers(16, 64) | st.integers(0, 20)  # valid sizes, and too small ones
    h, w = draw(side), draw(side)
    channels = draw(st.sampled_from([None, None, 1, 3, 4, 2]))
    shape = (h, w) if channels is None else (h, w, channels)
    gen = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    values = _pattern(draw(st.sampled_from(["noise", "blobs", "constant", "ramp"])), shape, gen)
    if dtype in (np.float32, np.float64):
        # Beyond [0, 1] (stretched) and non-finite values (rejected) too.
        values = values * draw(st.sampled_from([1.0, 300.0, -2.0, 1e-30, 1e30, 1e300]))
        values = values + draw(st.sampled_from([0.0, -0.5]))
        if values.size and draw(st.integers(0, 3)) == 0:
            values.flat[gen.integers(values.size)] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        with np.errstate(over="ignore"):  # float32 overflows to inf: rejected
            image = values.astype(dtype)
    else:
        image = np.rint(values * _RANGES[dtype]).astype(dtype)
    layout = draw(st.sampled_from(["C", "F", "reversed", "strided"]))
    if layout == "F":
        image = np.asfortranarray(image)
    elif layout == "reversed":
        image = image[::-1, ::-1]
    elif layout == "strided":  # every other pixel of an image twice the size
        image = np.repeat(np.repeat(image, 2, axis=0), 2, axis=1)[::2, ::2]
    return image


def _valid(image):
    channels_ok = image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3, 4))
    finite = image.dtype.kind != "f" or bool(np.isfinite(image).all())
    return channels_ok and finite and min(image.shape[:2]) >= 16


@settings(max_examples=80, deadline=None, database=None, derandomize=True)
@given(_images(), st.sampled_from(DESCRIPTORS), st.booleans())
def test_any_array_gives_features_or_an_ahfd_error(image, descriptor, upright):
    config = AHFDConfig.from_options(descriptor=descriptor, upright=upright)
    try:
        f = ahfd.extract(image, config)
    except AHFDError as error:
        event(type(error).__name__)
        assert not _valid(image)
        return
    event("features" if len(f) else "no features")
    assert _valid(image)
    n = len(f)
    assert f.xy.shape == (n, 2) and f.scale.shape == f.angle.shape == f.response.shape == (n,)
    assert f.descriptors.shape[0] == n and f.image_size == image.shape[:2]
    assert np.isfinite(f.xy).all() and np.isfinite(f.descriptors.astype(np.float64)).all()
