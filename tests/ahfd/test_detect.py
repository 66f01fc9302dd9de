import numpy as np
import pytest

from ahfd import BLOB, CORNER
from ahfd.config import DetectConfig, EntropyConfig
from ahfd.detect import dedupe, detect, rank_strength
from ahfd.entropy import block_budget
from ahfd.image import to_gray_float
from ahfd.preprocess import preprocess


def test_rank_strength_is_rank_over_count():
    np.testing.assert_allclose(rank_strength(np.array([3.0, 1.0, 2.0, 2.5])), [1.0, 0.25, 0.5, 0.75])


def test_rank_strength_of_nothing_is_empty():
    assert rank_strength(np.zeros(0, np.float32)).shape == (0,)


def _dedupe(xy, scale, strength, radius=1.0, ratio=1.6):
    return dedupe(np.float32(xy), np.float32(scale), np.float32(strength), radius, ratio)


def test_coincident_keypoints_of_similar_scale_keep_the_stronger():
    np.testing.assert_array_equal(_dedupe([[50, 50], [50.2, 50]], [2.0, 2.4], [0.3, 0.9]), [1])


def test_equal_strength_duplicates_keep_the_earlier():
    np.testing.assert_array_equal(_dedupe([[50, 50], [50, 50]], [3.0, 3.0], [0.5, 0.5]), [0])


def test_scales_differing_by_more_than_the_ratio_are_both_kept():
    np.testing.assert_array_equal(_dedupe([[50, 50], [50, 50]], [2.0, 3.3], [0.3, 0.9]), [0, 1])


def test_keypoints_beyond_radius_times_smaller_scale_are_both_kept():
    # radius 1.0 * min(2.0, 2.5) = 2.0 px
    np.testing.assert_array_equal(_dedupe([[50, 50], [52.1, 50]], [2.0, 2.5], [0.3, 0.9]), [0, 1])
    np.testing.assert_array_equal(_dedupe([[50, 50], [51.9, 50]], [2.0, 2.5], [0.3, 0.9]), [1])


def test_zero_radius_disables_dedupe():
    np.testing.assert_array_equal(_dedupe([[5, 5], [5, 5]], [2, 2], [1, 0], radius=0.0), [0, 1])


def test_single_keypoint_is_kept():
    np.testing.assert_array_equal(_dedupe([[5, 5]], [2], [1]), [0])


def _reference_dedupe(xy, scale, strength, radius, ratio):
    """O(N^2) statement of the documented rule: each duplicate pair drops its weaker member."""
    n = len(xy)
    dropped = np.zeros(n, bool)
    for i in range(n):
        for j in range(i + 1, n):
            small, large = min(scale[i], scale[j]), max(scale[i], scale[j])
            if np.sum((xy[i] - xy[j]) ** 2) < (radius * small) ** 2 and large < ratio * small:
                dropped[j if strength[i] >= strength[j] else i] = True
    return np.nonzero(~dropped)[0]


@pytest.mark.parametrize(("seed", "ratio"), [(1, 1.6), (2, 1.6), (3, 3.0), (4, 5.0)])
def test_dedupe_matches_the_pairwise_rule(seed, ratio):
    gen = np.random.default_rng(seed)
    xy = gen.uniform(0, 60, (300, 2)).astype(np.float32)
    scale = (2.0 * 1.5 ** gen.integers(0, 5, 300) * gen.uniform(0.9, 1.1, 300)).astype(np.float32)
    strength = gen.permutation(300).astype(np.float32) / 300
    expected = _reference_dedupe(xy, scale, strength, 1.0, ratio)
    np.testing.assert_array_equal(dedupe(xy, scale, strength, 1.0, ratio), expected)


def test_dedupe_matches_the_pairwise_rule_for_any_finite_coordinates():
    gen = np.random.default_rng(5)
    xy = gen.uniform(-300, 300, (400, 2)).astype(np.float32)
    xy[:200] = gen.uniform(-3, 3, (200, 2))  # a dense cluster around the origin
    xy[-1] = [1e6, -1e6]  # one keypoint far away
    scale = (2.0 * 1.5 ** gen.integers(0, 5, 400) * gen.uniform(0.9, 1.1, 400)).astype(np.float32)
    strength = gen.permutation(400).astype(np.float32) / 400
    expected = _reference_dedupe(xy, scale, strength, 1.0, 1.6)
    np.testing.assert_array_equal(dedupe(xy, scale, strength, 1.0, 1.6), expected)


def test_dedupe_refuses_non_finite_keypoints():
    with pytest.raises(ValueError, match="finite"):
        _dedupe([[np.nan, 5], [5, 5]], [2, 2], [1, 0])


def test_dedupe_with_a_wide_scale_ratio_still_merges():
    np.testing.assert_array_equal(_dedupe([[50, 50], [50.5, 50]], [1.9, 4.1], [1.0, 0.5], ratio=3.0), [0])


@pytest.fixture(scope="module")
def camera_pre(camera):
    return preprocess(to_gray_float(camera))


@pytest.fixture(scope="module")
def detections(camera_pre):
    return detect(camera_pre.image, camera_pre.image_u8, DetectConfig(), EntropyConfig())


def test_detections_are_strongest_first_with_rank_responses(detections):
    assert len(detections) > 50
    assert np.all(np.diff(detections.response) <= 0)
    assert detections.response.min() > 0 and detections.response.max() <= 1


def test_detections_lie_inside_the_image(detections, camera):
    h, w = camera.shape
    assert np.all((detections.xy >= 0) & (detections.xy <= [w - 1, h - 1]))


def test_both_branches_contribute(detections):
    assert set(np.unique(detections.branch).tolist()) == {CORNER, BLOB}


def test_no_block_exceeds_its_budget_and_unselected_blocks_are_empty(detections):
    counts = np.bincount(detections.entropy.block_index(detections.xy), minlength=detections.selected.size)
    budget = block_budget(detections.entropy.entropy, detections.selected, EntropyConfig())
    assert np.all(counts <= budget)
    assert counts[~detections.selected.ravel()].sum() == 0


def test_selected_blocks_pass_the_threshold(detections):
    np.testing.assert_array_equal(
        detections.selected, detections.entropy.entropy >= detections.entropy_threshold
    )


def test_max_keypoints_caps_the_total(camera_pre):
    det = detect(camera_pre.image, camera_pre.image_u8, DetectConfig(), EntropyConfig(max_keypoints=40))
    assert 0 < len(det) <= 40


def test_corner_share_caps_the_corners(camera_pre):
    config = DetectConfig(corner_share=0.1)
    det = detect(camera_pre.image, camera_pre.image_u8, config, EntropyConfig(max_keypoints=200))
    assert np.count_nonzero(det.branch == CORNER) <= 20


@pytest.mark.parametrize(("options", "branch"), [({"corners": "none"}, BLOB), ({"blobs": False}, CORNER)])
def test_a_disabled_branch_contributes_nothing(camera_pre, options, branch):
    det = detect(camera_pre.image, camera_pre.image_u8, DetectConfig(**options), EntropyConfig())
    assert len(det) > 0 and np.all(det.branch == branch)


def test_mask_restricts_keypoints_and_blocks(camera_pre):
    mask = np.zeros(camera_pre.image.shape, bool)
    mask[40:150, 60:200] = True
    det = detect(camera_pre.image, camera_pre.image_u8, mask=mask)
    col, row = np.rint(det.xy).astype(int).T
    assert len(det) > 0 and mask[row, col].all()
    blocks = np.zeros_like(det.selected)
    blocks[40 // 32 : 150 // 32 + 1, 60 // 32 : 200 // 32 + 1] = True
    assert not np.any(det.selected & ~blocks)


def test_constant_image_gives_empty_detections():
    u8 = np.full((96, 128), 100, np.uint8)
    det = detect(u8.astype(np.float32) / 255, u8)
    assert len(det) == 0 and det.xy.shape == (0, 2) and det.xy.dtype == np.float32
    assert det.scale.shape == (0,) and det.branch.shape == (0,) and det.branch.dtype == np.uint8
    assert det.selected.shape == (3, 4) and not det.selected.any()
