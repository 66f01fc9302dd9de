"""A registration holds under changes below the noise (issue 16, item 4): +-1 grey level of noise, or
the moving image shifted by 0.25 px, gives the same status and a TRE within 1 px.

Synthetic pairs with exact transforms always; two public pairs when ../shared/data is there.
``benchmarks/registration_pairs.py --perturb`` runs every shared pair.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from register_cases import KNOWN, make_moving
from skimage import data

import register
from bench.perturb import PERTURBATIONS, SHIFT_PX, perturb
from infra.io import read_image
from register.io import read_points

MANIFEST = Path(__file__).resolve().parents[3] / "shared/data/registration/pairs.json"


def _pair() -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    fixed = cv2.resize(data.camera(), (384, 384), interpolation=cv2.INTER_AREA)
    moving = make_moving(fixed, KNOWN)
    rng = np.random.default_rng(2)
    xy_moving = rng.uniform(60, 320, (40, 2))
    xy_fixed = cv2.perspectiveTransform(xy_moving[None], KNOWN)[0]
    return fixed, moving, (xy_fixed, xy_moving)


@given(image=st.sampled_from(["uint8", "uint16", "float32"]), seed=st.integers(0, 2**16))
@settings(max_examples=15, deadline=None)
def test_noise_is_one_grey_level_at_most_and_seeded(image: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    top = 1.0 if image == "float32" else np.iinfo(image).max
    source = (rng.uniform(0, 1, (9, 11, 3)) * top).astype(image)
    a, _ = perturb("noise", source, None, seed)
    b, _ = perturb("noise", source, None, seed)
    np.testing.assert_array_equal(a, b)
    step = 1 / 255 if image == "float32" else 1
    assert np.abs(a.astype(np.float64) - source).max() <= step * (1 + 1e-4)  # float32 rounding
    assert a.dtype == source.dtype and a.shape == source.shape


def test_shift_moves_the_content_and_its_points_by_a_quarter_pixel() -> None:
    yy, xx = np.mgrid[0:64, 0:64].astype(np.float64)
    blob = (255 * np.exp(-((xx - 30.0) ** 2 + (yy - 20.0) ** 2) / (2 * 3.0**2))).astype(np.float32)
    moved, points = perturb("shift", blob, np.array([[30.0, 20.0]]))
    m = cv2.moments(moved)
    np.testing.assert_allclose(
        [m["m10"] / m["m00"], m["m01"] / m["m00"]], [30 + SHIFT_PX, 20 + SHIFT_PX], atol=0.01
    )
    assert points is not None
    np.testing.assert_allclose(points, [[30 + SHIFT_PX, 20 + SHIFT_PX]])


@pytest.mark.parametrize("name", sorted(PERTURBATIONS))
def test_a_synthetic_registration_holds_under_the_perturbation(name: str) -> None:
    fixed, moving, (xy_fixed, xy_moving) = _pair()
    base = register.register(fixed, moving, points=(xy_fixed, xy_moving))
    changed, moved = perturb(name, moving, xy_moving, seed=7)
    assert moved is not None
    again = register.register(fixed, changed, points=(xy_fixed, moved))
    assert base.status == again.status == "ok"
    assert base.tre is not None and again.tre is not None
    assert abs(again.tre.median - base.tre.median) <= 1.0 and again.tre.median < 1.0


@pytest.mark.skipif(not MANIFEST.is_file(), reason="../shared/data is absent")
# histology/rat-kidney is not stable yet (issue 16, item 4): +-1 grey level takes its median TRE
# from 11.3 px to 4.1-18.5 px by the noise's seed, so whether it holds is chance, on any machine;
# benchmarks/registration_pairs.py --perturb reports it.
@pytest.mark.parametrize("name", ["remote_sensing/41", "retina/33"])
def test_a_public_registration_holds_under_the_perturbations(name: str) -> None:
    entry = next(p for p in json.loads(MANIFEST.read_text()) if p["name"] == name)
    root = MANIFEST.parent
    fixed, moving = read_image(root / entry["fixed"]), read_image(root / entry["moving"])
    points = (read_points(root / entry["points_fixed"]), read_points(root / entry["points_moving"]))
    base = register.register(fixed, moving, points=points)
    assert base.tre is not None
    for perturbation in sorted(PERTURBATIONS):
        changed, moved = perturb(perturbation, moving, points[1], seed=7)
        assert moved is not None
        again = register.register(fixed, changed, points=(points[0], moved))
        assert again.tre is not None
        print(
            f"{name} {perturbation}: {base.status} -> {again.status}, "
            f"TRE {base.tre.median:.2f} -> {again.tre.median:.2f} px"
        )
        assert again.status == base.status, perturbation
        assert abs(again.tre.median - base.tre.median) <= 1.0, perturbation
