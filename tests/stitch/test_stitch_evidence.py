"""Believable cameras: a panorama that stretches its images is planned again as scans, or doubtful."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import stitch.stitcher as stitcher_module
from cli.commands.demo import SAMPLES
from stitch import StitchConfig, Stitcher, StitchError
from stitch.evidence import STRETCH_LIMIT, doubt, stretch
from stitch.types import Camera

PANORAMA = SAMPLES / "panorama"


def _camera(pitch_deg: float, focal: float) -> Camera:
    p = np.radians(pitch_deg)
    rx = ((1.0, 0.0, 0.0), (0.0, np.cos(p), -np.sin(p)), (0.0, np.sin(p), np.cos(p)))
    return Camera("a.png", 0, (328, 272), focal, (135.5, 163.5), 1.0, rx, (0.0, pitch_deg, 0.0))


def test_a_level_camera_keeps_its_shape_and_a_tilted_one_is_stretched() -> None:
    assert stretch([_camera(0.0, 300.0)], 300.0, "spherical")[0] == pytest.approx(1.0, abs=0.01)
    tilted = stretch([_camera(-57.0, 3000.0)], 3000.0, "spherical")[0]
    assert tilted == pytest.approx(1 / np.cos(np.radians(57.0)), rel=0.02) and tilted > STRETCH_LIMIT
    assert doubt([_camera(0.0, 300.0)], 300.0, "spherical") is None
    assert "stretch a.png 1.8" in (doubt([_camera(-57.0, 3000.0)], 3000.0, "spherical") or "")


def _truth_width(names: list[str]) -> float:
    """Width of the union of the crops' footprints in the source photo (their own scale is ~1)."""
    truth = json.loads((PANORAMA / "truth.json").read_text())
    xs = []
    for image in truth["images"]:
        if Path(image["image"]).name in names:
            h = np.asarray(image["H_to_source"], float)
            corners = np.array([[0, 0, 1], [271, 0, 1], [271, 327, 1], [0, 327, 1]], float) @ h.T
            xs += list(corners[:, 0] / corners[:, 2])
    return max(xs) - min(xs)


def test_two_crops_of_one_flat_photo_are_stitched_flat_not_stretched() -> None:
    """They came out 'ok' at 793 x 337 px (about 1.8x too wide) through a spherical panorama."""
    names = ["panorama_1.png", "panorama_2.png"]
    panorama, report = Stitcher(StitchConfig()).stitch([PANORAMA / n for n in names])
    assert report.status == "ok" and report.mode == "scans"
    assert any("stitched as scans" in w for w in report.warnings)
    assert panorama.shape[1] == pytest.approx(_truth_width(names), rel=0.1)


def test_three_crops_stay_a_panorama() -> None:
    _, report = Stitcher(StitchConfig()).stitch(sorted(PANORAMA.glob("panorama_*.png")))
    assert report.status == "ok" and report.mode == "panorama" and not report.warnings


def test_doubtful_when_no_other_model_does_better(monkeypatch: pytest.MonkeyPatch) -> None:
    real = stitcher_module.Stitcher._plan

    def no_scans(self, *args, **kwargs):
        if self.config.mode == "scans":
            raise StitchError("scans cannot")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(stitcher_module.Stitcher, "_plan", no_scans)
    _, report = Stitcher(StitchConfig()).stitch([PANORAMA / "panorama_1.png", PANORAMA / "panorama_2.png"])
    assert report.status == "doubtful" and report.mode == "panorama"
    assert "try --mode scans" in report.warnings[-1]
