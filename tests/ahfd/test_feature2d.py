import cv2
import numpy as np
import pytest

import ahfd
from ahfd import AHFD, SURF, AHFDConfig, InvalidImageError, InvalidMaskError, InvalidParameterError

BLANK = np.zeros((64, 64), np.uint8)


@pytest.fixture(scope="module")
def detector():
    return AHFD()


@pytest.fixture(scope="module")
def camera_features(detector, camera):
    return detector.extract(camera)


@pytest.fixture(scope="module")
def camera_keypoints(detector, camera):
    return detector.detectAndCompute(camera, None)


def test_detect_returns_a_tuple_of_cv2_keypoints(detector, camera):
    keypoints = detector.detect(camera)
    assert isinstance(keypoints, tuple) and len(keypoints) > 0
    assert all(isinstance(k, cv2.KeyPoint) for k in keypoints)


def test_keypoints_carry_the_features(camera_features, camera_keypoints):
    keypoints, descriptors = camera_keypoints
    f = camera_features
    np.testing.assert_allclose([k.pt for k in keypoints], f.xy, atol=1e-4)
    np.testing.assert_allclose([k.size for k in keypoints], 7.5 * f.scale, rtol=1e-5)
    np.testing.assert_array_equal([k.class_id for k in keypoints], f.branch)
    np.testing.assert_allclose([k.angle for k in keypoints], f.angle, atol=1e-4)
    np.testing.assert_allclose([k.response for k in keypoints], f.response, atol=1e-6)
    np.testing.assert_array_equal(descriptors, f.descriptors)


def test_detect_equals_the_keypoints_of_detect_and_compute(detector, camera, camera_keypoints):
    assert [k.pt for k in detector.detect(camera)] == [k.pt for k in camera_keypoints[0]]


@pytest.mark.parametrize(
    ("det", "width", "dtype"),
    [(AHFD(), 64, np.float32), (AHFD(descriptor="binary"), 32, np.uint8), (SURF(), 64, np.float32)],
    ids=["ahfd", "ahfd-binary", "surf"],
)
def test_blank_image_gives_no_keypoints_and_empty_descriptors(det, width, dtype):
    keypoints, descriptors = det.detectAndCompute(BLANK, None)
    assert keypoints == ()
    assert descriptors.shape == (0, width) and descriptors.dtype == dtype
    assert det.detect(BLANK) == ()


@pytest.mark.parametrize(
    ("det", "norm", "size", "cv_type"),
    [
        (AHFD(), cv2.NORM_L2, 64, cv2.CV_32F),
        (AHFD(descriptor="binary"), cv2.NORM_HAMMING, 32, cv2.CV_8U),
        (AHFD(descriptor="binary", binary_bits=512), cv2.NORM_HAMMING, 64, cv2.CV_8U),
        (SURF(), cv2.NORM_L2, 64, cv2.CV_32F),
    ],
    ids=["ahfd", "binary256", "binary512", "surf"],
)
def test_norm_size_and_type_describe_the_descriptors(det, norm, size, cv_type, camera):
    assert det.defaultNorm() == det.norm == norm
    assert det.descriptorSize() == size and det.descriptorType() == cv_type
    _, descriptors = det.detectAndCompute(camera, None)
    assert descriptors.shape[1] == size and descriptors.dtype == (
        np.uint8 if cv_type == cv2.CV_8U else np.float32
    )


def test_default_names_follow_opencv():
    assert AHFD().getDefaultName() == "Feature2D.AHFD" and SURF().getDefaultName() == "Feature2D.SURF"


@pytest.fixture(scope="module")
def sift_keypoints(camera):
    return cv2.SIFT_create(200).detect(camera, None)


def test_compute_describes_keypoints_of_another_detector(detector, camera, sift_keypoints):
    keypoints, descriptors = detector.compute(camera, sift_keypoints)
    assert len(keypoints) == len(sift_keypoints) > 0
    assert descriptors.shape == (len(sift_keypoints), 64) and descriptors.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(descriptors, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose([k.pt for k in keypoints], [k.pt for k in sift_keypoints], atol=1e-4)
    np.testing.assert_allclose([k.size for k in keypoints], [k.size for k in sift_keypoints], rtol=1e-5)
    assert {k.class_id for k in keypoints} == {ahfd.BLOB}


def test_compute_gives_the_same_descriptors_as_detect_and_compute(detector, camera, camera_keypoints):
    keypoints, descriptors = camera_keypoints
    blobs = [k for k in keypoints if k.class_id == ahfd.BLOB][:50]
    _, recomputed = detector.compute(camera, blobs)
    expected = descriptors[[i for i, k in enumerate(keypoints) if k.class_id == ahfd.BLOB][:50]]
    np.testing.assert_allclose(recomputed, expected, atol=1e-5)


@pytest.mark.parametrize("det", [AHFD(), AHFD(descriptor="binary"), SURF()], ids=["ahfd", "binary", "surf"])
def test_compute_of_no_keypoints_is_empty(det, camera):
    keypoints, descriptors = det.compute(camera, [])
    assert keypoints == () and descriptors.shape == (0, det.descriptorSize())


@pytest.mark.parametrize("det", [AHFD(), SURF()], ids=["ahfd", "surf"])
def test_compute_rejects_keypoints_without_size(det, camera):
    with pytest.raises(InvalidParameterError, match="positive size"):
        det.compute(camera, [cv2.KeyPoint(50, 50, 0)])


def _correct_fraction(k1, k2, matches, width):
    p1 = np.float32([k1[m.queryIdx].pt for m in matches])
    p2 = np.float32([k2[m.trainIdx].pt for m in matches])
    expected = np.stack([p1[:, 1], width - 1 - p1[:, 0]], axis=1)  # np.rot90
    return np.mean(np.linalg.norm(expected - p2, axis=1) < 2.0)


@pytest.mark.parametrize("det", [AHFD(), AHFD(descriptor="binary"), SURF()], ids=["ahfd", "binary", "surf"])
def test_results_match_with_cv2_bfmatcher(det, camera):
    rotated = np.ascontiguousarray(np.rot90(camera))
    k1, d1 = det.detectAndCompute(camera, None)
    k2, d2 = det.detectAndCompute(rotated, None)
    matches = cv2.BFMatcher(det.defaultNorm(), crossCheck=True).match(d1, d2)
    assert len(matches) > 50
    assert _correct_fraction(k1, k2, matches, camera.shape[1]) > 0.9


def test_mask_restricts_detection(detector, camera):
    mask = np.zeros(camera.shape, np.uint8)
    mask[:, 128:] = 255
    keypoints, _ = detector.detectAndCompute(camera, mask)
    assert len(keypoints) > 0 and min(k.pt[0] for k in keypoints) >= 127.5


def test_surf_mask_restricts_detection(camera):
    mask = np.zeros(camera.shape, np.uint8)
    mask[:128] = 1
    keypoints = SURF().detect(camera, mask)
    assert len(keypoints) > 0 and max(k.pt[1] for k in keypoints) <= 127.5


@pytest.mark.parametrize("det", [AHFD(), SURF()], ids=["ahfd", "surf"])
def test_bad_image_and_mask_raise(det):
    with pytest.raises(InvalidImageError, match="smaller than the smallest filter"):
        det.detect(np.zeros((10, 64), np.uint8))
    with pytest.raises(InvalidMaskError, match="does not match the image"):
        det.detect(BLANK, np.ones((32, 32), np.uint8))


def test_unknown_option_suggests_the_close_name():
    with pytest.raises(InvalidParameterError, match=r"did you mean max_keypoints"):
        AHFD(max_keypoint=100)
    with pytest.raises(InvalidParameterError, match=r"did you mean hessian_threshold"):
        AHFD(hessian_treshold=1e-4)


def test_options_override_the_given_config():
    det = AHFD(AHFDConfig.from_options(max_keypoints=10, corners="harris"), max_keypoints=20)
    assert det.config.entropy.max_keypoints == 20 and det.config.detect.corners == "harris"


def test_repr_lists_only_changed_options():
    assert repr(AHFD()) == "AHFD()"
    assert (
        repr(AHFD(max_keypoints=500, descriptor="binary")) == "AHFD(max_keypoints=500, descriptor='binary')"
    )


@pytest.mark.parametrize(
    "options",
    [
        {"hessian_threshold": -1.0},
        {"hessian_threshold": float("nan")},  # was taken, and then kept no blob
        {"hessian_threshold": 1e300},
        {"octaves": 0},
        {"octave_layers": 0},
    ],
    ids=["negative", "nan", "huge", "octaves", "layers"],
)
def test_surf_rejects_invalid_parameters(options):
    with pytest.raises(InvalidParameterError, match=r"SURF\(.*\): use a threshold of 0\.\.65025"):
        SURF(**options)


@pytest.mark.parametrize("det", [AHFD(upright=True), SURF(upright=True)], ids=["ahfd", "surf"])
def test_upright_keypoints_have_zero_angle(det, camera):
    keypoints = det.detect(camera)
    assert len(keypoints) > 0 and all(k.angle == 0.0 for k in keypoints)


def test_surf_keypoints_are_strongest_first(camera):
    responses = [k.response for k in SURF().detect(camera)]
    assert len(responses) > 10 and responses == sorted(responses, reverse=True)


def test_compute_drops_keypoints_it_cannot_describe_as_opencv_does() -> None:
    image = (np.random.default_rng(3).random((96, 128)) * 255).astype(np.uint8)
    good = [cv2.KeyPoint(40.0, 50.0, 12.0), cv2.KeyPoint(100.5, 20.25, 15.0)]
    bad = [
        cv2.KeyPoint(float("nan"), 30.0, 12.0),
        cv2.KeyPoint(20.0, float("inf"), 12.0),
        cv2.KeyPoint(-3.0, 30.0, 12.0),
        cv2.KeyPoint(60.0, 96.5, 12.0),
    ]
    for detector in (ahfd.AHFD(), ahfd.SURF()):
        kept, desc = detector.compute(image, [bad[0], good[0], *bad[1:], good[1]])
        assert [(k.pt[0], k.pt[1]) for k in kept] == [(40.0, 50.0), (100.5, 20.25)]
        assert desc.shape[0] == 2 and np.abs(desc).sum(1).min() > 0
        _, alone = detector.compute(image, good)
        np.testing.assert_allclose(desc, alone, atol=1e-6)
