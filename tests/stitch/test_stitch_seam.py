"""Seam finders (:mod:`stitch.seam`): every entry of ``FINDERS`` on a two-image set whose best
seam is known, and every entry through the stitcher."""

from __future__ import annotations

import numpy as np
import pytest

from stitch import StitchConfig, Stitcher
from stitch.seam import FINDERS, find_seams
from stitch.warp import Warped


@pytest.fixture(scope="module")
def low() -> Warped:
    """Of one textured scene, A (56 rows) on x 0..119 and B (48 rows, from y 4) on x 80..199: their
    borders cross on A's right side, where a seam starts and ends. In the overlap's left half
    (x 80..99) B shows something else: a seam costs nothing only in x 100..119."""
    rng = np.random.default_rng(1)
    scene = rng.integers(0, 256, (56, 200, 3), dtype=np.uint8)
    a, b = scene[:, :120].copy(), scene[4:52, 80:].copy()
    b[:, :20] = rng.integers(0, 256, (48, 20, 3), dtype=np.uint8)
    masks = [np.full((56, 120), 255, np.uint8), np.full((48, 120), 255, np.uint8)]
    return Warped([(0, 0), (80, 4)], [a, b], masks)


def first_columns_of_b(seams: list[np.ndarray]) -> np.ndarray:
    """Per row, the first canvas column B keeps in the overlap."""
    return 80 + np.argmax(seams[1] > 0, axis=1)


@pytest.mark.parametrize("kind", list(FINDERS))
def test_every_finder_keeps_each_image_inside_its_mask(low: Warped, kind: str) -> None:
    seams = find_seams(low, kind)
    assert [s.shape for s in seams] == [(56, 120), (48, 120)]
    assert all(s.dtype == np.uint8 for s in seams)
    only_a = seams[0][:, :80], seams[0][:4], seams[0][52:]
    assert all((s > 0).all() for s in only_a) and (seams[1][:, 40:] > 0).all()


@pytest.mark.parametrize("kind", [k for k in FINDERS if k.startswith(("gc_", "dp_"))])
def test_cost_driven_finders_cut_where_the_images_agree(low: Warped, kind: str) -> None:
    seams = find_seams(low, kind)
    starts = first_columns_of_b(seams)
    assert ((starts >= 100) & (starts <= 120)).all()
    assert not ((seams[0][4:52, 80:] > 0) & (seams[1][:, :40] > 0)).any()  # every pixel to one image


def test_voronoi_splits_the_overlap_evenly_and_no_keeps_it_whole(low: Warped) -> None:
    """Voronoi: an overlap pixel goes to the image whose own part is nearer (distance to B's part
    ``120 - x``; to A's, the nearest of x 79 and rows 3 and 52)."""
    rows, x = np.mgrid[0:48, 80:120]
    to_a = np.minimum(x - 79, np.minimum(rows + 1, 48 - rows))
    expected = 80 + np.argmax(120 - x <= to_a, axis=1)
    assert expected[0] == 119 and expected[24] == 100
    assert (np.abs(first_columns_of_b(find_seams(low, "voronoi")) - expected) <= 1).all()
    assert all((s == 255).all() for s in find_seams(low, "no"))


@pytest.mark.parametrize("kind", list(FINDERS))
def test_every_finder_through_the_stitcher(crops: list[np.ndarray], kind: str) -> None:
    """Every seam finder places every crop (voronoi and no crash OpenCV's own classes' binding)."""
    pano, report = Stitcher(StitchConfig(mode="scans", seam_finder=kind)).stitch(crops)
    assert report.status == "ok" and abs(pano.shape[1] - 560) <= 3
