"""The view-synthesis retry of ``ahfd match``: run_pair, its JSON, its summary and the CLI flag."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data
from typer.testing import CliRunner

import cli
from ahfd.views import ViewConfig
from pair import HomographyConfig, match_payload, run_pair
from pair.homography import plausible
from pair.views import views_payload, views_summary
from tests.observers import ListObserver
from tests.tilted import tilted

HOMOGRAPHY = HomographyConfig()
SAMPLES = Path(__file__).resolve().parents[2] / "samples" / "pair"


@pytest.fixture(scope="module")
def hard_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[tuple[Path, Path], np.ndarray]:
    """skimage's astronaut and the same under a tilt of 3.5 (the plain match fails on it)."""
    gray = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2GRAY)
    gray = cv2.resize(gray, None, fx=0.75, fy=0.75, interpolation=cv2.INTER_AREA)
    other, h_true = tilted(gray, 3.5, 30.0)
    folder = tmp_path_factory.mktemp("tilted")
    paths = (folder / "front.png", folder / "tilted.png")
    cv2.imwrite(str(paths[0]), gray)
    cv2.imwrite(str(paths[1]), other)
    return paths, h_true


def test_plausible_rejects_horizon_crossing_and_folded_homographies() -> None:
    size = (100, 200)
    assert plausible(np.eye(3), size)
    assert plausible(np.array([[0.5, 0.1, 3.0], [-0.2, 1.5, 7.0], [1e-4, 2e-4, 1.0]]), size)
    assert not plausible(None, size)
    # The line at infinity runs through the image: w = 1 - x / 100 changes sign at x = 100.
    assert not plausible(np.array([[1.0, 0, 0], [0, 1.0, 0], [-0.01, 0, 1.0]]), size)
    # A mirror turns the outline the other way round.
    assert not plausible(np.diag([-1.0, 1.0, 1.0]), size)


def test_a_failed_plain_match_is_retried_on_views(hard_pair, corner_error) -> None:
    paths, h_true = hard_pair
    plain = run_pair(paths, views=None)
    assert not plain.fit.verified and plain.views is None
    observer, steps = ListObserver(), []
    pair = run_pair(paths, observer=observer, progress=steps.append)
    assert pair.fit.verified and pair.views is not None and pair.views.verified
    h, w = pair.images[0].shape[:2]
    assert corner_error(pair.fit.H, h_true, w, h) < 3.0
    assert len(steps) == 6 and "synthetic views" in steps[-1]
    found = pair.views.search.found
    assert found is not None and found.step == "image1" and found.views[0].tilt > 1
    # Guided matching refines the fit: more inliers than the verifying view pair's own fit.
    assert pair.fit.inliers.sum() > pair.views.verified_inliers > 0
    assert pair.features[0].image_size == (h, w)
    by_path = observer.by_path()
    assert "view synthesis" in by_path["match/pair/summary"][1]
    assert f"{pair.views.search.tried} view pairs" in by_path["match/pair/summary"][1]


def test_the_json_says_which_views_verified(hard_pair) -> None:
    paths, _ = hard_pair
    pair = run_pair(paths)
    doc = json.loads(json.dumps(match_payload(pair, *_configs())))
    views = doc["views"]
    assert views["used"] and views["verified"] and views["step"] == "image1"
    assert views["view1"]["tilt"] > 1 and views["view2"] == {"tilt": 1.0, "angle": 0.0}
    assert views["tried"] >= 1 and views["synthesized"]["image1"] >= 1 and views["seconds"] > 0
    assert views["plain"]["verified"] is False and views["config"]["tilts"] == list(ViewConfig().tilts)
    assert doc["verified"] is True
    assert "verified in step image1" in views_summary(pair.views)[0]


def test_an_easy_pair_runs_no_retry() -> None:
    pair = run_pair((SAMPLES / "image1.png", SAMPLES / "image2.png"))
    assert pair.fit.verified and pair.views is None
    assert views_payload(pair.views) == {"used": False} and views_summary(pair.views) == []


def test_a_retry_that_verifies_nothing_keeps_the_plain_result(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(a), cv2.GaussianBlur(rng.integers(0, 255, (96, 96), dtype=np.uint8), (0, 0), 1.0))
    cv2.imwrite(str(b), cv2.GaussianBlur(rng.integers(0, 255, (96, 96), dtype=np.uint8), (0, 0), 1.0))
    config = ViewConfig(tilts=(2.0,), max_pairs=2)
    pair = run_pair((a, b), views=config)
    assert not pair.fit.verified and pair.views is not None and not pair.views.verified
    assert pair.views.search.tried == 5 + 5 + 2 and pair.views.search.steps == ("image1", "image2", "both")
    doc = views_payload(pair.views)
    assert doc["used"] and not doc["verified"] and doc["view1"] is None and doc["step"] is None
    assert "none verified" in views_summary(pair.views)[0]


def test_the_cli_retries_unless_told_not_to(hard_pair, tmp_path: Path) -> None:
    paths, _ = hard_pair
    runner = CliRunner()
    off = runner.invoke(cli.app, ["match", *map(str, paths), "--no-views", "-o", str(tmp_path / "off.json")])
    assert off.exit_code == 1 and json.loads((tmp_path / "off.json").read_text())["views"] == {"used": False}
    on = runner.invoke(cli.app, ["match", *map(str, paths), "-o", str(tmp_path / "on.json")])
    assert on.exit_code == 0, on.output
    assert "view synthesis: plain match unverified" in on.stdout
    assert json.loads((tmp_path / "on.json").read_text())["views"]["verified"] is True


def _configs():
    from ahfd.config import AHFDConfig, MatchConfig

    return AHFDConfig(), MatchConfig(), HOMOGRAPHY
