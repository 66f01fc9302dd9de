import sys

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ahfd
from ahfd import InvalidParameterError, MatchConfig, match, match_descriptors
from ahfd.match import adaptive_ratio, knn2, row_distances

ahfd_match = sys.modules["ahfd.match"]


@pytest.fixture
def unit_descriptors(rng):
    d = rng.normal(size=(60, 64)).astype(np.float32)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.fixture
def bits(rng):
    return rng.integers(0, 256, (60, 32), dtype=np.uint8)


def test_identical_sets_match_to_the_identity(unit_descriptors):
    m = match_descriptors(unit_descriptors, unit_descriptors, cv2.NORM_L2)
    np.testing.assert_array_equal(m.query, np.arange(60))
    np.testing.assert_array_equal(m.train, np.arange(60))
    np.testing.assert_allclose(m.distance, 0.0, atol=1e-6)
    assert m.candidates == 60


def test_a_permutation_of_the_train_rows_is_recovered(unit_descriptors, rng):
    perm = rng.permutation(60)
    m = match_descriptors(unit_descriptors, unit_descriptors[perm], cv2.NORM_L2)
    assert len(m) == 60
    np.testing.assert_array_equal(perm[m.train], m.query)


def test_hamming_permutation_is_recovered(bits, rng):
    perm = rng.permutation(60)
    m = match_descriptors(bits, bits[perm], cv2.NORM_HAMMING)
    assert len(m) == 60
    np.testing.assert_array_equal(perm[m.train], m.query)


def test_distance_and_ratio_are_nearest_over_second_nearest():
    query = np.float32([[0, 0]])
    train = np.float32([[0, 2], [1, 0], [3, 4]])
    m = match_descriptors(query, train, cv2.NORM_L2, MatchConfig(min_matches=0))
    np.testing.assert_array_equal(m.train, [1])
    assert m.distance[0] == pytest.approx(1.0) and m.ratio[0] == pytest.approx(0.5)


def test_hamming_distance_counts_differing_bits():
    query = np.array([[0b1111_0000, 0]], np.uint8)
    train = np.array([[0b1111_0001, 0], [0, 0], [255, 255]], np.uint8)  # 1, 4 and 12 bits away
    m = match_descriptors(query, train, cv2.NORM_HAMMING, MatchConfig(min_matches=0))
    assert m.train[0] == 0 and m.distance[0] == pytest.approx(1.0) and m.ratio[0] == pytest.approx(1 / 4)


def test_ratio_test_rejects_ambiguous_duplicates(unit_descriptors):
    train = np.vstack([unit_descriptors[:1], unit_descriptors[:1], unit_descriptors[1:]])
    m = match_descriptors(unit_descriptors[:1] + 0.01, train, cv2.NORM_L2, MatchConfig(min_matches=0))
    assert len(m) == 0 and m.candidates == 1
    m = match_descriptors(unit_descriptors[:1], train, cv2.NORM_L2, MatchConfig(max_ratio=1.0))
    assert len(m) == 0  # ratio 1 never passes, whatever tau becomes


def test_ratio_threshold_is_strict():
    query = np.float32([[0, 0]])
    train = np.float32([[3, 0], [0, 4]])  # ratio exactly 0.75
    assert len(match_descriptors(query, train, cv2.NORM_L2, MatchConfig(ratio=0.75, min_matches=0))) == 0
    assert len(match_descriptors(query, train, cv2.NORM_L2, MatchConfig(ratio=0.76, min_matches=0))) == 1


RATIOS = np.array([0.1, 0.2, 0.5, 0.8, 0.85, 0.95], np.float32)


def test_tau_is_kept_when_enough_matches_pass():
    assert adaptive_ratio(RATIOS, MatchConfig(ratio=0.6, min_matches=3)) == 0.6


@pytest.mark.parametrize("min_matches", [4, 5])
def test_tau_rises_just_enough_for_min_matches(min_matches):
    tau = adaptive_ratio(RATIOS, MatchConfig(ratio=0.6, min_matches=min_matches, max_ratio=0.9))
    assert np.count_nonzero(tau > RATIOS) == min_matches
    assert tau == pytest.approx(RATIOS[min_matches - 1], abs=1e-5)


def test_tau_never_exceeds_max_ratio():
    assert adaptive_ratio(RATIOS, MatchConfig(ratio=0.6, min_matches=6, max_ratio=0.9)) == 0.9
    assert adaptive_ratio(RATIOS, MatchConfig(ratio=0.6, min_matches=100, max_ratio=0.9)) == 0.9


def test_tau_is_fixed_when_adaptation_is_off():
    assert adaptive_ratio(RATIOS, MatchConfig(ratio=0.6, min_matches=6, adaptive_ratio=False)) == 0.6


def test_tau_of_no_candidates_is_the_ratio():
    assert adaptive_ratio(np.zeros(0, np.float32), MatchConfig(ratio=0.7)) == 0.7


def test_adapted_tau_is_reported_and_applied(rng):
    query = rng.normal(size=(20, 8)).astype(np.float32)
    train = rng.normal(size=(40, 8)).astype(np.float32)  # unrelated: ratios near 1
    strict = match_descriptors(query, train, cv2.NORM_L2, MatchConfig(ratio=0.3, adaptive_ratio=False))
    loose = match_descriptors(
        query, train, cv2.NORM_L2, MatchConfig(ratio=0.3, min_matches=10, max_ratio=1.0)
    )
    assert strict.tau == 0.3 and loose.tau > 0.3
    assert len(loose) == 10 and np.all(loose.ratio < loose.tau)


def test_mutual_keeps_only_two_way_nearest_neighbours():
    query = np.float32([[1, 0], [0.9, 0.1]])
    train = np.float32([[1, 0], [0, 1]])
    config = MatchConfig(ratio=0.9, min_matches=0)
    np.testing.assert_array_equal(match_descriptors(query, train, cv2.NORM_L2, config).query, [0, 1])
    mutual = MatchConfig(ratio=0.9, min_matches=0, mutual=True)
    np.testing.assert_array_equal(match_descriptors(query, train, cv2.NORM_L2, mutual).query, [0])


@pytest.mark.parametrize(("n1", "n2"), [(0, 10), (10, 0), (0, 0)])
def test_no_features_on_either_side_give_empty_matches(unit_descriptors, n1, n2):
    m = match_descriptors(unit_descriptors[:n1], unit_descriptors[:n2], cv2.NORM_L2)
    assert len(m) == 0 and m.candidates == 0
    assert m.query.dtype == np.int32 and m.train.dtype == np.int32
    assert m.distance.dtype == np.float32 and m.ratio.dtype == np.float32
    assert m.dmatches() == []


def test_a_single_train_row_gives_no_ratio_candidates(unit_descriptors):
    m = match_descriptors(unit_descriptors[:5], unit_descriptors[:1], cv2.NORM_L2)
    assert len(m) == 0 and m.candidates == 0


def test_knn2_pads_a_single_train_row():
    dist, idx = knn2(np.float32([[0, 0]]), np.float32([[3, 4]]), cv2.NORM_L2)
    np.testing.assert_array_equal(idx, [[0, -1]])
    assert dist[0, 0] == pytest.approx(5.0) and np.isinf(dist[0, 1])


def test_descriptor_lengths_must_agree(unit_descriptors):
    with pytest.raises(InvalidParameterError, match=r"shapes \(60, 64\) and \(60, 32\) cannot be matched"):
        match_descriptors(unit_descriptors, unit_descriptors[:, :32], cv2.NORM_L2)


def test_l2_matching_needs_float_descriptors(bits):
    with pytest.raises(InvalidParameterError, match="L2 matching needs float descriptors, got uint8"):
        match_descriptors(bits, bits, cv2.NORM_L2)


def test_hamming_matching_needs_uint8_descriptors(unit_descriptors):
    with pytest.raises(InvalidParameterError, match="Hamming matching needs uint8 descriptors"):
        match_descriptors(unit_descriptors, unit_descriptors, cv2.NORM_HAMMING)


def test_descriptors_must_be_2d(unit_descriptors):
    with pytest.raises(InvalidParameterError, match="cannot be matched"):
        match_descriptors(unit_descriptors[0], unit_descriptors, cv2.NORM_L2)


def test_float64_and_mixed_float_descriptors_match(unit_descriptors, rng):
    perm = rng.permutation(60)
    d64 = unit_descriptors.astype(np.float64)
    for query, train in ((d64, d64[perm]), (unit_descriptors, d64[perm])):
        m = match_descriptors(query, train, cv2.NORM_L2)
        assert len(m) == 60
        np.testing.assert_array_equal(perm[m.train], m.query)


def test_features_with_different_norms_cannot_be_matched():
    blank = np.zeros((64, 64), np.uint8)
    surf, binary = ahfd.extract(blank), ahfd.AHFD(descriptor="binary").extract(blank)
    with pytest.raises(InvalidParameterError, match="different norms"):
        match(surf, binary)


def test_matches_convert_to_points_and_dmatches(camera):
    f = ahfd.extract(camera)
    m = match(f, f)
    assert len(m) >= 0.95 * len(f) > 0
    np.testing.assert_array_equal(m.query, m.train)
    p1, p2 = m.points(f, f)
    np.testing.assert_array_equal(p1, f.xy[m.query])
    np.testing.assert_array_equal(p2, f.xy[m.train])
    dm = m.dmatches()
    assert [(d.queryIdx, d.trainIdx) for d in dm] == list(
        zip(m.query.tolist(), m.train.tolist(), strict=True)
    )


@pytest.mark.parametrize("norm", [cv2.NORM_L2, cv2.NORM_L1, cv2.NORM_HAMMING])
def test_row_distances_equal_opencvs_norm_of_each_row(rng, norm):
    if norm == cv2.NORM_HAMMING:
        a, b = (rng.integers(0, 256, (20, 32)).astype(np.uint8) for _ in range(2))
    else:
        a, b = (rng.normal(size=(20, 64)).astype(np.float32) for _ in range(2))
    expected = [cv2.norm(x, y, norm) for x, y in zip(a, b, strict=True)]
    got = row_distances(a, b, norm)
    assert got.dtype == np.float32 and got.shape == (20,)
    np.testing.assert_allclose(got, expected, rtol=1e-5)


def test_row_distances_reject_other_norms():
    with pytest.raises(InvalidParameterError, match=r"norm=\d+ is not supported"):
        row_distances(np.zeros((1, 4), np.float32), np.zeros((1, 4), np.float32), cv2.NORM_INF)


def _opencv_knn2(query, train):
    """OpenCV's brute force: what knn2 gives where the screen has no bound."""
    dist, idx = cv2.batchDistance(query, train, cv2.CV_32F, normType=cv2.NORM_L2, K=2)
    return dist, idx


def _unit(rng, n):
    d = rng.normal(size=(n, 64)).astype(np.float32)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _descriptors(rng, kind):
    if kind == "unit":
        return _unit(rng, 700), _unit(rng, 800)
    if kind == "duplicates":
        query = _unit(rng, 700)
        train = np.repeat(query[:400], 2, axis=0)
        train[::3] += np.float32(1e-7)
        return query, train
    query = (rng.integers(0, 3, (700, 64)) / 4).astype(np.float32)
    train = np.concatenate([query[rng.integers(0, 700, 300)], (rng.integers(0, 3, (500, 64)) / 4)])
    return query, train.astype(np.float32)


@pytest.mark.parametrize("kind", ["unit", "duplicates", "quantised", "small"])
def test_knn2_finds_the_two_nearest(rng, kind):
    # Against float64 brute force: the distances agree to float32 rounding, and each chosen
    # neighbour is at the true first or second distance (near-ties may be taken either way).
    query, train = _descriptors(rng, kind) if kind != "small" else (_unit(rng, 5), _unit(rng, 3))
    dist, idx = knn2(query, train, cv2.NORM_L2)
    assert dist.dtype == np.float32 and idx.dtype == np.int32 and idx.shape == (len(query), 2)
    exact = np.linalg.norm(query[:, None, :].astype(np.float64) - train[None].astype(np.float64), axis=2)
    best = np.sort(exact, axis=1)[:, :2]
    np.testing.assert_allclose(dist, best, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.take_along_axis(exact, idx, axis=1), best, rtol=1e-5, atol=1e-6)
    assert np.all(idx[:, 0] != idx[:, 1])


def test_knn2_orders_exact_ties_by_train_row(rng):
    query = _unit(rng, 300)
    train = np.repeat(_unit(rng, 400), 2, axis=0)  # every train row twice: exact ties
    dist, idx = knn2(query, train, cv2.NORM_L2)
    np.testing.assert_array_equal(dist[:, 0], dist[:, 1])
    np.testing.assert_array_equal(idx[:, 0] % 2, 0)
    np.testing.assert_array_equal(idx[:, 1], idx[:, 0] + 1)


def test_knn2_does_not_depend_on_the_threads(rng):
    query, train = _unit(rng, 2500), _unit(rng, 600)
    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(1)
        serial = knn2(query, train, cv2.NORM_L2)
        cv2.setNumThreads(max(2, before))
        spread = knn2(query, train, cv2.NORM_L2)
    finally:
        cv2.setNumThreads(before)
    for a, b in zip(serial, spread, strict=True):
        np.testing.assert_array_equal(a, b)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 40),
    m=st.integers(2, 60),
    d=st.integers(1, 70),
    levels=st.integers(1, 4),
    seed=st.integers(0, 2**16),
)
def test_knn2_is_the_brute_force_two_nearest(n, m, d, levels, seed):
    # Small integer descriptors: every sum is exact in float32, so the neighbours must be the
    # stable brute-force order exactly, exact ties (lower train row first) included.
    rng = np.random.default_rng(seed)
    query = rng.integers(0, levels + 1, (n, d)).astype(np.float32)
    train = rng.integers(0, levels + 1, (m, d)).astype(np.float32)
    dist, idx = knn2(query, train, cv2.NORM_L2)
    d2 = ((query[:, None, :].astype(np.int64) - train[None].astype(np.int64)) ** 2).sum(2)
    two = np.argsort(d2, axis=1, kind="stable")[:, :2]
    np.testing.assert_array_equal(idx, two)
    np.testing.assert_array_equal(dist, np.sqrt(np.take_along_axis(d2, two, axis=1)).astype(np.float32))


def test_screen_keeps_every_true_nearest_pair(rng):
    query, train = _unit(rng, 600), _unit(rng, 500)
    values, limit = ahfd_match._screen(query, train)(slice(None))
    keep = values <= limit[:, None]
    d = np.linalg.norm(query[:, None, :].astype(np.float64) - train[None], axis=2)
    two = np.argsort(d, axis=1, kind="stable")[:, :2]
    assert np.all(np.take_along_axis(keep, two, axis=1))
    assert keep.sum(1).mean() < 4  # and little else


def test_knn2_without_a_finite_bound_is_opencvs(rng):
    query, train = _unit(rng, 600), _unit(rng, 500)
    train[7, 3] = np.inf
    assert ahfd_match._screen(query, train) is None
    dist, idx = knn2(query, train, cv2.NORM_L2)
    ref_dist, ref_idx = _opencv_knn2(query, train)
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_array_equal(dist, ref_dist)


def _near_by_brute_force(xy, queries, radius, k):
    """Reference for ``near``: every distance, strictly inside ``radius``, nearest first (ties: lower row)."""
    out = np.full((len(queries), k), -1, np.int64)
    for i, q in enumerate(np.asarray(queries, np.float64)):
        d2 = ((xy.astype(np.float64) - q) ** 2).sum(1)
        inside = np.flatnonzero(d2 < radius * radius)
        inside = inside[np.lexsort((inside, d2[inside]))][:k]
        out[i, : len(inside)] = inside
    return out


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(0, 60),
    m=st.integers(0, 80),
    radius=st.floats(0.5, 40.0),
    k=st.integers(1, 12),
    spread=st.sampled_from([1.0, 30.0, 400.0]),
    seed=st.integers(0, 2**16),
)
def test_near_is_the_brute_force_neighbour_search(n, m, radius, k, spread, seed):
    rng = np.random.default_rng(seed)
    # Points on a coarse lattice give equal distances, so that the tie rule is exercised.
    xy = (np.round(rng.random((m, 2)) * spread * 2) / 2).astype(np.float32)
    queries = rng.random((n, 2)) * (spread + 2 * radius) - radius
    got = ahfd_match.near(xy, queries, radius, k)
    assert got.shape == (n, k) and got.dtype == np.int64
    np.testing.assert_array_equal(got, _near_by_brute_force(xy, queries, radius, k))


def test_near_leaves_out_a_point_at_exactly_the_radius():
    xy = np.array([[0.0, 0.0], [3.0, 4.0], [1.0, 1.0]], np.float32)
    np.testing.assert_array_equal(ahfd_match.near(xy, [[0.0, 0.0]], 5.0, 3), [[0, 2, -1]])


@pytest.mark.parametrize("radius, k", [(0.0, 4), (-1.0, 4), (float("nan"), 4), (3.0, 0)])
def test_near_rejects_a_bad_radius_or_k(radius, k):
    with pytest.raises(InvalidParameterError, match="radius"):
        ahfd_match.near(np.zeros((3, 2), np.float32), np.zeros((2, 2)), radius, k)


def test_near_rejects_a_query_that_is_not_finite():
    with pytest.raises(InvalidParameterError, match="not finite"):
        ahfd_match.near(np.zeros((3, 2), np.float32), [[0.0, np.inf]], 3.0, 2)


@pytest.mark.parametrize("kind", ["float", "bits"])
def test_best_of_picks_the_nearest_descriptor_among_the_candidates(rng, kind):
    if kind == "float":
        query = rng.normal(size=(50, 64)).astype(np.float32)
        train = rng.normal(size=(70, 64)).astype(np.float32)
        norm = cv2.NORM_L2
    else:
        query = rng.integers(0, 256, (50, 32), dtype=np.uint8)
        train = rng.integers(0, 256, (70, 32), dtype=np.uint8)
        norm = cv2.NORM_HAMMING
    candidates = np.full((50, 6), -1, np.int64)
    counts = rng.integers(0, 7, 50)
    for i, c in enumerate(counts):
        candidates[i, :c] = rng.choice(70, c, replace=False)
    best, dist = ahfd_match.best_of(query, train, candidates, norm)
    assert best.dtype == np.int64 and dist.dtype == np.float32
    for i, c in enumerate(counts):
        if c == 0:
            assert best[i] == -1 and dist[i] == np.inf
            continue
        d = row_distances(np.repeat(query[i : i + 1], c, 0), train[candidates[i, :c]], norm)
        assert best[i] == candidates[i, np.argmin(d)]
        np.testing.assert_allclose(dist[i], d.min(), rtol=1e-5)


def test_best_of_gives_a_tie_to_the_earlier_candidate():
    query = np.zeros((1, 64), np.float32)
    train = np.zeros((3, 64), np.float32)
    train[0, 0] = 2.0
    best, dist = ahfd_match.best_of(query, train, np.array([[0, 2, 1]]), cv2.NORM_L2)
    assert best[0] == 2 and dist[0] == 0.0
