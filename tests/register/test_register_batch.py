"""register-batch: manifest reading, layout, bad pairs reported, resume."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, make_moving

import ahfd
import register
from infra.output import SCHEMA_VERSION
from register.batch import read_manifest, run_batch, same_options


@pytest.fixture
def manifest(tmp_path, camera):
    cv2.imwrite(str(tmp_path / "f.png"), camera)
    cv2.imwrite(str(tmp_path / "m.png"), make_moving(camera, KNOWN))
    pm = np.array([[100.0, 120.0], [300.0, 200.0], [250.0, 400.0]])
    pf = (KNOWN @ np.c_[pm, np.ones(3)].T).T[:, :2]
    for name, pts in (("pf.csv", pf), ("pm.csv", pm)):
        (tmp_path / name).write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in pts) + "\n")
    entries = [
        {
            "name": "good/1",
            "kind": "synthetic",
            "fixed": "f.png",
            "moving": "m.png",
            "points_fixed": "pf.csv",
            "points_moving": "pm.csv",
        },
        {"name": "missing", "kind": "synthetic", "fixed": "f.png", "moving": "nope.png"},
    ]
    path = tmp_path / "pairs.json"
    path.write_text(json.dumps(entries))
    return path


def test_batch_layout_errors_and_resume(manifest, tmp_path):
    out = tmp_path / "out"
    rows = run_batch(read_manifest(manifest), out, workers=1)
    assert [r["name"] for r in rows] == ["good/1", "missing"]
    good, bad = rows
    assert good["status"] == "ok" and good["median_tre_px"] < 1.0
    assert bad["status"] == "error" and "nope.png" in bad["reasons"][0]
    t = json.loads((out / "good/1/transform.json").read_text())
    assert set(t) >= {"model", "matrix", "fixed_size", "moving_size"} and t["fixed_size"] == [512, 512]
    assert cv2.imread(str(out / "good/1/warped.png"), cv2.IMREAD_UNCHANGED).shape == (512, 512)
    tre = json.loads((out / "good/1/report.json").read_text())["tre"]
    assert len(tre["errors_px"]) == tre["points"] == 3 and max(tre["errors_px"]) == pytest.approx(
        tre["max_px"], abs=1e-3
    )
    assert json.loads((out / "summary.json").read_text())["pairs"][0]["name"] == "good/1"
    for doc in ("good/1/transform.json", "good/1/report.json", "missing/report.json", "summary.json"):
        fields = json.loads((out / doc).read_text())
        assert fields["ahfd_version"] == ahfd.__version__ and fields["schema_version"] == SCHEMA_VERSION, doc
    assert "| synthetic | 2 | 1 | 0 | 0 | 1 | 1/1 |" in (out / "summary.md").read_text()
    again = run_batch(read_manifest(manifest), out, workers=1)
    assert again[0].get("resumed") and not again[1].get("resumed")  # errors are retried


def test_resume_redoes_pairs_done_with_other_options_or_inputs(manifest, tmp_path):
    out = tmp_path / "out"
    specs = read_manifest(manifest)[:1]
    run_batch(specs, out, workers=1)
    other = register.RegisterConfig(ransac_threshold=4.0)
    (row,) = run_batch(specs, out, other, workers=1)
    assert not row.get("resumed")  # other options: redone, and the report now records them
    assert json.loads((out / "good/1/report.json").read_text())["options"]["ransac_threshold"] == 4.0
    (row,) = run_batch(specs, out, other, workers=1)
    assert row.get("resumed")
    moved = [dataclasses.replace(specs[0], points_fixed=None, points_moving=None)]
    (row,) = run_batch(moved, out, other, workers=1)
    assert not row.get("resumed") and "median_tre_px" not in row  # other inputs: redone


def test_csv_manifest(tmp_path, camera):
    cv2.imwrite(str(tmp_path / "f.png"), camera)
    (tmp_path / "pairs.csv").write_text("name,kind,fixed,moving\na,k,f.png,f.png\n")
    (spec,) = read_manifest(tmp_path / "pairs.csv")
    assert spec.name == "a" and spec.fixed == tmp_path / "f.png" and spec.points_fixed is None


@pytest.mark.parametrize(
    ("entries", "message"),
    [
        ([{"name": "a", "fixed": "f"}], "needs the columns"),
        ([{"name": "a", "fixed": "f", "moving": "m"}] * 2, "used twice"),
        ([{"name": "../x", "fixed": "f", "moving": "m"}], "without '..'"),
        ([{"name": "a", "fixed": "f", "moving": "m", "points_fixed": "p"}], "both points_fixed"),
    ],
)
def test_bad_manifests(tmp_path, entries, message):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(entries))
    with pytest.raises(register.RegisterError, match=message):
        read_manifest(path)
    with pytest.raises(register.RegisterError, match="not found"):
        read_manifest(tmp_path / "none.json")


def test_an_unexpected_error_in_one_pair_does_not_stop_the_batch(manifest, tmp_path, monkeypatch):
    import register.batch as batch

    real = batch.register
    calls = []

    def flaky(fixed, moving, config, points=None):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("boom")
        return real(fixed, moving, config, points=points)

    monkeypatch.setattr(batch, "register", flaky)
    specs = read_manifest(manifest)
    specs = [specs[0], batch.PairSpec("good/2", "synthetic", specs[0].fixed, specs[0].moving)]
    rows = run_batch(specs, tmp_path / "out", workers=1)
    assert rows[0]["status"] == "error" and "RuntimeError: boom" in rows[0]["reasons"][0]
    assert rows[1]["status"] == "ok"
    assert (tmp_path / "out/summary.md").is_file()


def test_resume_redoes_odd_reports_and_keeps_outputs(manifest, tmp_path):
    out = tmp_path / "out"
    specs = read_manifest(manifest)[:1]
    run_batch(specs, out, workers=1)
    assert (out / "good/1/warped.png").is_file()  # written before the report that marks the pair done
    for odd in ("[1, 2]", '{"status": "ok", "tre": {"points": 0}, "timings_s": null}', "{"):
        (out / "good/1/report.json").write_text(odd)
        (row,) = run_batch(specs, out, workers=1)
        assert row["status"] in ("ok", "low_confidence")


def test_names_are_normalised_and_reserved_names_refused(tmp_path):
    base = {"fixed": "f", "moving": "m"}
    path = tmp_path / "m.json"
    path.write_text(json.dumps([{"name": "a", **base}, {"name": "./a/", **base}]))
    with pytest.raises(register.RegisterError, match="used twice"):
        read_manifest(path)
    for name in (".", "summary.json"):
        path.write_text(json.dumps([{"name": name, **base}]))
        with pytest.raises(register.RegisterError, match="name"):
            read_manifest(path)
    path.write_text("[]")
    with pytest.raises(register.RegisterError, match="no pairs"):
        read_manifest(path)
    # A pair inside another pair's folder, whichever comes first; folders side by side are fine.
    for names in (["x", "x/warped.png"], ["a/b/c", "a-b", "a/b"]):
        path.write_text(json.dumps([{"name": n, **base} for n in names]))
        with pytest.raises(register.RegisterError, match=r"lies in the folder of the pair '(x|a/b)'"):
            read_manifest(path)
    path.write_text(json.dumps([{"name": n, **base} for n in ("a/b", "a/c", "ab", "a-b")]))
    assert [s.name for s in read_manifest(path)] == ["a/b", "a/c", "ab", "a-b"]


def test_resume_redoes_a_replaced_input_and_a_missing_or_truncated_output(manifest, tmp_path, camera):
    out = tmp_path / "out"
    specs = read_manifest(manifest)[:1]
    run_batch(specs, out, workers=1)
    warped = out / "good/1/warped.png"
    (row,) = run_batch(specs, out, workers=1)
    assert row.get("resumed")
    warped.unlink()
    (row,) = run_batch(specs, out, workers=1)
    assert not row.get("resumed") and warped.is_file()
    warped.write_bytes(warped.read_bytes()[:200])  # truncated
    (row,) = run_batch(specs, out, workers=1)
    assert not row.get("resumed") and cv2.imread(str(warped)) is not None
    (out / "good/1/transform.json").write_text("{")
    (row,) = run_batch(specs, out, workers=1)
    assert not row.get("resumed")
    # the same path, other content: redone
    cv2.imwrite(str(tmp_path / "m.png"), make_moving(camera, KNOWN)[:, ::-1])
    (row,) = run_batch(specs, out, workers=1)
    assert not row.get("resumed")


def test_resume_redoes_a_pair_done_by_another_version(manifest, tmp_path, monkeypatch):
    out = tmp_path / "out"
    specs = read_manifest(manifest)[:1]
    run_batch(specs, out, workers=1)
    monkeypatch.setattr(ahfd, "__version__", "999.0")
    (row,) = run_batch(specs, out, workers=1)
    assert not row.get("resumed")


def test_fingerprint_follows_content_and_time_not_the_path(tmp_path):
    import os
    import shutil

    from register.batch import FINGERPRINT_BLOCK, FINGERPRINT_BLOCKS, fingerprint

    big = np.random.default_rng(1).integers(0, 256, FINGERPRINT_BLOCKS * FINGERPRINT_BLOCK * 3, np.uint8)
    (tmp_path / "a").write_bytes(big.tobytes())
    shutil.copy2(tmp_path / "a", tmp_path / "b")  # a copy that keeps the time, or a move
    assert fingerprint(tmp_path / "a") == fingerprint(tmp_path / "b")
    big[0] ^= 1
    (tmp_path / "b").write_bytes(big.tobytes())
    os.utime(tmp_path / "b", ns=(os.stat(tmp_path / "a").st_atime_ns, os.stat(tmp_path / "a").st_mtime_ns))
    assert fingerprint(tmp_path / "a") != fingerprint(tmp_path / "b")  # the content, at the same time
    # An edit in place between the blocks read, the size kept: the time tells.
    edited = big.copy()
    edited[FINGERPRINT_BLOCK + 7] ^= 1
    (tmp_path / "e").write_bytes(big.tobytes())
    before = fingerprint(tmp_path / "e")
    stamp = os.stat(tmp_path / "e").st_mtime_ns
    (tmp_path / "e").write_bytes(edited.tobytes())
    os.utime(tmp_path / "e", ns=(stamp + 10**9, stamp + 10**9))
    assert fingerprint(tmp_path / "e") != before
    (tmp_path / "c").write_bytes(big.tobytes()[:-1])  # one byte shorter: the size differs
    assert fingerprint(tmp_path / "c") != fingerprint(tmp_path / "b")
    assert fingerprint(tmp_path / "none") is None


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("a\x00b", "control character"),
        ("tab\there", "control character"),
        ("summary.json/x", "reserved"),
        ("x" * 256, "at most 255"),
        ("ok/" + "é" * 128, "at most 255"),  # 256 bytes of UTF-8
    ],
)
def test_names_that_cannot_be_folders_are_refused_before_any_work(tmp_path, name, message):
    path = tmp_path / "m.json"
    path.write_text(json.dumps([{"name": name, "fixed": "f", "moving": "m"}]), encoding="utf-8")
    with pytest.raises(register.RegisterError, match=message) as caught:
        read_manifest(path)
    assert str(path) in str(caught.value)


def test_manifests_in_utf8_with_a_bom_and_others_refused(tmp_path, camera):
    cv2.imwrite(str(tmp_path / "f.png"), camera)
    (tmp_path / "pairs.csv").write_text("name,fixed,moving\nâ,f.png,f.png\n", encoding="utf-8-sig")
    (spec,) = read_manifest(tmp_path / "pairs.csv")  # Excel's "CSV UTF-8"
    assert spec.name == "â"
    (tmp_path / "pairs.json").write_text(
        '[{"name": "a", "fixed": "f.png", "moving": "f.png"}]', encoding="utf-8-sig"
    )
    assert read_manifest(tmp_path / "pairs.json")[0].name == "a"
    (tmp_path / "latin.csv").write_bytes("name,fixed,moving\n\xe9,f.png,f.png\n".encode("latin-1"))
    with pytest.raises(register.RegisterError, match=r"latin.csv, line 2: not UTF-8"):
        read_manifest(tmp_path / "latin.csv")


def test_manifest_errors_name_the_file_as_typed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(register.RegisterError, match=r"^none\.json: manifest not found"):
        read_manifest("none.json")
    Path("bad.json").write_text("[1]")
    with pytest.raises(register.RegisterError, match=r"^bad\.json: entry 1 needs the columns"):
        read_manifest("bad.json")


@pytest.mark.parametrize("value", [3, ["a.png"], {"path": "a.png"}])
def test_a_path_that_is_not_a_string_is_refused_naming_the_entry(tmp_path, value):
    path = tmp_path / "m.json"  # was "unsupported operand type(s) for /: 'PosixPath' and 'int'"
    path.write_text(json.dumps([{"name": "p", "fixed": value, "moving": "b.png"}]))
    with pytest.raises(
        register.RegisterError, match=r"m\.json: entry 1: fixed is .*; give it as a path in a string"
    ):
        read_manifest(path)


def test_a_pair_whose_image_is_unusable_names_its_file(tmp_path, camera):
    cv2.imwrite(str(tmp_path / "a.png"), camera)
    cv2.imwrite(str(tmp_path / "tiny.png"), camera[:8, :8])
    path = tmp_path / "m.json"
    path.write_text(json.dumps([{"name": "p", "fixed": "a.png", "moving": "tiny.png"}]))
    (row,) = run_batch(read_manifest(path), tmp_path / "out", workers=1)
    assert row["status"] == "error" and row["reasons"][0].startswith(f"{tmp_path / 'tiny.png'}: 8x8 px")


def test_an_option_added_later_at_its_default_does_not_redo_a_report(manifest, tmp_path):
    out = tmp_path / "out"
    specs = read_manifest(manifest)[:1]
    run_batch(specs, out, workers=1)
    report = out / "good/1/report.json"
    payload = json.loads(report.read_text())
    del payload["options"]["local_model"]  # a report written before the option existed
    del payload["options"]["local_options"]["folds"]
    report.write_text(json.dumps(payload))
    (row,) = run_batch(specs, out, workers=1)
    assert row.get("resumed")
    other = register.RegisterConfig(local_options=register.config.LocalConfig(folds=4))
    (row,) = run_batch(specs, out, other, workers=1)
    assert not row.get("resumed")  # the missing option is not at its default: redone


@pytest.mark.parametrize(
    ("recorded", "same"),
    [
        ({"a": 1, "n": {"b": 2}}, True),
        ({"a": 1}, True),  # "n" added later, at its default
        ({"n": {"b": 2}}, False),  # "a" added later but not at its default
        ({"a": 1, "n": {"b": 3}}, False),
        ({"a": 1, "n": {"b": 2}, "gone": 0}, False),  # an option that no longer exists
        (None, False),
    ],
)
def test_same_options(recorded, same):
    current, defaults = {"a": 1, "n": {"b": 2}}, {"a": 0, "n": {"b": 2}}
    assert same_options(recorded, current, defaults) is same
