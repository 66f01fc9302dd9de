import numpy as np
import pytest

from ahfd.config import EntropyConfig
from ahfd.entropy import (
    BlockEntropy,
    block_budget,
    block_entropy,
    entropy_threshold,
    select_by_budget,
    total_budget,
)


def test_constant_image_has_zero_entropy():
    result = block_entropy(np.full((64, 96), 137, np.uint8), 32)
    np.testing.assert_allclose(result.entropy, np.zeros((2, 3)), atol=1e-7)
    assert result.entropy.dtype == np.float32 and result.block_size == 32


def test_two_equally_frequent_levels_in_different_bins_give_one_bit():
    image = np.zeros((32, 32), np.uint8)
    image[:, ::2] = 200
    assert block_entropy(image, 32, 32).entropy[0, 0] == pytest.approx(1.0, abs=1e-6)


def test_two_levels_in_the_same_bin_give_zero_bits():
    image = np.zeros((32, 32), np.uint8)
    image[:, ::2] = 7  # 0 and 7 both fall in bin 0 of 32 (8 grey levels per bin)
    assert block_entropy(image, 32, 32).entropy[0, 0] == pytest.approx(0.0, abs=1e-7)


@pytest.mark.parametrize(("levels", "bits"), [(2, 1.0), (4, 2.0), (8, 3.0), (32, 5.0)])
def test_uniform_levels_give_log2_levels_bits(levels, bits):
    values = (np.arange(32 * 32) % levels) * (256 // levels)
    image = values.reshape(32, 32).astype(np.uint8)
    assert block_entropy(image, 32, 32).entropy[0, 0] == pytest.approx(bits, abs=1e-5)


def test_entropy_is_bounded_by_log2_bins(rng):
    image = rng.integers(0, 256, (64, 64), dtype=np.uint8)
    result = block_entropy(image, 32, 4)
    assert result.entropy.max() <= 2.0 + 1e-6 and result.entropy.min() > 1.9


def test_partial_blocks_at_the_edges_are_included():
    image = np.zeros((40, 50), np.uint8)
    image[32:, 32:][:, ::2] = 255  # bottom-right partial block: 8x18 px, two levels equally
    result = block_entropy(image, 32)
    assert result.entropy.shape == (2, 2)
    np.testing.assert_allclose(result.entropy, [[0, 0], [0, 1]], atol=1e-6)


@pytest.mark.parametrize("bins", [2, 5, 32, 256])
# (260, 3) with blocks of 1 px: more than 256 block rows, the bincount fallback.
@pytest.mark.parametrize(("shape", "size"), [((70, 90), 16), ((33, 47), 8), ((260, 3), 1)])
def test_block_entropy_matches_a_per_block_histogram(rng, bins, shape, size):
    image = (rng.normal(128, 40, shape).clip(0, 255)).astype(np.uint8)
    result = block_entropy(image, size, bins)
    assert result.entropy.shape == (-(-shape[0] // size), -(-shape[1] // size))
    for by in range(result.entropy.shape[0]):
        for bx in range(result.entropy.shape[1]):
            block = image[by * size : (by + 1) * size, bx * size : (bx + 1) * size]
            counts, _ = np.histogram(block, bins=bins, range=(0, 256))  # 256 / bins grey levels each
            p = counts[counts > 0] / block.size
            assert result.entropy[by, bx] == pytest.approx(-(p * np.log2(p)).sum(), abs=1e-5)


def test_block_index_maps_points_to_row_major_blocks():
    result = BlockEntropy(np.zeros((2, 3), np.float32), 32)
    xy = np.array([[0, 0], [31.9, 0], [32, 0], [95, 63], [40, 33], [-5, -5], [500, 500]], np.float32)
    np.testing.assert_array_equal(result.block_index(xy), [0, 0, 1, 5, 4, 0, 5])


def test_threshold_is_mean_minus_k_std():
    entropy = np.array([1.0, 2.0, 3.0, 4.0, 5.0], np.float32)
    expected = 3.0 - 0.5 * np.sqrt(2.0)
    config = EntropyConfig(entropy_k=0.5, min_entropy=0.0)
    assert entropy_threshold(entropy, config) == pytest.approx(expected, rel=1e-6)


def test_threshold_has_a_floor():
    entropy = np.array([0.0, 0.0, 4.0, 4.0], np.float32)  # mean 2, std 2: 2 - 1.5 * 2 < 0
    assert entropy_threshold(entropy, EntropyConfig(min_entropy=0.7)) == pytest.approx(0.7)


def test_explicit_threshold_overrides_the_adaptive_one():
    assert entropy_threshold(np.array([5.0, 5.0]), EntropyConfig(entropy_threshold=1.25)) == 1.25


def test_threshold_of_no_blocks_is_the_floor():
    assert entropy_threshold(np.zeros(0, np.float32), EntropyConfig(min_entropy=0.3)) == pytest.approx(0.3)


def test_budget_is_proportional_to_entropy_with_slack():
    entropy = np.array([[1.0, 2.0], [0.0, 3.0]])
    selected = np.array([[True, True], [True, False]])
    # 3 selected blocks: the total budget is max_keypoints (10) in every budget rule
    config = EntropyConfig(max_keypoints=10, block_budget_slack=1.0)
    np.testing.assert_array_equal(block_budget(entropy, selected, config), [4, 7, 0, 0])
    config = EntropyConfig(max_keypoints=10, block_budget_slack=2.0)
    np.testing.assert_array_equal(block_budget(entropy, selected, config), [7, 14, 0, 0])


def test_budget_gives_every_informative_selected_block_at_least_one():
    entropy = np.array([[0.01, 5.0, 5.0, 5.0]])
    budget = block_budget(
        entropy, np.ones((1, 4), bool), EntropyConfig(max_keypoints=1, block_budget_slack=1.0)
    )
    assert budget.min() == 1


def test_budget_without_selected_blocks_is_zero():
    budget = block_budget(np.ones((2, 2)), np.zeros((2, 2), bool), EntropyConfig())
    np.testing.assert_array_equal(budget, 0)
    assert budget.dtype == np.int64


def test_total_budget_is_a_density_per_selected_block_capped_by_max_keypoints():
    selected = np.zeros((4, 4), bool)
    selected[:2, :3] = True
    assert total_budget(selected, EntropyConfig(keypoints_per_block=2.5)) == 15
    assert total_budget(selected, EntropyConfig(keypoints_per_block=8, max_keypoints=20)) == 20


def test_select_keeps_the_strongest_within_each_block_budget():
    block = np.array([0, 0, 0, 1, 1, 2, 2])
    strength = np.array([0.1, 0.9, 0.5, 0.2, 0.3, 0.7, 0.8])
    kept = select_by_budget(block, strength, np.array([2, 1, 0]), max_keypoints=100)
    np.testing.assert_array_equal(kept, [1, 2, 4])  # strongest first


def test_select_applies_the_overall_cap_to_the_strongest():
    block = np.array([0, 0, 1, 1])
    strength = np.array([0.4, 0.3, 0.9, 0.1])
    kept = select_by_budget(block, strength, np.array([5, 5]), max_keypoints=2)
    np.testing.assert_array_equal(kept, [2, 0])


def test_select_never_exceeds_any_block_budget(rng):
    block = rng.integers(0, 20, 500)
    strength = rng.random(500)
    budget = rng.integers(0, 10, 20)
    kept = select_by_budget(block, strength, budget, max_keypoints=10_000)
    assert np.all(np.bincount(block[kept], minlength=20) <= budget)
    assert np.all(
        np.bincount(block[kept], minlength=20) == np.minimum(np.bincount(block, minlength=20), budget)
    )
    assert np.all(np.diff(strength[kept]) <= 0)
    for b in range(20):  # every dropped keypoint is weaker than every kept one of its block
        mine = block == b
        dropped = np.setdiff1d(np.nonzero(mine)[0], kept)
        kept_b = np.intersect1d(np.nonzero(mine)[0], kept)
        if dropped.size and kept_b.size:
            assert strength[dropped].max() <= strength[kept_b].min()


def test_select_of_nothing_is_empty():
    kept = select_by_budget(np.zeros(0, np.int64), np.zeros(0), np.array([3]), 10)
    assert kept.shape == (0,) and kept.dtype == np.int64
