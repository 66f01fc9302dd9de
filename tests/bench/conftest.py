"""Fixtures of the benchmark's tests: a small manifest of real pairs with every kind of bad entry."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data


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
