"""The table of methods: every entry builds a Feature2D whose defaultNorm() fits its descriptors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bench.methods import METHODS, create, is_baseline, split_known


@pytest.mark.parametrize("name", list(METHODS))
def test_every_method_describes_with_the_norm_it_reports(name: str, camera: np.ndarray) -> None:
    detector = create(name)
    keypoints, descriptors = detector.detectAndCompute(camera, None)
    assert len(keypoints) > 10 and descriptors is not None and len(descriptors) == len(keypoints)
    binary = int(detector.defaultNorm()) in (cv2.NORM_HAMMING, cv2.NORM_HAMMING2)
    assert descriptors.dtype == (np.uint8 if binary else np.float32)


def test_the_ahfd_variants_are_the_only_non_baselines() -> None:
    assert [n for n in METHODS if not is_baseline(n)] == ["ahfd", "ahfd-binary"]
    assert is_baseline("not-in-the-table")


def test_unknown_names_are_split_off_and_refused() -> None:
    assert split_known(("orb", "nope", "orb", "sift")) == (("orb", "sift"), ("nope",))
    with pytest.raises(KeyError, match="known methods: ahfd"):
        create("nope")
