"""Figures: PNGs for the protocols that have rows, and one line naming the pip install without matplotlib."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from bench import figures
from bench.results import BenchReport, PairResult
from infra.errors import MissingExtraError

MakeReport = Callable[[list[PairResult], tuple[str, ...]], BenchReport]

PNG = b"\x89PNG\r\n\x1a\n"


def test_bar_charts_for_synthetic_rows_only(
    tmp_path: Path, rows: list[PairResult], make_report: MakeReport
) -> None:
    written = figures.write_figures(make_report(rows, ("ahfd", "sift", "orb")), tmp_path)
    assert written == [f.file for f in figures.FIGURES]  # no real rows: no curve figure
    assert all((tmp_path / name).read_bytes()[:8] == PNG for name in written)


def test_without_matplotlib_one_line_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, rows: list[PairResult], make_report: MakeReport
) -> None:
    find_spec = importlib.util.find_spec

    def without_matplotlib(name: str, *args: Any) -> Any:
        return None if name == "matplotlib" else find_spec(name, *args)

    monkeypatch.setattr(importlib.util, "find_spec", without_matplotlib)
    with pytest.raises(MissingExtraError) as caught:
        figures.write_figures(make_report(rows, ("ahfd", "sift", "orb")), tmp_path)
    message = str(caught.value)
    assert "\n" not in message and "ahfd bench" in message and "pip install 'ahfd[bench]'" in message
    assert not any(tmp_path.iterdir())
