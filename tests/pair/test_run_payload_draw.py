"""One pair from files to a verified homography, its JSON documents and its drawings (samples/pair)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import ahfd
from ahfd.config import AHFDConfig, MatchConfig
from infra.output import SCHEMA_VERSION
from pair import (
    HomographyConfig,
    PairResult,
    draw_keypoints,
    draw_matches,
    features_payload,
    load_homography,
    match_payload,
    run_pair,
)
from pair.draw import DRAWING_MAX_SIDE, DRAWN_MATCHES, display_bgr
from pair.payload import f32
from tests.observers import MATCH_ENTITIES, ListObserver

SAMPLES = Path(__file__).resolve().parents[2] / "samples" / "pair"
PATHS = (SAMPLES / "image1.png", SAMPLES / "image2.png")


@pytest.fixture(scope="module")
def recorded() -> tuple[PairResult, ListObserver, list[str]]:
    observer, steps = ListObserver(), []
    return run_pair(PATHS, observer=observer, progress=steps.append), observer, steps


def test_run_pair_finds_the_known_homography(recorded: tuple, corner_error) -> None:
    pair, _, steps = recorded
    assert pair.fit.verified and pair.fit.H is not None
    assert corner_error(pair.fit.H, load_homography(SAMPLES / "H_1to2.json"), 512, 512) < 3.0
    assert pair.paths == PATHS and pair.images[0].shape == (512, 512)
    assert len(steps) == 5 and steps[0].startswith("reading") and steps[-1] == "fitting a homography (magsac)"


def test_run_pair_logs_both_images_and_the_pair(recorded: tuple) -> None:
    pair, observer, _ = recorded
    paths = set(observer.by_path())
    assert {f"match/pair/{e}" for e in MATCH_ENTITIES} <= paths
    assert {"detect/image1/input", "detect/image2/keypoints/blob"} <= paths
    assert len(observer.by_path()["match/pair/inliers"][1]) == pair.fit.inliers.sum()


def test_features_payload_holds_every_keypoint_and_the_versions(recorded: tuple, tmp_path: Path) -> None:
    pair, _, _ = recorded
    f = pair.features[0]
    doc = json.loads(json.dumps(features_payload(PATHS[0], f, AHFDConfig(), tmp_path / "d.npy")))
    assert doc["ahfd_version"] == ahfd.__version__ and doc["schema_version"] == SCHEMA_VERSION
    assert doc["count"] == len(f) == len(doc["keypoints"]["xy"]) and doc["counts"] == f.counts()
    assert (doc["width"], doc["height"]) == (512, 512) and doc["descriptor"]["shape"] == [len(f), 64]
    np.testing.assert_array_equal(np.float32(doc["keypoints"]["scale"]), f.scale)
    assert doc["descriptor"]["file"] == str(tmp_path / "d.npy")


def test_f32_gives_the_shortest_decimals_that_read_back_exactly() -> None:
    values = np.float32([[0.1, 1 / 3], [2.5, 1e-8]])
    listed = f32(values)
    np.testing.assert_array_equal(np.float32(listed), values)
    assert listed[0][0] == 0.1 and listed[1][0] == 2.5


def test_match_payload_records_the_fit_and_every_setting(recorded: tuple) -> None:
    pair, _, _ = recorded
    config, match_config, homography = AHFDConfig(), MatchConfig(), HomographyConfig()
    doc = json.loads(json.dumps(match_payload(pair, config, match_config, homography), allow_nan=False))
    assert doc["ahfd_version"] == ahfd.__version__ and doc["schema_version"] == SCHEMA_VERSION
    assert doc["verified"] is True and doc["inliers"] == int(pair.fit.inliers.sum())
    np.testing.assert_allclose(doc["H"], pair.fit.H, rtol=1e-12)
    assert doc["matches"] == len(pair.matches) and doc["features"]["image2"]["count"] == len(pair.features[1])
    assert doc["homography"]["estimator"] == "magsac" and doc["config"] == json.loads(
        json.dumps(config.options())
    )


def test_drawings_are_8_bit_bgr(recorded: tuple) -> None:
    pair, _, _ = recorded
    keypoints = draw_keypoints(pair.images[0], pair.features[0])
    assert keypoints.shape == (512, 512, 3) and keypoints.dtype == np.uint8
    assert not np.array_equal(keypoints, display_bgr(pair.images[0]))  # something is drawn
    matches = draw_matches(pair)
    assert matches.dtype == np.uint8 and max(matches.shape[:2]) <= DRAWING_MAX_SIDE
    assert matches.shape[1] > matches.shape[0]  # side by side


def test_display_bgr_of_a_16_bit_image_spans_8_bits() -> None:
    ramp = np.tile(np.linspace(0, 65535, 64).astype(np.uint16), (16, 1))
    shown = display_bgr(ramp)
    assert shown.shape == (16, 64, 3) and shown[0, 0, 0] == 0 and shown[0, -1, 0] == 255
    assert DRAWN_MATCHES > 0 and cv2.imencode(".png", shown)[0]
