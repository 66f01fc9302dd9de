"""Observers: the null observer costs nothing, hooks log every stage, rerun recordings read back."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

import ahfd
from ahfd import BLOB, CORNER, InvalidParameterError
from ahfd.observe import NULL_OBSERVER, Observer
from infra import rerun_observer as ro
from infra.rerun_observer import (
    ProcessObserver,
    RerunObserver,
    RerunSink,
    RerunUnavailableWarning,
    make_observer,
    parse_rerun_spec,
    recording_contents,
    recording_rows,
)
from pair.observe import log_match
from register.io import checkerboard
from register.observe import _log_images as log_registration

FIELDS = ("xy", "scale", "angle", "response", "branch", "descriptors")
DETECT_ENTITIES = {
    "input": "Image",
    "preprocessed": "Image",
    "entropy/heat": "Image",
    "entropy/selected": "Boxes2D",
    "keypoints/corner": "Points2D",
    "keypoints/blob": "Points2D",
    "adaptive": "TextDocument",
    "adaptive/noise_sigma": "Scalars",
    "adaptive/smoothing_sigma": "Scalars",
    "adaptive/entropy_threshold": "Scalars",
    "adaptive/blocks_selected_share": "Scalars",
}
MATCH_ENTITIES = {
    "images": "Image",
    "inliers": "LineStrips2D",
    "outliers": "LineStrips2D",
    "outline": "LineStrips2D",
    "summary": "TextDocument",
    "summary/tau": "Scalars",
    "summary/inlier_share": "Scalars",
}


class ListObserver(Observer):
    """Records every verb call as (verb, path, payload, options)."""

    enabled = True

    def __init__(self) -> None:
        self.calls: list[tuple[str, str, Any, dict[str, Any]]] = []

    def _add(self, verb: str, path: str, payload: Any, **kw: Any) -> None:
        self.calls.append((verb, path, payload, kw))

    def image(self, path: str, image: np.ndarray, **kw: Any) -> None:
        self._add("image", path, image, **kw)

    def points(self, path: str, xy: np.ndarray, **kw: Any) -> None:
        self._add("points", path, xy, **kw)

    def lines(self, path: str, strips: Any, **kw: Any) -> None:
        self._add("lines", path, strips, **kw)

    def boxes(self, path: str, mins: np.ndarray, sizes: np.ndarray, **kw: Any) -> None:
        self._add("boxes", path, (mins, sizes), **kw)

    def scalar(self, path: str, value: float) -> None:
        self._add("scalar", path, value)

    def text(self, path: str, text: str, **kw: Any) -> None:
        self._add("text", path, text, **kw)

    def by_path(self) -> dict[str, tuple[str, Any, dict[str, Any]]]:
        return {path: (verb, payload, kw) for verb, path, payload, kw in self.calls}


class Exploding(Observer):
    """A disabled observer whose verbs must never be reached."""

    def _boom(self, *args: Any, **kw: Any) -> None:
        raise AssertionError("a hook logged through a disabled observer")

    image = points = lines = boxes = scalar = series = bars = text = step = flush = _boom


def free_port() -> int:
    """A local TCP port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def pair(astronaut_gray_384, similarity_homography):
    """Astronaut and a rotated, scaled copy, their features, matches and a fitted homography."""
    image1 = astronaut_gray_384
    h_true = similarity_homography(384, 384, 15.0, 0.9)
    image2 = cv2.warpPerspective(image1, h_true, (384, 384))
    f1, f2 = ahfd.extract(image1), ahfd.extract(image2)
    matches = ahfd.match(f1, f2)
    p1, p2 = matches.points(f1, f2)
    h, mask = cv2.findHomography(p1, p2, cv2.RANSAC, 3.0)
    return (image1, image2), (f1, f2), matches, h, mask.ravel().astype(bool)


# ------------------------------------------------------------------ the null observer


def test_null_observer_leaves_extract_unchanged(camera):
    plain = ahfd.extract(camera)
    for observer in (NULL_OBSERVER, NULL_OBSERVER.scoped("detect/x"), ListObserver(), Exploding()):
        f = ahfd.extract(camera, observer=observer)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(f, name), getattr(plain, name), err_msg=name)
        assert f.adaptive == plain.adaptive


def test_disabled_observers_are_never_called(camera, pair):
    images, features, matches, h, inliers = pair
    observer = Exploding()
    assert not observer.enabled and observer.scoped("a/b") is observer
    ahfd.extract(camera, observer=observer)
    log_match(observer, images, features, matches, h, inliers)
    log_registration(observer, camera, camera, camera, (np.zeros((3, 2)), np.zeros((3, 2))), {"ncc": (0, 1)})
    with NULL_OBSERVER as null:
        assert null is NULL_OBSERVER and not null.enabled


def test_importing_the_observers_and_the_cli_does_not_import_rerun():
    code = (
        "import sys, numpy as np, ahfd, ahfd.observe, infra.rerun_observer, cli\n"
        "ahfd.extract(np.zeros((64, 64), np.uint8))\n"
        "assert not [m for m in sys.modules if m.split('.')[0] == 'rerun'], 'rerun imported'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=Path(cli_root()))
    assert done.returncode == 0, done.stderr


def cli_root() -> Path:
    return Path(__file__).resolve().parents[2]


# ------------------------------------------------------------------ the hooks


def test_hooks_log_every_stage_with_the_documented_paths(camera):
    observer = ListObserver()
    f = ahfd.extract(camera, observer=observer.scoped("detect/cam"))
    logged = observer.by_path()
    assert set(logged) == {f"detect/cam/{p}" for p in DETECT_ENTITIES}
    verbs = {"Image": "image", "Boxes2D": "boxes", "Points2D": "points", "TextDocument": "text"}
    for path, archetype in DETECT_ENTITIES.items():
        assert logged[f"detect/cam/{path}"][0] == verbs.get(archetype, "scalar"), path
    for key in ("input", "preprocessed", "entropy/heat"):
        _, image, kw = logged[f"detect/cam/{key}"]
        size = kw.get("pixel_size", 1)
        assert tuple(size * np.array(image.shape[:2])) == camera.shape and image.dtype == np.uint8
    for branch, name in ((CORNER, "corner"), (BLOB, "blob")):
        _, xy, kw = logged[f"detect/cam/keypoints/{name}"]
        mine = f.branch == branch
        np.testing.assert_array_equal(xy, f.xy[mine])  # OpenCV (x, y): the observer shifts
        np.testing.assert_array_equal(kw["radii"], f.scale[mine])
        assert xy.dtype == np.float32 and len(xy) == f.counts()[name]
    mins, sizes = logged["detect/cam/entropy/selected"][1]
    assert len(mins) == len(sizes) == f.adaptive.blocks_selected
    assert logged["detect/cam/adaptive/entropy_threshold"][1] == f.adaptive.entropy_threshold
    assert "T_H" in logged["detect/cam/adaptive"][1]


@pytest.mark.parametrize(("shape", "pixel"), [((256, 256), 32), ((272, 328), 8), ((250, 333), 1)])
def test_the_heat_image_tiles_blocks_and_image_exactly(camera, shape, pixel):
    image = cv2.resize(camera, shape[::-1])
    observer = ListObserver()
    ahfd.extract(image, observer=observer)
    _, heat, kw = observer.by_path()["entropy/heat"]
    assert kw["pixel_size"] == pixel and heat.shape == (shape[0] // pixel, shape[1] // pixel, 3)
    full = np.repeat(np.repeat(heat, pixel, axis=0), pixel, axis=1)
    blocks = full[::32, ::32]  # the colour of each 32 px block: constant inside the block
    np.testing.assert_array_equal(np.repeat(np.repeat(blocks, 32, 0), 32, 1)[: shape[0], : shape[1]], full)


def test_selected_blocks_cover_their_pixels(camera):
    observer = ListObserver()
    ahfd.extract(camera, ahfd.AHFDConfig.from_options(block_size=48), observer=observer)
    mins, sizes = observer.by_path()["entropy/selected"][1]
    assert np.all((mins + 0.5) % 48 == 0)  # pixel edges: block k starts at x = 48 k - 0.5
    right = mins + 0.5 + sizes
    assert right[:, 0].max() <= camera.shape[1] and right[:, 1].max() <= camera.shape[0]
    assert np.all((sizes == 48) | (right == camera.shape[1]) | (right == camera.shape[0]))


def test_log_match_splits_inliers_and_outliers(pair):
    images, features, matches, h, inliers = pair
    observer = ListObserver()
    log_match(observer, images, features, matches, h, inliers)
    logged = observer.by_path()
    assert set(logged) == set(MATCH_ENTITIES)
    assert logged["images"][1].shape == (384, 768)
    good, bad = logged["inliers"][1], logged["outliers"][1]
    assert len(good) == inliers.sum() and len(good) + len(bad) == len(matches)
    xy1, xy2 = matches.points(*features)
    np.testing.assert_allclose(good[:, 0], xy1[inliers])
    np.testing.assert_allclose(good[:, 1], xy2[inliers] + [384, 0])  # image 2 to the right
    outline = logged["outline"][1][0]
    np.testing.assert_allclose(outline[0], outline[-1])  # closed
    assert outline.shape == (5, 2)


def test_log_match_without_a_homography_has_no_outline(pair):
    images, features, matches, _, _ = pair
    observer = ListObserver()
    log_match(observer, images, features, matches)
    logged = observer.by_path()
    assert "outline" not in logged and len(logged["inliers"][1]) == 0
    assert len(logged["outliers"][1]) == len(matches)


def test_log_registration_logs_images_checkerboard_inliers_and_metrics(camera):
    warped = np.roll(camera, 3, axis=1)
    observer = ListObserver()
    fixed_xy, moving_xy = np.float32([[10, 20], [30, 40]]), np.float32([[11, 21], [31, 41]])
    log_registration(observer, camera, warped, warped, (fixed_xy, moving_xy), {"ncc": (0.4, 0.9)})
    logged = observer.by_path()
    assert set(logged) == {
        "fixed",
        "moving",
        "warped",
        "checkerboard",
        "fixed/inliers",
        "moving/inliers",
        "metrics",
        "metrics/ncc/before",
        "metrics/ncc/after",
    }
    np.testing.assert_array_equal(logged["moving/inliers"][1], moving_xy)
    assert logged["metrics/ncc/after"][1] == 0.9 and "0.4 -> 0.9" in logged["metrics"][1]
    board = logged["checkerboard"][1]
    np.testing.assert_array_equal(board[:32, :32], camera[:32, :32])  # 8 tiles of 32 px a side
    np.testing.assert_array_equal(board[:32, 32:64], warped[:32, 32:64])
    with pytest.raises(ValueError, match="one size"):
        checkerboard(camera, camera[:100])


# ------------------------------------------------------------------ specs


@pytest.mark.parametrize(
    ("spec", "sink"),
    [
        (None, None),
        ("", None),
        ("off", None),
        ("spawn", RerunSink("spawn")),
        ("save:out/run.rrd", RerunSink("save", "out/run.rrd")),
        ("connect", RerunSink("connect", ro.DEFAULT_URL)),
        ("connect:", RerunSink("connect", ro.DEFAULT_URL)),
        ("connect:10.0.0.2:9000", RerunSink("connect", "rerun+http://10.0.0.2:9000/proxy")),
        ("connect:viewer.lan", RerunSink("connect", "rerun+http://viewer.lan:9876/proxy")),
        ("connect:rerun+http://h:1/proxy", RerunSink("connect", "rerun+http://h:1/proxy")),
        (
            "connect:rerun+https://viewer.example/proxy",
            RerunSink("connect", "rerun+https://viewer.example/proxy"),
        ),
    ],
)
def test_valid_specs(spec, sink):
    assert parse_rerun_spec(spec) == sink


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("bogus", "spawn, save:PATH.rrd or connect:URL"),
        ("save", ".rrd"),
        ("save:", ".rrd"),
        ("save:run.txt", ".rrd"),
        ("spawn:9000", "spawn, save:PATH.rrd or connect:URL"),
        ("connect:http://127.0.0.1:9876/proxy", "rerun+http://HOST:PORT/proxy"),
        ("connect:rerun+http://host:port/proxy", "rerun+http://HOST:PORT/proxy"),
        ("connect:rerun+http://host:9876/other", "rerun+http://HOST:PORT/proxy"),
    ],
)
def test_invalid_specs_name_the_accepted_forms(spec, says):
    with pytest.raises(InvalidParameterError, match="rerun=") as info:
        parse_rerun_spec(spec)
    assert says in str(info.value) and repr(spec) in str(info.value)


# ------------------------------------------------------------------ rerun recordings


def test_a_saved_recording_holds_what_extract_returned(tmp_path, camera, pair):
    path = tmp_path / "rec" / "run.rrd"
    images, features, matches, h, inliers = pair
    with make_observer(f"save:{path}", images=("cam",), pairs=("pair",)) as observer:
        assert observer.enabled
        f = ahfd.extract(camera, observer=observer.scoped("detect/cam"))
        log_match(observer.scoped("match/pair"), images, features, matches, h, inliers)
        assert not path.exists()  # streamed to a temporary file until closed
    assert [p.name for p in path.parent.iterdir()] == ["run.rrd"]
    contents = recording_contents(path)
    expected = {f"detect/cam/{p}": a for p, a in DETECT_ENTITIES.items()}
    expected |= {f"match/pair/{p}": a for p, a in MATCH_ENTITIES.items()}
    assert set(contents) == set(expected)
    assert all(expected[e] in contents[e] for e in expected)
    assert contents["detect/cam/entropy/heat"] == {"Transform3D": 1, "Image": 1}  # one pixel per block
    counts = f.counts()
    assert contents["detect/cam/keypoints/corner"]["Points2D"] == counts["corner"]
    assert contents["detect/cam/keypoints/blob"]["Points2D"] == counts["blob"]
    assert contents["detect/cam/entropy/selected"]["Boxes2D"] == f.adaptive.blocks_selected
    assert contents["match/pair/inliers"]["LineStrips2D"] == inliers.sum()
    assert contents["match/pair/outliers"]["LineStrips2D"] == len(matches) - inliers.sum()
    assert contents["match/pair/outline"]["LineStrips2D"] == 1
    from rerun.chunk import RrdReader

    assert RrdReader(str(path)).blueprints(), "the default blueprint is in the recording"


def test_series_bars_labels_and_jpeg_read_back(tmp_path):
    path = tmp_path / "verbs.rrd"
    photo = np.random.default_rng(0).integers(0, 255, (40, 60, 3), np.uint8)
    with make_observer(f"save:{path}") as observer:
        assert isinstance(observer, ProcessObserver)
        observer.step("frame", 5)
        observer.series("short", "pair", [0, 1, 2], [3.0, 4.0, 5.0])
        observer.series("long", "pair", list(range(20)), list(range(20)))
        observer.scalar("after", 1.0)  # still at frame 5, and on no pair
        observer.bars("bars", [0.1, 0.2, 0.3])
        observer.lines("labelled", [np.zeros((2, 2)), np.ones((3, 2))], labels=["a", "b"])
        observer.image("jpeg", photo, jpeg_quality=80, pixel_size=2.5)
        photo[:] = 0  # the observer copied it
        observer.flush()
    rows = recording_rows(path, timeline="pair")
    assert rows["short"] == {"Scalars": 3} and rows["long"] == {"Scalars": 20} and "after" not in rows
    assert recording_rows(path, timeline="frame")["after"] == {"Scalars": 1}
    contents = recording_contents(path)
    assert contents["labelled"] == {"LineStrips2D": 2} and contents["bars"] == {"BarChart": 1}
    assert contents["jpeg"] == {"Transform3D": 1, "EncodedImage": 1}
    from rerun.chunk import RrdReader

    for chunk in RrdReader(str(path)).stream().to_chunks():
        if (
            chunk.entity_path.strip("/") == "jpeg"
            and "EncodedImage:blob" in chunk.to_record_batch().schema.names
        ):
            blob = bytes(chunk.to_record_batch().column("EncodedImage:blob")[0].as_py()[0])
            decoded = cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_COLOR)
            assert decoded.shape == photo.shape and decoded.mean() > 50  # the photo, not the zeros


def test_the_recording_is_made_by_a_process_or_in_the_caller(tmp_path):
    for background, kind in ((True, ProcessObserver), (False, RerunObserver)):
        path = tmp_path / f"{kind.__name__}.rrd"
        with make_observer(f"save:{path}", background=background) as observer:
            assert type(observer) is kind
            observer.text("note", "hello")
        assert recording_contents(path) == {"note": {"TextDocument": 1}}
    with make_observer(f"save:{tmp_path / 'own.rrd'}", background=False) as observer:
        assert observer.recording is not None  # the caller's own rerun.RecordingStream


def test_the_logging_process_imports_neither_ahfd_nor_opencv(tmp_path):
    with make_observer(f"save:{tmp_path / 'a.rrd'}") as observer:
        observer.text("note", "hello")
    worker = ro._Worker.get()
    pid = worker._process.pid
    maps = Path(f"/proc/{pid}/maps")
    if not maps.exists():
        pytest.skip("needs /proc")
    loaded = maps.read_text()
    assert "rerun_bindings" in loaded and "/cv2/" not in loaded and "/scipy/" not in loaded


def test_a_recording_that_cannot_open_warns_and_the_work_goes_on(tmp_path):
    messages: list[str] = []
    path = tmp_path / "bad.rrd"
    layout = ro.rrb.NoSuchView(name="x")  # fails only where the layout is built: in the process
    with make_observer(f"save:{path}", blueprint=layout, warn=messages.append) as observer:
        observer.image("x", np.zeros((4, 4), np.uint8))
        observer.flush()
    assert len(messages) == 1 and "NoSuchView" in messages[0] and "continuing" in messages[0]
    assert list(tmp_path.iterdir()) == [], "no recording, and no temporary file left"


def test_a_failing_call_is_reported_once_and_the_rest_dropped(tmp_path):
    messages: list[str] = []
    path = tmp_path / "calls.rrd"
    with make_observer(f"save:{path}", warn=messages.append) as observer:
        observer.text("before", "kept")
        observer.image("bad", np.zeros((4, 4, 2), np.uint8))  # two channels: no colour model
        observer.text("after", "dropped")
    assert len(messages) == 1 and "logging failed" in messages[0]
    assert "before" in recording_contents(path) and "after" not in recording_contents(path)


def test_a_layout_that_cannot_reach_the_process_is_a_clear_error(tmp_path):
    with pytest.raises(InvalidParameterError, match="rrb"):
        make_observer(f"save:{tmp_path / 'x.rrd'}", blueprint=lambda: threading_lock())
    assert list(tmp_path.iterdir()) == []


def threading_lock() -> Any:
    import threading

    return threading.Lock()


def test_empty_results_are_recorded_as_empty(tmp_path):
    path, flat = tmp_path / "flat.rrd", np.full((64, 64), 128, np.uint8)
    with make_observer(f"save:{path}") as observer:
        f = ahfd.extract(flat, observer=observer.scoped("detect/flat"))
        log_match(observer.scoped("match/pair"), (flat, flat), (f, f), ahfd.match(f, f))
    contents = recording_contents(path)
    assert len(f) == 0 and f.adaptive.blocks_selected == 0
    for entity, archetype in (
        ("detect/flat/keypoints/corner", "Points2D"),
        ("detect/flat/keypoints/blob", "Points2D"),
        ("detect/flat/entropy/selected", "Boxes2D"),
        ("match/pair/inliers", "LineStrips2D"),
        ("match/pair/outliers", "LineStrips2D"),
    ):
        assert contents[entity] == {archetype: 0}, entity
    assert "match/pair/outline" not in contents


def test_recorded_positions_are_shifted_to_rerun_pixel_centres(tmp_path, camera):
    path = tmp_path / "run.rrd"
    with make_observer(f"save:{path}") as observer:
        f = ahfd.extract(camera, observer=observer)
    from rerun.chunk import RrdReader

    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path.strip("/") == "keypoints/blob":
            batch = chunk.to_record_batch()
            xy = np.array(batch.column("Points2D:positions")[0].as_py(), np.float32)
            np.testing.assert_array_equal(xy, f.xy[f.branch == BLOB] + np.float32(0.5))
            break
    else:
        pytest.fail("no keypoints/blob in the recording")


def test_a_failed_run_leaves_no_recording(tmp_path):
    path = tmp_path / "run.rrd"
    with pytest.raises(RuntimeError, match="work failed"), make_observer(f"save:{path}") as observer:
        observer.text("note", "started")
        raise RuntimeError("work failed")
    assert list(tmp_path.iterdir()) == []


def test_connect_to_nothing_warns_quickly_and_logs_nothing():
    port = free_port()
    messages: list[str] = []
    start = time.perf_counter()
    observer = make_observer(f"connect:127.0.0.1:{port}", warn=messages.append)
    assert time.perf_counter() - start < 2.0
    assert observer is NULL_OBSERVER
    assert len(messages) == 1 and f"127.0.0.1:{port}" in messages[0] and "continuing" in messages[0]
    with pytest.warns(RerunUnavailableWarning, match="no viewer"):
        assert make_observer(f"connect:rerun+http://127.0.0.1:{port}/proxy") is NULL_OBSERVER


@pytest.mark.parametrize(
    ("executable", "display", "says"),
    [(None, True, "no `rerun` executable"), ("/usr/bin/true", False, "no display")],
)
def test_spawn_without_a_viewer_or_a_display_warns(monkeypatch, executable, display, says):
    monkeypatch.setattr(ro, "reachable", lambda *a, **k: "Connection refused")  # no viewer on 9876
    monkeypatch.setattr(ro, "viewer_executable", lambda: executable)
    monkeypatch.setattr(ro, "has_display", lambda: display)
    messages: list[str] = []
    assert make_observer("spawn", warn=messages.append) is NULL_OBSERVER
    assert len(messages) == 1 and says in messages[0]


def test_default_blueprint_lays_out_detect_and_match():
    import rerun.blueprint as rrb

    for images, pairs in ((("image",), ()), (("image1", "image2"), ("pair",)), ((), ("pair",))):
        layout = ro.default_blueprint(images, pairs)
        assert isinstance(ro.build_layout(layout), rrb.Blueprint)
        views = str(layout)
        assert all(f"detect/{n}" in views for n in images) and all(f"match/{p}" in views for p in pairs)


def test_a_recording_that_cannot_be_moved_into_place_warns_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "taken.rrd"
    messages: list[str] = []
    with make_observer(f"save:{target}", warn=messages.append) as observer:
        observer.text("note", "hello")
        target.mkdir()  # something else took the name meanwhile
    assert len(messages) == 1 and "could not move the recording into place" in messages[0]
    assert [p.name for p in tmp_path.iterdir()] == ["taken.rrd"] and target.is_dir()


def test_a_killed_parent_leaves_no_temporary_recording(tmp_path):
    script = (
        "import os, signal, numpy as np\n"
        "from infra.rerun_observer import make_observer\n"
        f"o = make_observer('save:{tmp_path / 'run.rrd'}')\n"
        "for i in range(30):\n"
        "    o.image(f'i{i}', np.zeros((400, 400, 3), np.uint8))\n"
        "o.flush()\n"
        "o.image('last', np.zeros((400, 400, 3), np.uint8))\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert done.returncode == -9
    deadline = time.monotonic() + 30
    while list(tmp_path.iterdir()) and time.monotonic() < deadline:  # the logging process cleans up
        time.sleep(0.1)
    assert list(tmp_path.iterdir()) == []
