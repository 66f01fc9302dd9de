"""Benchmark logging: every metric of every method per pair, logged on the client as results arrive."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from ahfd.observe import Observer
from bench.config import BenchConfig
from bench.observe import METRICS, bench_blueprint, metric_values
from bench.run import run_bench
from bench.transforms import TRANSFORMS
from infra.rerun_observer import make_observer, recording_contents, recording_rows

METHODS = ("orb", "sift")


def small_config(**kw: Any) -> BenchConfig:
    """Three synthetic pairs of one source, two fast methods, in-process."""
    options: dict[str, Any] = {
        "methods": METHODS,
        "workers": 1,
        "sources": ("camera",),
        "transforms": tuple(TRANSFORMS)[:3],
        "manifest": None,
    }
    return BenchConfig(**(options | kw))


class Recorder(Observer):
    enabled = True

    def __init__(self) -> None:
        self.series_calls: list[tuple[str, str, list[int], list[float]]] = []
        self.texts: dict[str, str] = {}

    def series(self, path: str, timeline: str, steps: Any, values: Any) -> None:
        self.series_calls.append((path, timeline, list(steps), list(values)))

    def text(self, path: str, text: str, **kw: Any) -> None:
        self.texts[path] = text


def test_every_metric_of_every_method_is_a_scalar_per_pair() -> None:
    observer = Recorder()
    report = run_bench(small_config(), observer=observer)
    assert len(report.rows) == 3 * len(METHODS)
    logged: dict[str, dict[int, float]] = {}
    for path, timeline, steps, values in observer.series_calls:
        assert timeline == "pair" and len(steps) == len(values) == 1
        logged.setdefault(path, {})[steps[0]] = values[0]
    index = {name: k for k, name in enumerate(f"camera/{t}" for t in tuple(TRANSFORMS)[:3])}
    for row in report.rows:
        for metric in METRICS:
            value = metric_values(row).get(metric)
            if value is None:  # non-finite: left out
                assert index[row.pair] not in logged.get(f"bench/{metric}/{row.method}", {})
            else:
                assert logged[f"bench/{metric}/{row.method}"][index[row.pair]] == value
    assert {p.split("/")[2] for p in logged} == set(METHODS)
    assert "| 2 | synthetic | camera/" in observer.texts["bench/pairs"]
    assert "bench/skipped" not in observer.texts


def test_metric_values_leave_out_non_finite_values() -> None:
    report = run_bench(small_config(transforms=tuple(TRANSFORMS)[:1]))
    row = report.rows[0]
    values = metric_values(row)
    assert list(values) == [m for m in METRICS if m in values]
    assert all(math.isfinite(v) for v in values.values())
    assert values["inliers"] == row.metrics.inliers and values["seconds"] == pytest.approx(row.timing.pair)


def test_a_recorded_bench_reads_back_one_scalar_per_pair_and_method(tmp_path: Path) -> None:
    path = tmp_path / "bench.rrd"
    with make_observer(f"save:{path}", blueprint=bench_blueprint) as observer:
        report = run_bench(small_config(methods=(*METHODS, "nonsense")), observer=observer)
    rows = recording_rows(path, timeline="pair")
    for method in METHODS:
        for metric in ("keypoints1", "matches", "inliers", "seconds"):
            assert rows[f"bench/{metric}/{method}"] == {"Scalars": report.tasks}, (metric, method)
    contents = recording_contents(path)
    assert contents["bench/pairs"] == {"TextDocument": 1}
    assert contents["bench/skipped"] == {"TextDocument": 1}  # the unknown method
    assert not any("nonsense" in e for e in contents)
