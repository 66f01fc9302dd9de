"""Known-answer tests of register.register on synthetic pairs with exact transforms."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, corner_error, make_moving

import register
from ahfd.errors import InvalidImageError, InvalidMaskError
from register import RegisterConfig, RegisterError
from register.models import MODELS

#: A modest exact motion of each model of the table.
EXACT = {
    "translation": np.array([[1.0, 0.0, 14.0], [0.0, 1.0, -9.0], [0.0, 0.0, 1.0]]),
    "rigid": np.array([[np.cos(0.1), -np.sin(0.1), 30.0], [np.sin(0.1), np.cos(0.1), -20.0], [0, 0, 1]]),
    "similarity": np.array(
        [
            [0.9 * np.cos(0.1), -0.9 * np.sin(0.1), 40.0],
            [0.9 * np.sin(0.1), 0.9 * np.cos(0.1), 10.0],
            [0, 0, 1],
        ]
    ),
    "affine": KNOWN,
    "homography": np.array([[0.97, -0.1, 24.0], [0.08, 0.99, -12.0], [4e-5, -3e-5, 1.0]]),
}


def test_same_modality_affine_known_answer(camera):
    moving = make_moving(camera, KNOWN)
    r = register.register(camera, moving)
    assert r.status == "ok", r.reasons
    assert r.modality == "same"
    assert corner_error(r.matrix, KNOWN, moving.shape) < 1.0
    assert r.after.ncc > r.before.ncc
    assert r.inliers >= 40 and r.inlier_rmse < 1.5


def test_contrast_inversion_is_found_on_the_multimodal_path(camera):
    moving = 255 - make_moving(camera, KNOWN)
    r = register.register(camera, moving, RegisterConfig(modality="multi"))
    assert r.status in ("ok", "low_confidence")
    assert r.modality == "multi"
    assert corner_error(r.matrix, KNOWN, moving.shape) < 2.0


def test_translation_model_chosen_for_a_pure_shift(camera):
    shift = np.array([[1.0, 0, 17.0], [0, 1.0, -9.0], [0, 0, 1.0]])
    moving = make_moving(camera, shift)
    r = register.register(camera, moving)
    assert r.model == "translation"
    assert np.allclose(r.matrix, shift, atol=0.3)


def test_every_model_of_the_table_has_an_exact_case():
    assert list(EXACT) == list(MODELS)


@pytest.mark.parametrize("model", list(EXACT))
def test_each_model_recovers_its_exact_synthetic_transform(camera, model):
    truth = EXACT[model]
    r = register.register(camera, make_moving(camera, truth), RegisterConfig(model=model))
    assert r.status == "ok" and r.model == model
    assert corner_error(r.matrix, truth, camera.shape) < 1.0


def test_forced_model_is_kept(camera):
    r = register.register(camera, make_moving(camera, KNOWN), RegisterConfig(model="homography"))
    assert r.model == "homography"
    assert corner_error(r.matrix, KNOWN, camera.shape) < 1.5


def test_large_images_are_matched_on_a_pyramid_level(camera):
    big = np.kron(camera, np.ones((2, 2), np.uint8))  # 1024 x 1024
    scale = np.diag([2.0, 2.0, 1.0])
    truth = scale @ KNOWN @ np.linalg.inv(scale)
    r = register.register(big, make_moving(big, truth), RegisterConfig(match_megapix=0.3))
    assert r.scale < 0.6
    assert r.fixed_size == (1024, 1024)
    assert corner_error(r.matrix, truth, big.shape) < 2.5


def test_points_give_tre(camera):
    moving = make_moving(camera, KNOWN)
    pm = np.array([[100.0, 120.0], [300.0, 200.0], [250.0, 400.0]])
    pf = (KNOWN @ np.c_[pm, np.ones(3)].T).T[:, :2]
    r = register.register(camera, moving, points=(pf, pm))
    assert r.tre is not None and r.tre.errors.shape == (3,)
    assert r.tre.median < 1.0
    assert r.tre.rtre == pytest.approx(r.tre.median / np.hypot(512, 512))


def test_constant_images_fail_with_identity_and_a_reason():
    flat = np.full((200, 240), 128, np.uint8)
    r = register.register(flat, flat.copy())
    assert r.status == "failed"
    assert r.reasons
    assert np.array_equal(r.matrix, np.eye(3))
    assert r.inliers == 0 and r.fixed_xy.shape == (0, 2) and r.moving_xy.shape == (0, 2)


def test_unrelated_images_are_not_reported_ok(camera, astronaut_bgr):
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, camera.shape, dtype=np.uint8)
    r = register.register(camera, noise)
    assert r.status != "ok"


def test_deterministic(camera):
    moving = make_moving(camera, KNOWN)
    a, b = register.register(camera, moving), register.register(camera, moving)
    assert np.array_equal(a.matrix, b.matrix) and a.inliers == b.inliers


def test_colour_uint16_and_channel(astronaut_bgr):
    fixed = astronaut_bgr.astype(np.uint16) * 257
    moving = make_moving(fixed, KNOWN)
    r = register.register(fixed, moving, RegisterConfig(channel=1))
    assert corner_error(r.matrix, KNOWN, moving.shape[:2]) < 1.5


def test_bad_inputs_raise_one_family(camera, astronaut_bgr):
    # the images are checked as ahfd.extract checks them (ahfd.image.check_image), with its messages
    with pytest.raises(InvalidImageError, match="fixed: expected a numpy array"):
        register.register("a.png", camera)
    with pytest.raises(InvalidImageError, match=r"moving: shape \(4, 4, 4, 4\) is not an image"):
        register.register(camera, np.zeros((4, 4, 4, 4), np.uint8))
    with pytest.raises(RegisterError, match="channel"):
        register.register(astronaut_bgr, astronaut_bgr, RegisterConfig(channel=3))
    with pytest.raises(RegisterError, match="covers nothing"):
        register.register(camera, camera, fixed_mask=np.zeros_like(camera))
    with pytest.raises(InvalidMaskError):
        register.register(camera, camera, moving_mask=np.ones((3, 3), np.uint8))
    with pytest.raises(RegisterError, match="3 fixed points but 2"):
        register.register(camera, camera, points=(np.zeros((3, 2)), np.zeros((2, 2))))
    with pytest.raises(RegisterError, match="non-finite"):
        register.register(camera, camera, points=(np.full((2, 2), np.nan), np.zeros((2, 2))))
    with pytest.raises(InvalidImageError):
        register.register(camera, np.full((64, 64), np.inf, np.float32))


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("model", "spline"),
        ("modality", "x"),
        ("refine", "mi"),
        ("match_megapix", 0),
        ("min_inliers", 2),
        ("confident_inliers", 5),
        ("guided_radii", (-1.0,)),
        ("guided_radii", 30.0),
        ("channel", 7),
    ],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        RegisterConfig(**{field: value})


def test_images_of_different_sizes_and_matching_scales(camera):
    """Fixed matched on a pyramid level, moving at full size: the scale-back must respect pixel centres."""
    big = cv2.resize(camera, (1024, 1024), interpolation=cv2.INTER_CUBIC)
    scale = np.diag([2.0, 2.0, 1.0])
    truth = scale @ KNOWN  # moving (512 px frame) -> fixed (1024 px frame)
    truth[:2, 2] += 0.5  # pixel centres: x_1024 = 2 x_512 + 0.5
    moving = make_moving(big, truth, size=(400, 380))
    r = register.register(big, moving, RegisterConfig(match_megapix=0.5))
    assert r.scale < 0.75 and r.moving_size == (400, 380)
    assert corner_error(r.matrix, truth, moving.shape) < 1.5


def test_similarity_stays_a_similarity(astronaut_bgr):
    c, s_ = 1.05 * np.cos(0.12), 1.05 * np.sin(0.12)
    sim = np.array([[c, -s_, 20.0], [s_, c, -15.0], [0.0, 0.0, 1.0]])
    r = register.register(astronaut_bgr, make_moving(astronaut_bgr, sim), RegisterConfig(model="similarity"))
    a = r.matrix
    assert r.model == "similarity"
    assert abs(a[0, 0] - a[1, 1]) < 1e-9 and abs(a[0, 1] + a[1, 0]) < 1e-9


def test_a_model_asked_for_that_the_correspondences_reject_is_not_ok(camera):
    """KNOWN has a shear: a similarity fits part of the image only, and GRIC says so."""
    moving = make_moving(camera, KNOWN)
    asked = register.register(camera, moving, RegisterConfig(model="similarity"))
    assert asked.status == "low_confidence" and asked.model == "similarity"
    assert any("call for the affine model" in r for r in asked.reasons)
    freer = register.register(camera, moving, RegisterConfig(model="affine"))
    assert freer.status == "ok" and corner_error(freer.matrix, KNOWN, moving.shape) < 1.0


def test_failed_result_reports_no_inliers(camera):
    noise = np.random.default_rng(0).integers(0, 256, camera.shape, dtype=np.uint8)
    r = register.register(camera, noise)
    assert r.status == "failed"
    assert r.inliers == 0 and r.fixed_xy.shape == (0, 2) and np.array_equal(r.matrix, np.eye(3))


def test_noise_against_noise_is_not_ok():
    rng = np.random.default_rng(1)
    a, b = (rng.integers(0, 256, (200, 200), dtype=np.uint8) for _ in range(2))
    assert register.register(a, b).status != "ok"
