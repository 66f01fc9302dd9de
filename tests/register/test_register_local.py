"""The local refinement: its cross-validated choice, the consistency filter, the pipeline stage, and
a scene's second surface."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, displaced, make_moving
from skimage import data

import register
from ahfd.errors import InvalidParameterError
from infra.timing import Timer
from register.config import LocalConfig, RegisterConfig
from register.evaluate import Verdict, evaluate, full_resolution, overlaps, rivals
from register.geometry import transform_points
from register.io import warp_moving, write_registration
from register.local import LOCAL_MODELS, LocalFit, _median_of_others, consistent, cross_validate, local_wins
from register.local_stage import SURFACE_SHARE, refine_local, second_surface
from register.models import residuals
from register.pipeline import _local
from register.prepare import prepare, to_match
from register.search import Hypothesis, Origin, agreeing, refine_guided, search_views

#: Amplitude (px) and wavelength (px) of the smooth displacement of the non-planar pair.
WAVE_PX, WAVELENGTH = 4.0, 260.0


def wave(q: np.ndarray) -> np.ndarray:
    """A smooth displacement field in the fixed frame, (N, 2) -> (N, 2)."""
    return WAVE_PX * np.c_[np.sin(q[:, 1] / WAVELENGTH * 2 * np.pi), np.cos(q[:, 0] / WAVELENGTH * 2 * np.pi)]


def non_planar(fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A moving image whose pixel x shows fixed(H x + wave(H x)), and true point pairs (fixed, moving)."""
    return displaced(fixed, KNOWN, wave, 60, 40)


@pytest.fixture(scope="module")
def wavy(camera):
    moving, pf, pm = non_planar(camera)
    points = (pf, pm)
    local = register.register(camera, moving, points=points)
    flat = register.register(camera, moving, RegisterConfig(local="off"), points=points)
    return camera, moving, local, flat


# ------------------------------------------------------------------ the choice


def test_cross_validation_keeps_the_global_model_for_noise_and_takes_the_spline_for_a_field():
    rng = np.random.default_rng(3)
    q = rng.uniform(0, 500, (400, 2))
    noise = rng.normal(0, 0.5, q.shape)
    opts = LocalConfig()
    for r, wanted in ((noise, False), (wave(q) + noise, True)):
        global_px, local_px = cross_validate(q, r, opts.smoothings, opts.folds, 5.0, 2.5, "thin_plate_spline")
        assert local_wins(global_px, local_px, opts.gate_relative, opts.gate_absolute) is wanted
    assert not local_wins(1.0, {}, 0.1, 0.25)


def test_consistency_drops_matches_that_disagree_with_their_neighbours():
    rng = np.random.default_rng(4)
    src = rng.uniform(0, 500, (300, 2))
    vectors = wave(src)
    wrong = rng.choice(300, 20, replace=False)
    vectors[wrong] += rng.uniform(15, 30, (20, 2))
    keep = consistent(src, vectors, 8, 3.0)
    assert not keep[wrong].any() and keep.sum() >= 270
    assert consistent(src[:5], vectors[:5], 8, 3.0).all()  # too few to judge: all kept


# ------------------------------------------------------------------ the pipeline stage


def test_a_non_planar_pair_gets_a_spline_that_removes_the_field(wavy):
    _, _, local, flat = wavy
    assert flat.local is None and flat.local_warp is None
    assert local.local_warp is not None and local.local.correspondences > 100
    assert local.local.local_px < 0.9 * local.local.global_px
    assert flat.tre.median > 1.5  # the field the global model leaves
    assert local.tre.median < 0.5 * flat.tre.median and local.tre.median < 1.0
    assert local.after.ncc > flat.after.ncc
    assert "local" in local.timings_s


def test_a_planar_pair_keeps_the_global_model(camera):
    moving = make_moving(camera, KNOWN)
    result = register.register(camera, moving)
    assert result.local is not None and result.local_warp is None
    assert "global model explains" in result.local.reason
    assert result.local.to_dict()["used"] is False


def test_local_on_fits_a_spline_even_without_a_field(camera):
    moving = make_moving(camera, KNOWN)
    result = register.register(camera, moving, RegisterConfig(local="on"))
    assert result.local_warp is not None
    corners = np.float64([[60, 60], [400, 80], [420, 420], [70, 400]])
    assert np.max(np.linalg.norm(result.map_points(corners) - transform_points(KNOWN, corners), axis=1)) < 1.0


def test_a_model_asked_for_gets_no_spline_unless_local_is_on(camera):
    moving, pf, pm = non_planar(camera)
    fixed_model = register.register(camera, moving, RegisterConfig(model="homography"), points=(pf, pm))
    assert fixed_model.local is None and fixed_model.model == "homography"
    forced = register.register(
        camera, moving, RegisterConfig(model="homography", local="on"), points=(pf, pm)
    )
    assert forced.local_warp is not None and forced.tre.median < fixed_model.tre.median


def test_a_result_in_doubt_stays_global_unless_local_is_on(camera):
    # The same field as the non-planar pair, but with more inliers asked for than it has, so the
    # result is low_confidence: the spline would be fitted around a transform in doubt.
    moving, pf, pm = non_planar(camera)
    doubt = RegisterConfig(confident_inliers=100_000)
    kept = register.register(camera, moving, doubt, points=(pf, pm))
    assert kept.status == "low_confidence" and kept.local_warp is None
    assert kept.local is not None and "low_confidence" in kept.local.reason
    forced = register.register(camera, moving, doubt.replace(local="on"), points=(pf, pm))
    assert forced.status == "low_confidence" and forced.local_warp is not None
    assert forced.tre.median < kept.tre.median


def test_too_few_inliers_for_cross_validation_is_said(camera):
    moving = make_moving(camera, KNOWN)
    config = RegisterConfig(local_options=LocalConfig(folds=400))
    result = register.register(camera, moving, config)
    assert result.local_warp is None and "to cross-validate" in result.local.reason


def test_the_warped_image_follows_the_spline_and_keeps_dtype_and_channels(wavy):
    fixed, moving, local, flat = wavy
    sixteen = np.dstack([moving.astype(np.uint16) * 257] * 3)
    out = warp_moving(sixteen, local)
    assert out.shape == (*fixed.shape, 3) and out.dtype == np.uint16
    inner = (slice(80, -80), slice(80, -80))
    err_local = np.abs(out[..., 0][inner] / 257.0 - fixed[inner]).mean()
    err_flat = np.abs(warp_moving(moving, flat)[inner].astype(float) - fixed[inner]).mean()
    assert err_local < 0.7 * err_flat


def test_transform_and_report_carry_the_spline(wavy, tmp_path):
    fixed, moving, local, _ = wavy
    write_registration(local, moving, fixed, transform=tmp_path / "t.json", report=tmp_path / "r.json")
    t = json.loads((tmp_path / "t.json").read_text())
    spline = t["local"]
    assert spline["kind"] == "thin_plate_spline" and len(spline["centres"]) == len(spline["weights"])
    assert np.asarray(spline["affine"]).shape == (3, 2)
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["local"]["used"] is True and r["local"]["correspondences"] == local.local.correspondences


def test_bad_local_options_are_refused_with_the_fix():
    with pytest.raises(InvalidParameterError, match="local="):
        RegisterConfig(local="sometimes")
    with pytest.raises(InvalidParameterError, match="folds"):
        LocalConfig(folds=1)
    with pytest.raises(InvalidParameterError, match="radii"):
        LocalConfig(radii=())
    with pytest.raises(InvalidParameterError, match="local_options"):
        RegisterConfig(local_options={"folds": 5})


def test_median_of_others_is_nanmedian_without_the_point_itself():
    # consistent() takes each match's neighbours' median without the match itself; the sorted
    # form must give np.nanmedian's values (even counts: the mean of the two middle ones).
    rng = np.random.default_rng(2)
    v = rng.normal(0, 3, (500, 9, 2))
    own = np.zeros((500, 9), bool)
    own[np.arange(500), rng.integers(0, 9, 500)] = True
    own[:40] = False  # rows whose point is not among its neighbours (duplicated positions)
    expected = np.nanmedian(np.where(own[..., None], np.nan, v), axis=1)
    np.testing.assert_allclose(_median_of_others(v, own), expected, rtol=0, atol=1e-12)


# ------------------------------------------------------------------ a second surface

#: The stepped pairs: (upscaling of ``skimage.data.gravel()``, offset between the two surfaces
#: px, width of the ramp between them px, ``match_megapix``). The second one is matched at
#: about half its resolution.
STEPPED = {"native": (1, 30.0, 15.0, 1.0), "resized": (2, 60.0, 30.0, 0.3)}


def _shift(px: float) -> np.ndarray:
    return np.array([[1.0, 0.0, px], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def _guided(views, pf, pm, matrix, config):
    """The guided fit (homography) around a full-resolution transform."""
    start = Hypothesis(Origin.FEATURES, to_match(matrix, pf, pm), "gray")
    found = refine_guided(views, start, "homography", config)
    assert found is not None
    return found


@pytest.fixture(scope="module", params=sorted(STEPPED))
def two_surfaces(request):
    """A scene of two surfaces (the ground, and a roof above it): the moving pixel x shows
    fixed(H x + step(H x)), step a smooth step in x at the middle. The guided fits around each
    surface's homography, the views, and true points on both surfaces (fixed, moving)."""
    upscale, step_px, ramp_px, megapix = STEPPED[request.param]
    fixed = data.gravel()
    if upscale != 1:
        fixed = cv2.resize(fixed, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_CUBIC)
    w = fixed.shape[1]
    known = np.diag([upscale, upscale, 1.0]) @ KNOWN @ np.diag([1 / upscale, 1 / upscale, 1.0])

    def step(q: np.ndarray) -> np.ndarray:
        return np.c_[step_px / (1 + np.exp(-(q[:, 0] - w / 2) / ramp_px)), np.zeros(len(q))]

    moving, points_fixed, points_moving = displaced(fixed, known, step, 40, 30 * upscale)
    config = RegisterConfig(local="on", match_megapix=megapix)
    pf, pm = prepare(fixed, None, config, "fixed"), prepare(moving, None, config, "moving")
    views, _ = search_views(pf, pm, config, Timer())
    ground, roof = (_guided(views, pf, pm, m, config) for m in (known, _shift(step_px) @ known))
    return pf, pm, views, ground, roof, config, (points_fixed, points_moving)


@pytest.fixture(scope="module")
def patchwork():
    """Two transforms 30 px apart in a checkerboard of 64 px squares of the moving image: two
    alternatives in every part of it, which no smooth mapping follows both of."""
    fixed = data.gravel()
    a, b = make_moving(fixed, KNOWN), make_moving(fixed, _shift(30.0) @ KNOWN)
    yy, xx = np.mgrid[0 : fixed.shape[0], 0 : fixed.shape[1]]
    moving = np.where((yy // 64 + xx // 64) % 2 == 0, a, b)
    config = RegisterConfig(local="on")
    pf, pm = prepare(fixed, None, config, "fixed"), prepare(moving, None, config, "moving")
    views, _ = search_views(pf, pm, config, Timer())
    one, other = (_guided(views, pf, pm, m, config) for m in (KNOWN, _shift(30.0) @ KNOWN))
    return pf, pm, views, one, other, config


def _spline(pf, pm, best, config) -> LocalFit:
    inliers = full_resolution(pf, pm, best, best.matrix, "ok")
    return refine_local(
        pf, pm, "gray", inliers.matrix, inliers.moving_xy, inliers.fixed_xy, config, gated=False
    )


def _follows_one_surface(candidate, pf, pm, config) -> LocalFit:
    """A 'local model' that is the candidate's homography itself (a spline of zero displacement)."""
    inliers = full_resolution(pf, pm, candidate, candidate.matrix, "ok")
    q = transform_points(inliers.matrix, inliers.moving_xy)
    warp = LOCAL_MODELS[config.local_model].fit(inliers.matrix, q, np.zeros_like(q), 1.0, 7.0, None)
    return LocalFit(warp, "held-out residual of the inliers 1.00 -> 0.50 px")


def _in_doubt(pf, pm, best, others, config):
    """The verdict on ``best`` with ``others`` as the other candidates, and its inliers."""
    before, after = overlaps(pf, pm, best.matrix)
    verdict = evaluate(pf, pm, best, others, best.matrix, after, before, config)
    return verdict, full_resolution(pf, pm, best, best.matrix, verdict.status)


def test_each_pair_has_two_almost_equally_supported_transforms(two_surfaces, patchwork):
    for _, _, _, one, other, config, *_ in (two_surfaces, patchwork):
        assert rivals(one, [other], config) == (other,) and rivals(other, [one], config) == (one,)


def test_a_spline_follows_both_surfaces_and_a_homography_one(two_surfaces):
    pf, pm, views, ground, roof, config, _ = two_surfaces
    (followed,) = second_surface(views, ground, [roof], _spline(pf, pm, ground, config), pf, pm, config)
    assert followed.winner >= ground.agreeing - 5 and followed.own >= 0.5 * roof.agreeing
    assert followed.both(config.min_inliers)
    (flat,) = second_surface(
        views, ground, [roof], _follows_one_surface(ground, pf, pm, config), pf, pm, config
    )
    assert (flat.winner, flat.own) == (followed.winner, followed.own)
    assert flat.winner_mapped >= SURFACE_SHARE * flat.winner and flat.own_mapped < 0.2 * flat.own
    assert not flat.both(config.min_inliers)
    (none,) = second_surface(views, ground, [roof], LocalFit(None, "none"), pf, pm, config)
    assert (none.winner_mapped, none.own_mapped) == (0, 0)


def test_the_rivals_own_matches_are_those_the_winner_does_not_explain(two_surfaces):
    pf, pm, views, ground, _, config, _ = two_surfaces
    # A rival sheared about the middle row: it agrees with the winner's matches near that row.
    h = pf.gray.shape[0]
    shear = np.array([[1.0, 0.1, -0.05 * h], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    sheared = dataclasses.replace(ground, matrix=shear @ ground.matrix)
    (followed,) = second_surface(
        views, ground, [sheared], _follows_one_surface(ground, pf, pm, config), pf, pm, config
    )
    shared = agreeing(views, sheared.matrix, 2 * config.ransac_threshold)
    assert shared > 0.2 * followed.winner  # the two sets overlap ...
    assert (
        followed.own < 0.5 * shared and followed.own_mapped <= 2
    )  # ... and the overlap is not the rival's own


def test_no_spline_follows_both_alternatives_of_a_patchwork(patchwork):
    pf, pm, views, one, other, config = patchwork
    (followed,) = second_surface(views, one, [other], _spline(pf, pm, one, config), pf, pm, config)
    assert followed.own >= 0.5 * other.agreeing and followed.own_mapped < 0.2 * followed.own
    assert not followed.both(config.min_inliers)


def test_a_rival_that_the_local_model_follows_is_no_doubt(two_surfaces):
    pf, pm, views, ground, roof, config, (points_fixed, points_moving) = two_surfaces
    verdict, inliers = _in_doubt(pf, pm, ground, [roof], config)
    assert verdict.status == "low_confidence" and len(verdict.reasons) == 1
    assert "almost as well supported" in verdict.reasons[0]
    local, lifted = _local(pf, pm, views, ground, inliers, verdict, config, Timer())
    assert lifted == Verdict("ok", ())
    assert local is not None and local.warp is not None and "second surface" in local.reason
    error = np.linalg.norm(local.warp.map_points(points_moving) - points_fixed, axis=1)
    assert np.median(error) < 1.0  # both surfaces, where the homography leaves one 30-60 px off
    assert np.mean(residuals(inliers.matrix, points_moving, points_fixed) > 10) > 0.3


def test_every_rival_must_be_followed(two_surfaces):
    pf, pm, views, ground, roof, config, _ = two_surfaces
    # An alternative 40 px away, as well supported as the roof but with no matches of its own.
    away = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 40.0], [0.0, 0.0, 1.0]])
    alternative = dataclasses.replace(ground, matrix=away @ ground.matrix, agreeing=roof.agreeing)
    verdict, inliers = _in_doubt(pf, pm, ground, [alternative, roof], config)
    assert len(verdict.reasons) == 1 and "1 more" in verdict.reasons[0]
    local, kept = _local(
        pf, pm, views, ground, inliers, verdict, dataclasses.replace(config, local="auto"), Timer()
    )
    assert kept == verdict and local is not None and local.warp is None
    verdict, inliers = _in_doubt(pf, pm, ground, [roof], config)
    assert _local(pf, pm, views, ground, inliers, verdict, config, Timer())[1] == Verdict("ok", ())


def test_a_rival_that_the_local_model_does_not_follow_stays_a_doubt(patchwork):
    pf, pm, views, one, other, config = patchwork
    verdict, inliers = _in_doubt(pf, pm, one, [other], config)
    assert verdict.status == "low_confidence" and len(verdict.reasons) == 1
    off = dataclasses.replace(config, local="off")
    assert _local(pf, pm, views, one, inliers, verdict, off, Timer()) == (None, verdict)
    auto = dataclasses.replace(config, local="auto")
    local, kept = _local(pf, pm, views, one, inliers, verdict, auto, Timer())
    assert kept == verdict and local is not None and local.warp is None
    assert "does not follow its rival" in local.reason and np.isfinite(local.global_px)
    local, kept = _local(pf, pm, views, one, inliers, verdict, config, Timer())
    assert kept == verdict and local is not None and local.warp is not None  # on: the spline, and the doubt


def test_the_local_model_answers_the_rival_only_when_it_is_the_only_doubt(two_surfaces):
    pf, pm, views, ground, roof, config, _ = two_surfaces
    verdict, inliers = _in_doubt(pf, pm, ground, [roof], config)
    two_doubts = Verdict("low_confidence", (*verdict.reasons, "another doubt"), verdict.rivals)
    auto = dataclasses.replace(config, local="auto")
    local, kept = _local(pf, pm, views, ground, inliers, two_doubts, auto, Timer())
    assert kept == two_doubts and local is not None and local.warp is None
    assert "in doubt" in local.reason
