"""AHFD on real image pairs with ground-truth homographies (../shared/data, see its README.md).

The data are third-party and live outside the repository; every test here
skips when they are absent. Protocol: ratio test 0.8, cv2.findHomography
RANSAC with a 3 px threshold, mean error of the four image corners.
"""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import ahfd
from ahfd import MatchConfig

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
PAIRS_FILE = DATA / "homography" / "pairs.json"
EASY_PAIRS = ["oxford/leuven/1-2", "oxford/bikes/1-2"]


@pytest.fixture(scope="module")
def pairs():
    if not PAIRS_FILE.is_file():
        pytest.skip(f"evaluation data not found at {PAIRS_FILE}")
    return {p["name"]: p for p in json.loads(PAIRS_FILE.read_text())}


def _load_pair(pairs, name):
    if name not in pairs:
        pytest.skip(f"{name} is not in {PAIRS_FILE}")
    entry = pairs[name]
    images = [
        cv2.imread(str(PAIRS_FILE.parent / entry[k]), cv2.IMREAD_UNCHANGED) for k in ("image1", "image2")
    ]
    if any(im is None for im in images):
        pytest.skip(f"images of {name} are missing or unreadable")
    return images[0], images[1], np.array(entry["H_1to2"], np.float64)


@pytest.mark.parametrize("name", EASY_PAIRS)
@pytest.mark.parametrize("descriptor", ["surf", "binary"])
def test_ahfd_recovers_the_ground_truth_homography(pairs, name, descriptor, corner_error):
    image1, image2, truth = _load_pair(pairs, name)
    detector = ahfd.AHFD(descriptor=descriptor)
    f1, f2 = detector.extract(image1), detector.extract(image2)
    m = ahfd.match(f1, f2, MatchConfig(ratio=0.8, adaptive_ratio=False))
    p1, p2 = m.points(f1, f2)
    estimate, inliers = cv2.findHomography(p1, p2, cv2.RANSAC, 3.0)
    assert estimate is not None and inliers.sum() >= 50
    assert corner_error(estimate, truth, image1.shape[1], image1.shape[0]) <= 3.0


def test_feature2d_interface_works_with_opencv_matching(pairs, corner_error):
    image1, image2, truth = _load_pair(pairs, EASY_PAIRS[0])
    detector = ahfd.AHFD(max_keypoints=1500)
    k1, d1 = detector.detectAndCompute(image1, None)
    k2, d2 = detector.detectAndCompute(image2, None)
    knn = cv2.BFMatcher(detector.defaultNorm()).knnMatch(d1, d2, k=2)
    good = [a for a, b in knn if a.distance < 0.8 * b.distance]
    p1 = np.float32([k1[g.queryIdx].pt for g in good])
    p2 = np.float32([k2[g.trainIdx].pt for g in good])
    estimate, _ = cv2.findHomography(p1, p2, cv2.RANSAC, 3.0)
    assert corner_error(estimate, truth, image1.shape[1], image1.shape[0]) <= 3.0
