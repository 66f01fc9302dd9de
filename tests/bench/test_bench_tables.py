"""Aggregation into tables, on hand-made rows with known answers; baselines come from the methods table."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import pytest

from bench import methods, tables
from bench.results import BenchReport, PairResult

MakeReport = Callable[[list[PairResult], tuple[str, ...]], BenchReport]


def test_synthetic_table_means_shares_and_medians(rows: list[PairResult], make_report: MakeReport) -> None:
    table = tables.synthetic_table(make_report(rows, ("ahfd", "sift", "orb")))
    records = {r["Method"]: r for r in table.records()}
    assert set(records) == {"AHFD", "SIFT", "ORB"}
    ahfd = records["AHFD"]
    assert ahfd["Pairs"] == 2 and ahfd["KP"] == pytest.approx(20.0)
    assert ahfd["Accuracy (%)"] == pytest.approx(70.0)
    assert ahfd["H correct @3px (%)"] == pytest.approx(50.0)  # 0.5 px yes, 4 px no
    assert records["ORB"]["H correct @3px (%)"] == pytest.approx(50.0)  # no homography counts as a failure
    assert ahfd["CPU (s)"] == pytest.approx(0.2)  # median of 0.1 and 0.3


def test_summary_ranks_against_the_baselines(rows: list[PairResult], make_report: MakeReport) -> None:
    table = tables.summary_table(make_report(rows, ("ahfd", "sift", "orb")), "ahfd")
    cells = dict(zip(table.columns, table.rows[0], strict=True))
    assert cells["Group"] == "SV +30%"
    assert cells["Accuracy"] == "2/3 (70; best baseline SIFT 80)"
    assert cells["H @3px"] == "=2/3 (50; best baseline SIFT 100)"  # ORB ties at 1 pair of 2
    assert cells["CPU time"] == "2/3 (0.2; best baseline ORB 0.05)"


def test_a_new_subject_method_is_one_table_entry(
    monkeypatch: pytest.MonkeyPatch, rows: list[PairResult], make_report: MakeReport
) -> None:
    mine = methods.Method("Mine", methods.METHODS["orb"].factory, "test entry", baseline=False)
    monkeypatch.setitem(methods.METHODS, "mine", mine)
    rows = [dataclasses.replace(r, method="mine") if r.method == "ahfd" else r for r in rows]
    report = make_report(rows, ("mine", "sift", "orb"))
    assert tables.label("mine") == "Mine"
    summary = tables.summary_table(report, "mine")
    assert dict(zip(summary.columns, summary.rows[0], strict=True))["Accuracy"].startswith("2/3 (70")
