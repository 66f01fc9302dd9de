"""Planning: every bad input becomes a Skipped with its reason; the rest of the plan goes on."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.config import DEFAULT_MANIFEST, BenchConfig
from bench.plan import manifest_entries, plan


def test_plan_names_every_bad_entry(manifest: Path) -> None:
    tasks, skipped = plan(BenchConfig(protocols=("real",), manifest=manifest))
    assert [t.name for t in tasks] == ["good", "truncated"]  # truncated passes the header check
    messages = "\n".join(s.message() for s in skipped)
    for name, why in (
        ("missing-file", "not found"),
        ("singular", "singular"),
        ("not-an-image", "not an image"),
        ("no-homography", "missing key"),
        ("good", "duplicate"),
    ):
        assert any(name in s.item and why in s.reason for s in skipped), (name, messages)


def test_manifest_entries_are_typed_and_normalised(manifest: Path) -> None:
    entries, _ = manifest_entries(BenchConfig(protocols=("real",), manifest=manifest, pairs=("good", "x")))
    assert [e.name for e in entries] == ["good"]
    entry = entries[0]
    assert entry.kind == "test" and entry.image1 == manifest.parent / "a.png"
    assert entry.homography[2][2] == pytest.approx(1.0) and entry.homography[0][2] == pytest.approx(8.0)


def test_missing_inputs_are_skipped_not_fatal(tmp_path: Path) -> None:
    tasks, skipped = plan(BenchConfig(manifest=tmp_path / "none.json", images=tmp_path / "no-dir"))
    assert tasks == () and len(skipped) == 2
    assert all("not run" in s.reason for s in skipped)
    tasks, skipped = plan(BenchConfig(protocols=("synthetic",), sources=("camera", "no_such_image")))
    assert len(tasks) == 7 and any("no_such_image" in s.item for s in skipped)
    assert [t.index for t in tasks] == list(range(7))


def test_manifest_that_is_not_a_list_is_skipped(tmp_path: Path) -> None:
    bad = tmp_path / "pairs.json"
    bad.write_text('{"name": "x"}')
    tasks, skipped = plan(BenchConfig(protocols=("real",), manifest=bad))
    assert tasks == () and len(skipped) == 1 and "JSON list" in skipped[0].reason


def test_quick_plan_takes_first_pair_of_each_kind_and_two_sources() -> None:
    if not DEFAULT_MANIFEST.is_file():
        pytest.skip("shared evaluation data is absent")
    tasks, skipped = plan(BenchConfig(quick=True))
    synthetic = [t for t in tasks if t.protocol == "synthetic"]
    real = [t for t in tasks if t.protocol == "real"]
    assert len(synthetic) == 14 and len({t.group for t in real}) == len(real) == 5
    assert not skipped
