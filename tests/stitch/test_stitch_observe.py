"""Stitch logging: footprints, match graph, pair and stage scalars; nothing at all when disabled."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

import stitch as stitching
from ahfd.observe import NULL_OBSERVER, Observer
from infra.rerun_observer import make_observer, recording_contents, recording_rows
from stitch.observe import BORDER_SAMPLES, stitch_blueprint

PANORAMA = Path(__file__).resolve().parents[2] / "samples" / "panorama"
CROPS = sorted(PANORAMA.glob("panorama_*.png"))


class Recorder(Observer):
    """Keeps the last call per entity path: (verb, payload, options); calls may come from two threads."""

    enabled = True

    def __init__(self) -> None:
        self.logged: dict[str, tuple[str, Any, dict[str, Any]]] = {}
        self.series_calls: list[tuple[str, str, list[int], list[float]]] = []
        self._lock = threading.Lock()

    def _add(self, verb: str, path: str, payload: Any, kw: dict[str, Any]) -> None:
        with self._lock:
            self.logged[path] = (verb, payload, kw)

    def image(self, path: str, image: np.ndarray, **kw: Any) -> None:
        self._add("image", path, image, kw)

    def points(self, path: str, xy: np.ndarray, **kw: Any) -> None:
        self._add("points", path, xy, kw)

    def lines(self, path: str, strips: Any, **kw: Any) -> None:
        self._add("lines", path, strips, kw)

    def boxes(self, path: str, mins: np.ndarray, sizes: np.ndarray, **kw: Any) -> None:
        self._add("boxes", path, (mins, sizes), kw)

    def scalar(self, path: str, value: float) -> None:
        self._add("scalar", path, value, {})

    def series(self, path: str, timeline: str, steps: Any, values: Any) -> None:
        with self._lock:
            self.series_calls.append((path, timeline, list(steps), list(values)))
        self._add("series", path, (timeline, list(steps), list(values)), {})

    def bars(self, path: str, values: Any) -> None:
        self._add("bars", path, list(values), {})

    def text(self, path: str, text: str, **kw: Any) -> None:
        self._add("text", path, text, kw)


class Exploding(Observer):
    """A disabled observer whose verbs must never be reached."""

    def _boom(self, *args: Any, **kw: Any) -> None:
        raise AssertionError("stitch logged through a disabled observer")

    image = points = lines = boxes = scalar = series = bars = text = step = _boom


@pytest.fixture(scope="module")
def images() -> list[np.ndarray]:
    return [cv2.imread(str(p)) for p in CROPS]


@pytest.fixture(scope="module")
def recorded(images: list[np.ndarray]) -> tuple[np.ndarray, stitching.StitchReport, Recorder]:
    observer = Recorder()
    panorama, report = stitching.Stitcher().stitch(images, names=[p.name for p in CROPS], observer=observer)
    return panorama, report, observer


def test_a_disabled_observer_is_never_called_and_changes_nothing(images, recorded):
    panorama, report, _ = recorded
    for observer in (NULL_OBSERVER, Exploding()):
        again, other = stitching.Stitcher().stitch(images, names=[p.name for p in CROPS], observer=observer)
        np.testing.assert_array_equal(again, panorama)
        assert other.pairs == report.pairs and other.images_used == report.images_used


def test_footprints_outline_each_used_image_on_the_panorama(recorded):
    panorama, report, observer = recorded
    verb, outlines, kw = observer.logged["stitch/panorama/footprints"]
    assert verb == "lines" and len(outlines) == len(report.images_used) == 3
    assert kw["labels"] == list(report.images_used)
    h, w = panorama.shape[:2]
    for outline in outlines:
        assert outline.shape == (4 * BORDER_SAMPLES + 1, 2)
        np.testing.assert_allclose(outline[0], outline[-1])  # closed
    every = np.concatenate(outlines)
    # The outlines together span the uncropped panorama, to within a pixel.
    np.testing.assert_allclose(every.min(axis=0), [-0.5, -0.5], atol=1.5)
    np.testing.assert_allclose(every.max(axis=0), [w - 0.5, h - 0.5], atol=1.5)
    mask = np.zeros((h, w), np.uint8)  # pixels outside every footprint are black
    for outline in outlines:
        cv2.fillPoly(mask, [np.round(outline).astype(np.int32)], 255)
    outside = cv2.erode(255 - mask, np.ones((5, 5), np.uint8)) > 0
    assert outside.any() and panorama[outside].max() == 0
    _, image, _ = observer.logged["stitch/panorama/image"]
    assert image is panorama or np.array_equal(image, panorama)


def test_the_match_graph_joins_image_centres(recorded):
    panorama, report, observer = recorded
    _, centres, kw = observer.logged["stitch/panorama/graph/nodes"]
    assert centres.shape == (3, 2) and kw["labels"] == list(report.images_used)
    h, w = panorama.shape[:2]
    assert np.all((centres >= 0) & (centres < [w, h]))
    _, edges, kw = observer.logged["stitch/panorama/graph/edges"]
    used = [p for p in report.pairs if p.inliers > 0]
    assert edges.shape == (len(used), 2, 2) and len(kw["labels"]) == len(used)
    where = {n: k for k, n in enumerate(report.images_used)}
    for segment, pair, label in zip(edges, used, kw["labels"], strict=True):
        np.testing.assert_array_equal(segment, centres[[where[pair.images[0]], where[pair.images[1]]]])
        assert label.startswith(f"{pair.confidence:.2f} ({pair.inliers}/{pair.matches})")


def test_pairs_and_stages_are_scalars_over_their_timelines(recorded):
    _, report, observer = recorded
    n = len(report.pairs)
    for name, field in (("matches", "matches"), ("inliers", "inliers"), ("confidence", "confidence")):
        _, (timeline, steps, values), _ = observer.logged[f"stitch/pairs/{name}"]
        assert timeline == "pair" and steps == list(range(n))
        np.testing.assert_allclose(values, [getattr(p, field) for p in report.pairs], atol=1e-4)
    stages = [k for k in report.timings_s if k != "total"]
    assert observer.logged["stitch/timings"][1] == [report.timings_s[k] for k in stages]
    for k, stage in enumerate(stages):
        assert observer.logged[f"stitch/timings/{stage}"][1] == ("stage", [k], [report.timings_s[stage]])
    assert "| status | ok |" in observer.logged["stitch/summary"][1]
    assert observer.logged["stitch/pairs"][1].count("\n| ") == n + 2  # header, rule, a row per pair
    for name in report.images_used:  # each image's detection, at the work resolution
        assert {f"detect/{name}/keypoints/corner", f"detect/{name}/preprocessed"} <= observer.logged.keys()


def test_a_large_panorama_is_logged_downscaled_as_jpeg(monkeypatch, images):
    import stitch.observe as so

    monkeypatch.setattr(so, "PANORAMA_RAW_PIXELS", 10_000)
    monkeypatch.setattr(so, "PANORAMA_SIDE", 200)
    observer = Recorder()
    panorama, _ = stitching.Stitcher().stitch(images, observer=observer)
    _, small, kw = observer.logged["stitch/panorama/image"]
    assert max(small.shape[:2]) == 200 and kw["jpeg_quality"] == so.PANORAMA_JPEG
    assert kw["pixel_size"] == pytest.approx(panorama.shape[1] / small.shape[1])


def test_a_recorded_stitch_reads_back_with_its_counts(tmp_path, images):
    path = tmp_path / "stitch.rrd"
    names = [p.name for p in CROPS]
    with make_observer(f"save:{path}", blueprint=lambda: stitch_blueprint(names)) as observer:
        _, report = stitching.Stitcher().stitch(images, names=names, observer=observer)
    contents, rows = recording_contents(path), recording_rows(path, timeline="pair")
    assert contents["stitch/panorama/footprints"]["LineStrips2D"] == len(report.images_used)
    assert contents["stitch/panorama/graph/nodes"]["Points2D"] == len(report.images_used)
    assert contents["stitch/panorama/image"] == {"Image": 1}
    for name in ("matches", "inliers", "confidence"):
        assert rows[f"stitch/pairs/{name}"] == {"Scalars": len(report.pairs)}
    stages = recording_rows(path, timeline="stage")
    assert {e for e in stages if e.startswith("stitch/timings/")} == {
        f"stitch/timings/{k}" for k in report.timings_s if k != "total"
    }
    assert contents["stitch/timings"] == {"BarChart": 1}
