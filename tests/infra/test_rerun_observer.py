"""The rerun sink: specs, recordings that read back, the logging process, failures that warn."""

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
from ahfd import BLOB, InvalidParameterError
from ahfd.observe import NULL_OBSERVER
from infra import rerun_observer as ro
from infra import rerun_worker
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
from tests.observers import DETECT_ENTITIES, MATCH_ENTITIES, free_port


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


def test_a_saved_recording_holds_what_extract_returned(tmp_path, camera, matched_pair):
    path = tmp_path / "rec" / "run.rrd"
    images, features, matches, h, inliers = matched_pair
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


def test_connect_to_nothing_warns_quickly_and_logs_nothing(monkeypatch):
    port = free_port()
    messages: list[str] = []
    probes: list[tuple[Any, Any]] = []
    connect = socket.create_connection

    def probe(address: Any, timeout: Any = None, *args: Any, **kw: Any) -> Any:
        probes.append((address, timeout))
        return connect(address, timeout, *args, **kw)

    monkeypatch.setattr(socket, "create_connection", probe)
    observer = make_observer(f"connect:127.0.0.1:{port}", warn=messages.append)
    assert probes == [(("127.0.0.1", port), rerun_worker.PROBE_TIMEOUT)]  # one probe, a bounded wait
    assert 0 < rerun_worker.PROBE_TIMEOUT <= 2.0
    monkeypatch.undo()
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
