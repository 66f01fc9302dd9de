"""register.pyramid: coarse to fine reaches level-0 accuracy that the coarse level alone does not,
reading level 0 only a patch at a time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyramid_cases import fixed_image, known_points, moving_image
from pyramid_stub import array_pyramid

from ahfd.errors import InvalidParameterError
from register import RegisterConfig, Transform
from register.local_models.tps import ThinPlateSpline
from register.pyramid import PyramidOptions, choose_patches, register_pyramid, to_level0

SIZE = (2000, 3000)
#: Amplitude (px) of the smooth deformation on top of the homography.
AMPLITUDE = 4.0
#: The coarse level: 750 x 500 (a quarter of each side).
BUDGET = 4e5


@pytest.fixture(scope="module")
def pair():
    fixed = fixed_image(SIZE)
    moving = moving_image(fixed, AMPLITUDE)
    return array_pyramid(fixed), array_pyramid(moving), known_points(SIZE, AMPLITUDE)


@pytest.fixture(scope="module")
def result(pair):
    fixed, moving, points = pair
    return register_pyramid(fixed, moving, options=PyramidOptions(budget_pixels=BUDGET), points=points)


def test_coarse_to_fine_reaches_subpixel_where_the_coarse_level_does_not(result) -> None:
    assert result.status == "ok"
    assert result.levels == (2, 2)
    coarse, fine = result.coarse_tre.median, result.tre.median
    print(f"median error at level 0 on 300 points: coarse {coarse:.3f} px, coarse to fine {fine:.3f} px")
    assert coarse > 0.5  # measured 1.19 px: the deformation is below the coarse level's resolution
    assert fine < 0.5  # measured 0.04 px
    assert result.tre.max < 1.5
    assert result.transform.local is not None  # the smooth field needs the spline
    assert result.transform.fixed_size == SIZE and result.transform.moving_size == SIZE


def test_rounds_report_the_patches(result) -> None:
    first, last = result.rounds
    assert first.patches >= 48 and first.used >= 0.8 * first.patches
    assert sum(first.rejected.values()) + first.used == first.patches
    assert last.median_shift_px < first.median_shift_px  # the second round starts closer
    assert {"coarse", "patches", "refine", "total"} <= set(result.timings_s)
    report = result.to_dict()
    assert report["rounds"][0]["used"] == first.used and report["coarse"]["status"] == "ok"
    assert len(result.fixed_xy) == len(result.moving_xy) == last.used


def test_level_zero_is_read_a_patch_at_a_time(pair, result) -> None:
    fixed, moving, _ = pair
    whole = SIZE[0] * SIZE[1]
    for pyramid in (fixed, moving):
        assert pyramid.largest_read[0] <= 1.3 * 512 * 512 < whole / 10


def test_the_global_model_alone_when_asked(pair) -> None:
    fixed = pair[0]
    config = RegisterConfig(model="homography")  # a model asked for: no local model
    flat = moving_image(fixed.images[0], 0.0)
    told: list[tuple[str, int, int]] = []
    got = register_pyramid(
        fixed,
        array_pyramid(flat),
        config,
        PyramidOptions(budget_pixels=BUDGET, rounds=1),
        points=known_points(SIZE, 0.0),
        progress=lambda *call: told.append(call),
    )
    assert got.transform.local is None and got.transform.model == "homography"
    assert got.tre.median < 0.15 and got.tre.median <= got.coarse_tre.median
    assert [c[0] for c in told if c[2] == 0] == ["coarse", "patches", "refine"]
    patches = got.rounds[0].patches
    assert sorted(c[1] for c in told if c[2]) == list(range(1, patches + 1))


def _spline_at_level(level_size: tuple[int, int]) -> Transform:
    h, w = level_size
    matrix = np.array([[1.01, 0.02, 3.0], [-0.02, 0.99, -2.0], [1e-5, 0.0, 1.0]])
    gy, gx = np.mgrid[0:h:25, 0:w:25].astype(np.float64)
    q = np.c_[gx.ravel(), gy.ravel()]
    r = np.c_[np.sin(q[:, 1] / h * 6), np.cos(q[:, 0] / w * 5)]
    spline = ThinPlateSpline.fit(matrix, q, r, 1.0, math.hypot(h, w) / 100, None)
    return Transform(matrix, "homography", level_size, level_size, spline)


@pytest.mark.parametrize("local", [False, True])
def test_to_level0_uses_the_levels_own_geometry(local: bool) -> None:
    image = np.zeros((999, 1501), np.uint8)  # odd: the levels are not exact halves
    fixed, moving = array_pyramid(image, min_side=100), array_pyramid(image[:901, :1299], min_side=100)
    levels = (2, 3)
    t = _spline_at_level(fixed.levels[2])
    t = Transform(t.matrix, t.model, fixed.levels[2], moving.levels[3], t.local if local else None)
    full = to_level0(t, fixed, moving, levels)
    p0 = np.random.default_rng(0).uniform(50, 800, (50, 2))
    to_fixed, to_moving = fixed.level_to_full(2), moving.level_to_full(3)
    p_level = (np.c_[p0, np.ones(50)] @ np.linalg.inv(to_moving).T)[:, :2]
    expect = t.map_points(p_level)
    expect = (np.c_[expect, np.ones(50)] @ to_fixed.T)[:, :2]
    np.testing.assert_allclose(full.map_points(p0), expect, atol=1e-6)
    assert full.fixed_size == (999, 1501) and full.moving_size == (901, 1299)


def test_patches_skip_what_has_no_texture() -> None:
    image = fixed_image((1000, 1600))
    image[:, 800:] = 128  # the right half is flat
    fixed = array_pyramid(image)
    identity = Transform(np.eye(3), "translation", fixed.levels[1], fixed.levels[1])
    windows = choose_patches(fixed.read(1), identity, fixed, 1, PyramidOptions(patches=32, patch_side=128))
    assert len(windows) >= 12
    assert all((x0 + x1) / 2 <= 800 + 8 for _, _, x0, x1 in windows)  # centred on the textured half
    assert all(y1 - y0 == 128 and x1 - x0 == 128 for y0, y1, x0, x1 in windows)


def test_a_failed_coarse_registration_is_returned_as_it_is() -> None:
    rng = np.random.default_rng(0)
    fixed = array_pyramid(np.full((600, 800), 90, np.uint8))
    moving = array_pyramid(rng.integers(0, 255, (600, 800), dtype=np.uint8))
    got = register_pyramid(fixed, moving, options=PyramidOptions(budget_pixels=1e5))
    assert got.status == "failed" and got.rounds == ()
    np.testing.assert_allclose(got.transform.matrix, np.eye(3))


@pytest.mark.parametrize(
    "kwargs", [{"budget_pixels": 10.0}, {"patches": 2}, {"patch_side": 8}, {"rounds": -1}, {"max_shift": 0.9}]
)
def test_bad_options_are_refused(kwargs) -> None:
    with pytest.raises(InvalidParameterError, match=next(iter(kwargs))):
        PyramidOptions(**kwargs)


def test_images_within_the_budget_get_the_in_memory_registration() -> None:
    from register import register

    size = (600, 800)
    fixed = fixed_image(size)
    moving = moving_image(fixed, 1.0)
    result = register_pyramid(array_pyramid(fixed), array_pyramid(moving))
    whole = register(fixed, moving)
    assert result.levels == (0, 0) and result.rounds == () and result.status == whole.status
    grid = np.stack(np.meshgrid(np.linspace(0, 799, 9), np.linspace(0, 599, 7)), -1).reshape(-1, 2)
    np.testing.assert_allclose(result.transform.map_points(grid), whole.transform.map_points(grid), atol=0.01)


def test_an_inverted_pair_is_refined_on_the_coarse_stages_representation(pair) -> None:
    """Contrast inversion (a stain or a sensor): the coarse stage matches inverted grey levels, and
    the patches are compared the same way (as grey levels, every peak was weak: 70 of 70)."""
    fixed, moving, points = pair
    inverted = array_pyramid(255 - moving.read(0))
    result = register_pyramid(fixed, inverted, options=PyramidOptions(budget_pixels=BUDGET), points=points)
    assert result.coarse.hypothesis == "inverted" and result.status == "ok"
    assert result.rounds[0].used >= 0.8 * result.rounds[0].patches
    assert result.coarse_tre.median > 0.5 and result.tre.median < 0.5  # measured 1.21 -> 0.04 px
