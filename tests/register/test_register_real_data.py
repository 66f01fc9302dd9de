"""Regression checks on three public pairs (skipped when ../shared/data is absent)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import register
from infra.io import read_image
from register.io import read_points

MANIFEST = Path(__file__).resolve().parents[3] / "shared/data/registration/pairs.json"
pytestmark = pytest.mark.skipif(not MANIFEST.is_file(), reason="../shared/data is absent")


@pytest.mark.parametrize(
    ("name", "limit"),
    [("retina/92", 5.0), ("retina/33", 5.0), ("remote_sensing/41", 5.0), ("histology/rat-kidney", None)],
)
def test_public_pair(name, limit):
    entry = next(p for p in json.loads(MANIFEST.read_text()) if p["name"] == name)
    root = MANIFEST.parent
    points = (read_points(root / entry["points_fixed"]), read_points(root / entry["points_moving"]))
    fixed, moving = read_image(root / entry["fixed"]), read_image(root / entry["moving"])
    r = register.register(fixed, moving, points=points)
    assert r.status != "failed"
    if limit is None:
        assert r.tre.rtre <= 0.015
    else:
        assert r.tre.median <= limit
