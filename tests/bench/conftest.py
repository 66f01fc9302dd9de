"""Fixtures of the benchmark's tests: a manifest with every kind of bad entry, hand-made result rows."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data

from bench.config import BenchConfig
from bench.metrics import PairMetrics
from bench.results import BenchReport, Environment, PairResult, Timing


@pytest.fixture(scope="module")
def manifest(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A manifest with one good synthetic 'real' pair and one entry per kind of bad input."""
    root = tmp_path_factory.mktemp("pairs")
    gray = cv2.resize(skimage.data.camera(), (320, 320), interpolation=cv2.INTER_AREA)
    hom = np.array([[0.95, 0.12, 8.0], [-0.1, 0.97, 12.0], [2e-5, 1e-5, 1.0]])
    cv2.imwrite(str(root / "a.png"), gray)
    cv2.imwrite(str(root / "b.png"), cv2.warpPerspective(gray, hom, (320, 320)))
    (root / "truncated.png").write_bytes((root / "a.png").read_bytes()[:300])
    (root / "notes.png").write_text("not an image")
    good = {"name": "good", "kind": "test", "image1": "a.png", "image2": "b.png", "H_1to2": hom.tolist()}
    entries = [
        good,
        {**good, "name": "missing-file", "image2": "nowhere.png"},
        {**good, "name": "singular", "H_1to2": [[1, 0, 0], [2, 0, 0], [0, 0, 1]]},
        {**good, "name": "not-an-image", "image2": "notes.png"},
        {**good, "name": "truncated", "image2": "truncated.png"},
        {"name": "no-homography", "kind": "test", "image1": "a.png", "image2": "b.png"},
        {**good, "name": "good"},
    ]
    path = root / "pairs.json"
    path.write_text(json.dumps(entries))
    return path


ZERO = PairMetrics(
    0, 0, 0, 0, 0, 0, *(0.0,) * 7, localisation_error=math.nan, inliers=0, corner_error=math.inf
)


def _row(method: str, pair: str, accuracy: float, corner_error: float, cpu: float) -> PairResult:
    return PairResult(
        protocol="synthetic",
        pair=pair,
        group="SV +30%",
        method=method,
        size1=(100, 100),
        size2=(100, 100),
        descriptor_bytes=32,
        metrics=dataclasses.replace(
            ZERO, keypoints1=10, keypoints2=30, accuracy=accuracy, corner_error=corner_error
        ),
        timing=Timing(0.0, 0.0, 0.0, 0.0, cpu / 2, cpu / 2, 0.0),
    )


def _report(rows: list[PairResult], names: tuple[str, ...]) -> BenchReport:
    return BenchReport(
        config=BenchConfig(methods=names, manifest=None),
        methods=names,
        rows=tuple(rows),
        skipped=(),
        tasks=2,
        execution="in-process",
        at_once=1,
        cv_threads=1,
        started="2026-01-01T00:00:00+00:00",
        wall_time=1.0,
        environment=Environment("3.11", "test", 2, "0" * 12, (0.0, 0.0, 0.0), ()),
    )


ROWS = (
    _row("ahfd", "a/sv+30", 0.8, 0.5, 0.1),
    _row("sift", "a/sv+30", 0.9, 2.0, 0.2),
    _row("orb", "a/sv+30", 0.5, math.inf, 0.05),
    _row("ahfd", "b/sv+30", 0.6, 4.0, 0.3),
    _row("sift", "b/sv+30", 0.7, 1.0, 0.3),
    _row("orb", "b/sv+30", 0.5, 2.5, 0.05),
)


@pytest.fixture
def rows() -> list[PairResult]:
    """Two synthetic pairs (group "SV +30%") of ahfd, sift and orb with known accuracy, corner error, CPU.

    ahfd: accuracy 0.8/0.6, corner error 0.5/4 px, CPU 0.1/0.3 s; sift: 0.9/0.7, 2/1 px, 0.2/0.3 s;
    orb: 0.5/0.5, none/2.5 px, 0.05/0.05 s; 10 and 30 keypoints everywhere.
    """
    return list(ROWS)


@pytest.fixture
def make_report() -> Callable[[list[PairResult], tuple[str, ...]], BenchReport]:
    """``make_report(rows, methods)``: a BenchReport around hand-made rows."""
    return _report
