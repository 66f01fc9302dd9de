"""Observers: the null observer costs nothing, and the detector's hooks log every stage."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import ahfd
from ahfd import BLOB, CORNER
from ahfd.observe import NULL_OBSERVER
from pair.observe import log_match
from register.observe import _log_images as log_registration
from tests.observers import DETECT_ENTITIES, Exploding, ListObserver

FIELDS = ("xy", "scale", "angle", "response", "branch", "descriptors")


def test_null_observer_leaves_extract_unchanged(camera):
    plain = ahfd.extract(camera)
    for observer in (NULL_OBSERVER, NULL_OBSERVER.scoped("detect/x"), ListObserver(), Exploding()):
        f = ahfd.extract(camera, observer=observer)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(f, name), getattr(plain, name), err_msg=name)
        assert f.adaptive == plain.adaptive


def test_disabled_observers_are_never_called(camera, matched_pair):
    images, features, matches, h, inliers = matched_pair
    observer = Exploding()
    assert not observer.enabled and observer.scoped("a/b") is observer
    ahfd.extract(camera, observer=observer)
    log_match(observer, images, features, matches, h, inliers)
    log_registration(observer, camera, camera, camera, (np.zeros((3, 2)), np.zeros((3, 2))), {"ncc": (0, 1)})
    with NULL_OBSERVER as null:
        assert null is NULL_OBSERVER and not null.enabled


def test_hooks_log_every_stage_with_the_documented_paths(camera):
    observer = ListObserver()
    f = ahfd.extract(camera, observer=observer.scoped("detect/cam"))
    logged = observer.by_path()
    assert set(logged) == {f"detect/cam/{p}" for p in DETECT_ENTITIES}
    verbs = {"Image": "image", "Boxes2D": "boxes", "Points2D": "points", "TextDocument": "text"}
    for path, archetype in DETECT_ENTITIES.items():
        assert logged[f"detect/cam/{path}"][0] == verbs.get(archetype, "scalar"), path
    for key in ("input", "preprocessed", "entropy/heat"):
        _, image, kw = logged[f"detect/cam/{key}"]
        size = kw.get("pixel_size", 1)
        assert tuple(size * np.array(image.shape[:2])) == camera.shape and image.dtype == np.uint8
    for branch, name in ((CORNER, "corner"), (BLOB, "blob")):
        _, xy, kw = logged[f"detect/cam/keypoints/{name}"]
        mine = f.branch == branch
        np.testing.assert_array_equal(xy, f.xy[mine])  # OpenCV (x, y): the observer shifts
        np.testing.assert_array_equal(kw["radii"], f.scale[mine])
        assert xy.dtype == np.float32 and len(xy) == f.counts()[name]
    mins, sizes = logged["detect/cam/entropy/selected"][1]
    assert len(mins) == len(sizes) == f.adaptive.blocks_selected
    assert logged["detect/cam/adaptive/entropy_threshold"][1] == f.adaptive.entropy_threshold
    assert "T_H" in logged["detect/cam/adaptive"][1]


@pytest.mark.parametrize(("shape", "pixel"), [((256, 256), 32), ((272, 328), 8), ((250, 333), 1)])
def test_the_heat_image_tiles_blocks_and_image_exactly(camera, shape, pixel):
    image = cv2.resize(camera, shape[::-1])
    observer = ListObserver()
    ahfd.extract(image, observer=observer)
    _, heat, kw = observer.by_path()["entropy/heat"]
    assert kw["pixel_size"] == pixel and heat.shape == (shape[0] // pixel, shape[1] // pixel, 3)
    full = np.repeat(np.repeat(heat, pixel, axis=0), pixel, axis=1)
    blocks = full[::32, ::32]  # the colour of each 32 px block: constant inside the block
    np.testing.assert_array_equal(np.repeat(np.repeat(blocks, 32, 0), 32, 1)[: shape[0], : shape[1]], full)


def test_selected_blocks_cover_their_pixels(camera):
    observer = ListObserver()
    ahfd.extract(camera, ahfd.AHFDConfig.from_options(block_size=48), observer=observer)
    mins, sizes = observer.by_path()["entropy/selected"][1]
    assert np.all((mins + 0.5) % 48 == 0)  # pixel edges: block k starts at x = 48 k - 0.5
    right = mins + 0.5 + sizes
    assert right[:, 0].max() <= camera.shape[1] and right[:, 1].max() <= camera.shape[0]
    assert np.all((sizes == 48) | (right == camera.shape[1]) | (right == camera.shape[0]))
