"""Refinement: ECC with each model's motion from the table, the final model, the MI gate."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, corner_error, fundus_pair, make_moving

import register
import register.refine
from infra.timing import Timer
from register.config import RegisterConfig
from register.evaluate import similarity
from register.models import MODELS
from register.prepare import find_views, prepare
from register.refine import (
    ECC_MIN_SIDE,
    ecc_scale,
    final_pool,
    fit_model,
    mi_overlap,
    mi_wins,
    polish_mi,
    refine_ecc,
    thin_twin,
    without_evidence,
)
from register.search import Candidate, Found, Hypothesis, Method, Origin, hypotheses, refine_guided

CONFIG = RegisterConfig()


def _shifted(matrix: np.ndarray, dx: float) -> np.ndarray:
    out = matrix.copy()
    out[0, 2] += dx
    return out


#: Small exact motions of each model with an ECC motion (ECC converges locally).
ECC_TRUTH = {
    "translation": np.array([[1.0, 0.0, 6.0], [0.0, 1.0, -4.0], [0.0, 0.0, 1.0]]),
    "rigid": np.array([[np.cos(0.05), -np.sin(0.05), 8.0], [np.sin(0.05), np.cos(0.05), -5.0], [0, 0, 1]]),
    "affine": np.array([[1.03, 0.04, 5.0], [-0.02, 0.98, -3.0], [0.0, 0.0, 1.0]]),
    "homography": np.array([[1.02, 0.03, 4.0], [-0.02, 0.99, -3.0], [2e-5, -1e-5, 1.0]]),
}


def test_every_ecc_motion_of_the_table_has_a_known_answer_here():
    assert set(ECC_TRUTH) == {m for m, spec in MODELS.items() if spec.ecc_motion is not None}


@pytest.mark.parametrize("model", list(ECC_TRUTH))
def test_ecc_recovers_each_models_exact_transform(camera, model):
    truth = ECC_TRUTH[model]
    moving = make_moving(camera, truth)
    inner = np.zeros_like(camera)
    inner[60:-60, 60:-60] = 255  # away from the border the moving image does not cover
    fixed = prepare(camera, inner, CONFIG, "fixed")
    found = refine_ecc(fixed, moving, _shifted(truth, 1.5), model)
    assert found is not None
    assert corner_error(found, truth, camera.shape) < 0.3


@pytest.mark.parametrize("model", list(ECC_TRUTH))
def test_ecc_on_halved_images_recovers_the_full_resolution_transform(camera, model):
    truth = ECC_TRUTH[model]
    moving = make_moving(camera, truth)
    inner = np.zeros_like(camera)
    inner[60:-60, 60:-60] = 255
    fixed = prepare(camera, inner, CONFIG, "fixed")
    assert ecc_scale(camera.shape, moving.shape) == 0.5
    found = refine_ecc(fixed, moving, _shifted(truth, 1.5), model, scale=0.5)
    assert found is not None
    assert corner_error(found, truth, camera.shape) < 0.3  # as at full resolution


def test_ecc_on_halved_images_gets_the_matrix_in_their_pixel_centres(camera, monkeypatch):
    seen = {}

    def spy(template, image, template_mask, image_mask, warp, *args):
        seen.update(shapes=(template.shape, image.shape, template_mask.shape, image_mask.shape), warp=warp)
        raise cv2.error("stop here")

    monkeypatch.setattr(register.refine.cv2, "findTransformECCWithMask", spy)
    truth = np.array([[1.25, 0.1, 7.0], [-0.05, 1.2, -3.0], [0.0, 0.0, 1.0]])
    fixed = prepare(camera, None, CONFIG, "fixed")
    assert refine_ecc(fixed, camera[:, :301], truth, "affine", scale=0.5) is None
    assert seen["shapes"] == ((256, 256), (256, 150), (256, 256), (256, 150))  # 301 / 2 rounds to even
    # ECC's warp maps template (fixed) pixels to image (moving) pixels, both at half resolution:
    # the pixel centre x of a full-resolution image is 0.5 (x + 0.5) - 0.5 there.
    full = np.array([[100.0, 40.0], [10.0, 500.0], [300.0, 300.0]])
    half = 0.5 * (full + 0.5) - 0.5
    moved = 0.5 * (cv2.perspectiveTransform(full[None], np.linalg.inv(truth))[0] + 0.5) - 0.5
    np.testing.assert_allclose(half @ seen["warp"][:, :2].T + seen["warp"][:, 2], moved, atol=1e-3)


def test_ecc_keeps_the_full_resolution_of_small_images():
    side = 2 * ECC_MIN_SIDE
    assert ecc_scale((side, side), (side, side + 50)) == 0.5
    assert ecc_scale((side, side), (side - 1, side + 50)) == 1.0


def test_ecc_takes_each_images_mask_in_its_own_frame_and_size(camera):
    # The fixed mask was passed as the moving image's: with images of two sizes ECC raised
    # (and was skipped), with one size it masked the moving image by the fixed content.
    truth = ECC_TRUTH["affine"]
    moving = make_moving(camera, truth, size=(440, 470))
    moving_mask = np.zeros(moving.shape, np.uint8)
    moving_mask[10:-10, 10:-10] = 255
    moving[moving_mask == 0] = 0  # nothing there: a result that used these pixels would be off
    fixed = prepare(camera, None, CONFIG, "fixed")
    found = refine_ecc(fixed, moving, _shifted(truth, 1.5), "affine", moving_mask)
    assert found is not None
    assert corner_error(found, truth, moving.shape) < 0.6  # from 1.5 px


def test_a_model_without_ecc_motion_gets_no_ecc(camera):
    assert MODELS["similarity"].ecc_motion is None
    fixed = prepare(camera, None, CONFIG, "fixed")
    assert refine_ecc(fixed, camera, np.eye(3), "similarity") is None


@pytest.fixture(scope="module")
def winner(camera):
    moving = make_moving(camera, KNOWN)
    pf, pm = prepare(camera, None, CONFIG, "fixed"), prepare(moving, None, CONFIG, "moving")
    views = find_views(pf, pm, ("gray",), CONFIG)
    best = refine_guided(views, hypotheses(views, pf, pm, CONFIG)[0], "affine", CONFIG)
    return pf, pm, views, best


@pytest.mark.parametrize("model", ["auto", *MODELS])
def test_the_final_model_is_the_one_asked_for_or_the_gric_choice(winner, model):
    _, pm, views, best = winner
    chosen, matrix, final, doubts = fit_model(best, views, CONFIG.replace(model=model))
    assert chosen == (model if model != "auto" else "affine")  # KNOWN is a sheared similarity
    assert final.name == best.name
    if model in ("affine", "homography", "auto"):
        assert corner_error(matrix, KNOWN, pm.gray.shape) < 1.0
        assert doubts == ()
    else:  # a model with less freedom than the shear needs is doubted, naming GRIC's choice
        (doubt,) = doubts
        assert f"call for the affine model (GRIC), which the {model} model asked for" in doubt


def _moved(c: Candidate, dx: float, agreeing: int) -> Candidate:
    """``c`` with its matrix shifted by ``dx`` px and ``agreeing`` agreeing matches."""
    return Candidate(c.start, c.method, _shifted(c.matrix, dx), c.src, c.dst, c.inliers, agreeing)


def test_a_thinly_supported_winner_and_a_runner_up_in_the_same_place_are_twins(winner):
    _, pm, _, best = winner
    thin = CONFIG.confident_inliers - 1
    shape = pm.gray.shape
    assert thin_twin(_moved(best, 0.0, thin), _moved(best, 3.0, thin), shape, CONFIG)
    assert not thin_twin(_moved(best, 0.0, CONFIG.confident_inliers), _moved(best, 3.0, thin), shape, CONFIG)
    assert not thin_twin(_moved(best, 0.0, thin), _moved(best, 50.0, thin), shape, CONFIG)
    assert not thin_twin(_moved(best, 0.0, thin), None, shape, CONFIG)
    asked = CONFIG.replace(model="affine")  # a model asked for is fitted to the winner alone
    assert not thin_twin(_moved(best, 0.0, thin), _moved(best, 3.0, thin), shape, asked)


def test_twins_pool_their_correspondences_whichever_of_them_won(winner):
    """The final round around two twins gives the same correspondences (each once) whichever of
    the two is the winner, and the fit to them is the true transform."""
    _, pm, views, best = winner
    a, b = _moved(best, 0.0, 20), _moved(best, 2.5, 19)
    ab, ba = final_pool(a, b, views, CONFIG), final_pool(b, a, views, CONFIG)
    alone = final_pool(a, None, views, CONFIG)
    assert ab is not None and ba is not None and alone is not None

    def pairs(c: Candidate) -> set[tuple[float, ...]]:
        return {tuple(row) for row in np.hstack([c.src, c.dst]).tolist()}

    assert pairs(ab) == pairs(ba) and pairs(alone) <= pairs(ab)
    assert len(pairs(ab)) == len(ab.src)  # each pair once
    _, matrix, _, _ = fit_model(a, views, CONFIG, b)
    assert corner_error(matrix, KNOWN, pm.gray.shape) < 1.0


def test_mutual_information_does_not_replace_features_that_put_the_image_in_the_same_place(winner):
    pf, pm, _, best = winner
    by_mi = Candidate(
        Hypothesis(Origin.PHASE, best.matrix),
        Method.MUTUAL_INFORMATION,
        best.matrix,
        *(best.src, best.dst),
        best.inliers,
        0,
    )
    assert not mi_wins(by_mi, best, pf, pm, CONFIG)


def test_the_camera_shading_does_not_make_mutual_information_replace_features(retina):
    """Under a fundus camera's shading, shared by both images, the identity has 1.4-2x the raw grey
    levels' MI of the true transform; on the flattened grey levels (:func:`mi_overlap`) it has
    about a seventh of it, and an MI result at the identity does not replace features at the truth."""
    fixed, moving, truth = fundus_pair(retina, (25.1, 33.0))
    pf, pm = prepare(fixed, None, CONFIG, "fixed"), prepare(moving, None, CONFIG, "moving")
    none, empty = np.zeros(0, bool), np.zeros((0, 2), np.float32)

    def candidate(method: Method, matrix: np.ndarray) -> Candidate:
        return Candidate(Hypothesis(Origin.PHASE, matrix), method, matrix, empty, empty, none, 0)

    identity = np.eye(3)
    assert similarity(pf, pm, identity).mi > 1.1 * similarity(pf, pm, truth).mi  # raw MI is fooled
    assert mi_overlap(pf, pm, truth).mi > 3 * mi_overlap(pf, pm, identity).mi
    by_mi = candidate(Method.MUTUAL_INFORMATION, identity)
    assert not mi_wins(by_mi, candidate(Method.GUIDED, truth), pf, pm, CONFIG)


def _thin(best: Candidate, matrix: np.ndarray) -> Candidate:
    """``best`` moved to ``matrix`` as a start without feature evidence (none of its matches agree)."""
    start = Hypothesis(Origin.REGIONS, matrix)
    return Candidate(start, Method.GUIDED, matrix, best.src, best.dst, best.inliers, 0)


def test_a_transform_without_feature_evidence_is_refined_by_mutual_information(winner):
    pf, pm, views, best = winner
    start = _shifted(KNOWN, 3.0)
    assert corner_error(start, KNOWN, pm.gray.shape) == pytest.approx(3.0)
    polished = polish_mi(_thin(best, start), views, pf, pm, CONFIG)
    assert polished is not None
    assert polished.method is Method.MUTUAL_INFORMATION and polished.name == "mi:regions"
    assert corner_error(polished.matrix, KNOWN, pm.gray.shape) < 1.0
    assert polished.agreeing > CONFIG.min_inliers  # the refined transform is the true one


def test_mutual_information_does_not_polish_a_folded_start(winner):
    pf, pm, views, best = winner
    folded = np.diag([-1.0, 1.0, 1.0])
    assert polish_mi(_thin(best, folded), views, pf, pm, CONFIG) is None


def test_a_winner_without_feature_evidence_is_moved_by_mutual_information_to_where_features_agree(
    winner, monkeypatch
):
    pf, pm, views, best = winner
    thin = _thin(best, _shifted(KNOWN, 3.0))
    found = Found(thin, None, [])
    # Neither the regions nor the search by mutual information finds another place: what moves
    # the winner is its own refinement.
    monkeypatch.setattr(register.refine, "by_regions", lambda *args: None)
    monkeypatch.setattr(register.refine, "search_mi", lambda *args: (thin, None))
    timer = Timer()
    chosen = without_evidence(views, pf, pm, found, CONFIG.replace(modality="multi"), timer)
    assert isinstance(chosen, tuple)  # features agree there: the candidates go on to the model fit
    candidate, _ = chosen
    assert candidate is not None and candidate.method is Method.GUIDED
    assert candidate.agreeing >= CONFIG.min_inliers
    assert corner_error(candidate.matrix, KNOWN, pm.gray.shape) < 1.0


def test_mutual_information_does_not_replace_a_perspective_it_cannot_follow(camera, winner):
    # refine_mi fits an affine transform: from an exact homography it can only lower the MI.
    _, _, views, best = winner
    truth = np.array([[1.0, 0.02, 6.0], [-0.01, 1.0, -4.0], [1e-4, -5e-5, 1.0]])
    moving = make_moving(camera, truth)
    pf, pm = prepare(camera, None, CONFIG, "fixed"), prepare(moving, None, CONFIG, "moving")
    assert polish_mi(_thin(best, truth), views, pf, pm, CONFIG) is None


def _zoomed(camera: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """``camera`` rotated by 10 degrees and zoomed by ``scale`` about its centre, shifted 5 px in x:
    (moving, its moving -> fixed matrix)."""
    t = np.radians(10.0)
    c = camera.shape[1] / 2.0
    a = np.array([[np.cos(t), -np.sin(t), 0.0], [np.sin(t), np.cos(t), 0.0], [0.0, 0.0, 1.0]])
    a[:2, :2] *= scale
    a[:2, 2] = (c + 5.0, c) - a[:2, :2] @ (c, c)
    return cv2.warpPerspective(camera, a, camera.shape[::-1]), np.linalg.inv(a)


@pytest.mark.parametrize("scale", [1.1, 1.3, 1.5])
def test_a_model_asked_for_that_cannot_follow_the_motion_is_never_ok(camera, scale):
    # A rigid transform follows a zoom only near one point. At 1.3 the search's winner lies
    # 50 px off (phase correlation), with chance pairs of the last guided round as its inliers,
    # on which GRIC finds nothing more general; the ratio-test matches show the similarity.
    moving, truth = _zoomed(camera, scale)
    result = register.register(camera, moving, RegisterConfig(model="rigid"))
    assert corner_error(result.matrix, truth, moving.shape) > 20 and result.status == "low_confidence"
    assert any("similarity model" in r for r in result.reasons)


def test_a_model_asked_for_is_followed_when_it_can_be(camera):
    moving, truth = _zoomed(camera, 1.0)
    kept = register.register(camera, moving, RegisterConfig(model="rigid"))
    assert kept.status == "ok" and corner_error(kept.matrix, truth, moving.shape) < 1.0
