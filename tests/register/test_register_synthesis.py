"""The view-synthesis retry: a pair seen too obliquely for the descriptors, registered on simulated views."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from register_cases import KNOWN, corner_error, make_moving

import register
from ahfd.errors import InvalidParameterError
from register.config import RegisterConfig
from tests.observers import ListObserver


def oblique(image: np.ndarray, tilt: float, phi: float, psi: float) -> tuple[np.ndarray, np.ndarray]:
    """``image`` seen from the side: ``R(psi) diag(1 / tilt, 1) R(phi)`` about its centre, on a canvas
    that holds it; and the true transform, moving -> fixed."""
    h, w = image.shape[:2]

    def rotation(degrees: float) -> np.ndarray:
        a = math.radians(degrees)
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])

    a = rotation(psi) @ np.diag([1.0 / tilt, 1.0]) @ rotation(phi)
    centre = np.array([w / 2, h / 2])
    box = (np.array([[0, 0], [w, 0], [w, h], [0, h]]) - centre) @ a.T
    low, high = box.min(0), box.max(0)
    forward = np.eye(3)
    forward[:2, :2], forward[:2, 2] = a, -a @ centre - low
    size = (math.ceil(high[0] - low[0]), math.ceil(high[1] - low[1]))
    return cv2.warpPerspective(image, forward, size), np.linalg.inv(forward)


@pytest.fixture(scope="module")
def tilted(camera):
    moving, truth = oblique(camera, 4.0, 40.0, 10.0)
    return camera, moving, truth


def test_a_pair_tilted_by_4_registers_on_simulated_views(tilted):
    fixed, moving, truth = tilted
    result = register.register(fixed, moving)
    assert result.status == "ok" and result.hypothesis == "gray/views"
    assert corner_error(result.matrix, truth, moving.shape) < 2.0
    retry = result.views
    assert retry is not None and retry.used
    found = retry.search.found
    assert found is not None and found.fit >= 40
    assert max(v.tilt for v in found.views) > 2.0  # one of the images was simulated at a strong tilt
    report = result.report_dict()["views"]
    assert report["used"] and report["verified"] and report["tried"] == retry.search.tried
    assert "views" in result.timings_s and "verified by" in retry.summary()


def test_without_the_retry_the_tilted_pair_is_not_registered(tilted):
    fixed, moving, truth = tilted
    result = register.register(fixed, moving, RegisterConfig(views=False))
    assert result.views is None and result.report_dict()["views"] is None
    assert result.status != "ok" and corner_error(result.matrix, truth, moving.shape) > 20.0


def test_a_pair_with_feature_evidence_never_pays_for_views(camera):
    result = register.register(camera, make_moving(camera, KNOWN))
    assert result.status == "ok" and result.views is None and "views" not in result.timings_s


def test_views_must_be_a_bool():
    with pytest.raises(InvalidParameterError, match=r"views=.yes. is invalid: give True or False"):
        RegisterConfig(views="yes")  # type: ignore[arg-type]


def test_the_viewer_summary_says_when_the_views_were_used(tilted):
    fixed, moving, _ = tilted
    observer = ListObserver()
    register.register(fixed, moving, observer=observer)
    summary = observer.by_path()["register/summary"][1]
    assert "view synthesis" in summary and "used" in summary
