"""Known answers of the similarity and error measures."""

from __future__ import annotations

import numpy as np
import pytest

from register.metrics import mi_codes, mutual_information, mutual_information_coded, ncc, overlap, tre


def test_ncc_known_values():
    a = np.arange(100, dtype=np.uint8)
    assert ncc(a, a) == pytest.approx(1.0)
    assert ncc(a, 255 - a) == pytest.approx(-1.0)
    assert ncc(a, np.full(100, 7, np.uint8)) == 0.0
    assert ncc(np.zeros(0), np.zeros(0)) == 0.0


def test_mutual_information_known_values():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, 200_000).astype(np.uint8)
    # Identical uniform samples on 32 bins: MI = H = log(32).
    assert mutual_information(a, a) == pytest.approx(np.log(32), rel=1e-3)
    # Inverted contrast carries the same information: MI is blind to polarity.
    assert mutual_information(a, 255 - a) == pytest.approx(np.log(32), rel=1e-3)
    b = rng.integers(0, 256, 200_000).astype(np.uint8)
    assert mutual_information(a, b) < 0.01
    assert mutual_information(a[:0], b[:0]) == 0.0


def test_overlap_identity_and_shift(camera):
    full = np.full(camera.shape, 255, np.uint8)
    o = overlap(camera, camera, full, full, np.eye(3))
    assert o.fraction == pytest.approx(1.0) and o.ncc == pytest.approx(1.0)
    shifted = overlap(camera, camera, full, full, np.array([[1.0, 0, 100], [0, 1, 0], [0, 0, 1]]))
    assert shifted.fraction == pytest.approx(412 / 512, abs=0.01)
    assert shifted.ncc < 0.5


def test_tre_known_answer():
    pm = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    m = np.array([[1.0, 0, 3.0], [0, 1.0, 4.0], [0, 0, 1.0]])
    t = tre(m, pm, pm, (30, 40))
    assert np.allclose(t.errors, 5.0)
    assert t.median == pytest.approx(5.0) and t.rtre == pytest.approx(5.0 / 50.0)


def test_coded_mutual_information_of_a_subset_is_the_subsets_own():
    # The MI search codes the fixed level once and samples the codes where the images overlap:
    # that must be the MI of the sampled grey levels themselves.
    rng = np.random.default_rng(1)
    a = rng.integers(0, 256, (120, 90)).astype(np.uint8)
    b = (a // 2 + rng.integers(0, 60, a.shape)).astype(np.uint8)
    where = rng.random(a.shape) < 0.3
    codes = mi_codes(a)
    assert mutual_information_coded(codes[where], b[where]) == pytest.approx(
        mutual_information(a[where], b[where]), abs=1e-12
    )
    assert mutual_information_coded(codes, b, valid=where) == pytest.approx(
        mutual_information(a[where], b[where]), abs=1e-12
    )
    assert mutual_information_coded(codes[where], b[where]) > 0.1
    assert mutual_information_coded(codes, b, valid=np.zeros(a.shape, bool)) == 0.0
    assert mutual_information_coded(codes[:0, 0], b[:0, 0]) == 0.0
