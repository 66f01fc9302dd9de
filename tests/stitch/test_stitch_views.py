"""The view-synthesis retry of images the plain matches leave out (``stitch.views``)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import skimage.data
from typer.testing import CliRunner

import ahfd
import cli
import stitch
import stitch.views
from ahfd.config import MatchConfig
from ahfd.views import IDENTITY, ViewConfig, ViewMatch, ViewSearch
from stitch.pairs import Fitting, find_features, match_pairs
from stitch.views import appended, plausible, retry_left_out
from tests.observers import ListObserver
from tests.tilted import tilted

PANORAMA = Fitting(MatchConfig(), "homography", "magsac", 3.0, 1.0)
TILT, PHI = 3.0, 30.0
NAMES = ("a", "b")


@pytest.fixture(scope="module")
def slanted() -> tuple[list[np.ndarray], np.ndarray]:
    """Two overlapping crops of skimage's astronaut, the second seen at a slant (tilt 3): the plain
    match fails on it. With the map from image 1 to image 2 (3x3, pixels)."""
    img = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
    first, second = img[:, :380], img[:, 130:]
    other, m = tilted(second, TILT, PHI)
    shift = np.array([[1.0, 0.0, -130.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    return [np.ascontiguousarray(first), other], m @ shift


def _plain(images: list[np.ndarray]) -> tuple[list[ahfd.Features], list[stitch.types.PairFit]]:
    config = stitch.StitchConfig().features
    features = find_features(images, [None] * len(images), ["a", "b"][: len(images)], config, ListObserver())
    return features, match_pairs(features, PANORAMA, None)


def test_appended_keeps_the_features_and_indexes_the_new_keypoints() -> None:
    rng = np.random.default_rng(0)
    image = (rng.random((96, 96)) * 255).astype(np.uint8)
    f = ahfd.extract(cv2.GaussianBlur(image, (0, 0), 1.5))
    grown, at = appended(f, f, np.array([2, 0]))
    assert len(grown) == len(f) + 2 and at.tolist() == [len(f), len(f) + 1]
    np.testing.assert_array_equal(grown.xy[: len(f)], f.xy)
    np.testing.assert_array_equal(grown.xy[at], f.xy[[2, 0]])
    np.testing.assert_array_equal(grown.descriptors[at], f.descriptors[[2, 0]])
    assert grown.image_size == f.image_size and grown.norm == f.norm


def test_a_slanted_view_left_out_is_recovered_with_the_true_homography(slanted) -> None:
    images, truth = slanted
    features, fits = _plain(images)
    assert fits[0].confidence < PANORAMA.confidence_threshold  # the plain match leaves image 2 out
    settings = (ViewConfig(), stitch.StitchConfig().features)
    grown, refits, retries = retry_left_out(images, [None, None], NAMES, features, fits, PANORAMA, settings)
    (retry,) = retries
    assert retry.verified and retry.images == ("a", "b") and retry.inliers == refits[0].inliers
    fit = refits[0]
    assert fit.confidence >= PANORAMA.confidence_threshold
    # The fit is in centred pixels (as the cameras read it); the truth maps plain pixels.
    c1 = np.array([[1, 0, -images[0].shape[1] / 2], [0, 1, -images[0].shape[0] / 2], [0, 0, 1.0]])
    c2 = np.array([[1, 0, -images[1].shape[1] / 2], [0, 1, -images[1].shape[0] / 2], [0, 0, 1.0]])
    assert fit.hom is not None
    h = np.linalg.inv(c2) @ fit.hom @ c1
    box = np.array([[0, 0], [379, 0], [379, 511], [0, 511]], np.float64)[None]
    error = np.linalg.norm(cv2.perspectiveTransform(box, h) - cv2.perspectiveTransform(box, truth), axis=2)
    assert error.mean() < 3.0
    # A synthetic view's keypoints are appended; an image matched as it is keeps its own (no
    # copies, which would make its later ratio tests ambiguous). The truth maps them onto each other.
    assert retry.views is not None
    for side, index in enumerate((fit.query, fit.train)):
        if retry.views[side] == "as it is":
            assert grown[side] is features[side] and index.max() < len(features[side])
        else:
            assert len(grown[side]) > len(features[side]) and index.min() >= len(features[side])
    moved = cv2.perspectiveTransform(grown[0].xy[fit.query][None].astype(np.float64), truth)[0]
    assert np.median(np.linalg.norm(moved - grown[1].xy[fit.train], axis=1)) < 2.0


def test_a_retry_that_verifies_nothing_changes_nothing(crops) -> None:
    stray = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)[:200, :300]
    images = [crops[0], np.ascontiguousarray(stray)]
    features, fits = _plain(images)
    settings = (ViewConfig(tilts=(2.0,), max_pairs=2), stitch.StitchConfig().features)
    grown, refits, retries = retry_left_out(images, [None, None], NAMES, features, fits, PANORAMA, settings)
    (retry,) = retries
    assert not retry.verified and retry.views is None and retry.inliers == 0 and retry.tried > 0
    assert grown == features and refits == fits


def test_views_the_cameras_cannot_hold_are_left_out_and_the_error_says_so(slanted) -> None:
    images, _ = slanted
    with pytest.raises(stitch.StitchError, match="overlap enough") as plain:
        stitch.stitch(images, stitch.StitchConfig(views=False))
    assert "view synthesis" not in str(plain.value)
    # The retry verifies the slanted pair, but a rotating camera cannot see a plane at a slant
    # (nor can a scan's similarity): planned again without it, nothing is left to stitch.
    with pytest.raises(stitch.StitchError, match=r"view synthesis matched image1 - image2.*cannot hold"):
        stitch.stitch(images)


def test_a_set_keeps_its_images_when_views_the_cameras_cannot_hold_are_left_out(slanted) -> None:
    images, _ = slanted
    img = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
    middle = np.ascontiguousarray(img[:, 60:440])
    _, report = stitch.stitch([images[0], middle, images[1]])
    assert report.status == "partial" and report.images_used == ("image1", "image2")
    assert [d.image for d in report.images_dropped] == ["image3"]
    (retry,) = report.views
    assert retry.verified and "image3" in retry.images
    assert any("view synthesis matched" in w and "left out" in w for w in report.warnings)
    assert report.reprojection_error_px < 3.0
    assert report.to_dict()["views"][0]["verified"] is True


def test_a_set_whose_images_all_join_runs_no_retry(crops) -> None:
    _, report = stitch.stitch(crops[:2])
    assert report.status == "ok" and report.views == ()


def test_plausible_rejects_collapsed_folded_and_behind_the_camera_motions() -> None:
    size = (100, 200)
    assert plausible(np.eye(3), size, centred=True) and plausible(np.eye(3), size, centred=False)
    tilt = np.diag([1.0 / 3.5, 1.0, 1.0])  # a slant of 3.5 keeps 29 % of the area
    assert plausible(tilt, size, centred=True)
    collapsed = np.array([[0.0, 0.0, 230.0], [0.0, 0.0, 20.0], [0.0, 0.0, 1.0]])  # the noise case
    mirrored = np.diag([-1.0, 1.0, 1.0])
    behind = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.02, 0.0, 1.0]])  # w < 0 on the left
    for hom in (collapsed, mirrored, behind, np.diag([5.0, 5.0, 1.0]), None):
        assert not plausible(hom, size, centred=True)


def test_the_cli_retries_unless_told_not_to_and_says_what_it_found(slanted, tmp_path) -> None:
    runner = CliRunner()
    images, _ = slanted
    img = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
    paths = [tmp_path / "front.png", tmp_path / "middle.png", tmp_path / "slanted.png"]
    for path, image in zip(paths, [images[0], img[:, 60:440], images[1]], strict=True):
        cv2.imwrite(str(path), image)
    out, report = tmp_path / "pano.png", tmp_path / "report.json"
    args = ["stitch", *map(str, paths), "-o", str(out), "--report", str(report)]
    result = runner.invoke(cli.app, args)
    assert result.exit_code == 1, result.output  # partial: the slanted image is left out
    assert "view synthesis for front.png - slanted.png" in result.output
    assert "view synthesis matched front.png - slanted.png" in result.output  # the warning
    assert json.loads(report.read_text())["views"][0]["verified"] is True
    result = runner.invoke(cli.app, [*args, "--no-views", "--force"])
    assert result.exit_code == 1 and "view synthesis" not in result.output
    # Quiet, the one line printed says which image was left out, and why.
    quiet = runner.invoke(cli.app, [*args, "--no-views", "--force", "-q"])
    assert quiet.exit_code == 1 and quiet.stdout == "", quiet.output
    assert f"not every image is in the panorama (left out: {paths[2]}: " in quiet.stderr, quiet.stderr
    assert json.loads(report.read_text())["views"] == []


def test_an_image_left_out_is_retried_against_images_that_join_later(monkeypatch) -> None:
    """Images A, C, B: C overlaps only B, and B joins A only through views. C comes first, fails
    against A alone, and is retried against B once B has joined (one retry per pair)."""
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur((rng.random((96, 96)) * 255).astype(np.uint8), (0, 0), 1.5)
    f = ahfd.extract(image)
    empty = np.zeros(0, np.int32)
    plain = [stitch.types.PairFit(i, j, None, empty, empty, 10, 0.1) for i, j in ((0, 1), (0, 2), (1, 2))]
    overlapping = {(0, 2), (1, 2)}  # A-B and C-B
    calls: list[tuple[int, int]] = []

    def fake(pair, inputs, fitting, settings):
        calls.append(pair)
        if pair not in overlapping:
            return ViewSearch(None, 1, (1, 1), ("image1",), 0.0)
        index = np.arange(20, dtype=np.int32)
        fit = stitch.types.PairFit(*pair, np.eye(3), index, index, 20, 2.0)
        found = ViewMatch("image1", (IDENTITY, IDENTITY), (f, f), ahfd.match(f, f), fit)
        return ViewSearch(found, 1, (1, 1), ("image1",), 0.0)

    monkeypatch.setattr(stitch.views, "_retry_pair", fake)
    settings = (ViewConfig(), stitch.StitchConfig().features)
    images = [image] * 3
    _, fits, retries = retry_left_out(images, [None] * 3, ["A", "C", "B"], [f] * 3, plain, PANORAMA, settings)
    assert calls == [(0, 1), (0, 2), (1, 2)]  # C against A, B against A, C against B
    assert [r.verified for r in retries] == [False, True, True]
    assert all(fit.confidence >= PANORAMA.confidence_threshold for fit in fits[1:])
