"""Observers the tests use: one that records every call, one that must never be called."""

from __future__ import annotations

import socket
from typing import Any

import numpy as np

from ahfd.observe import Observer

#: What ahfd.extract logs under ``detect/<image>`` (entity path -> archetype).
DETECT_ENTITIES = {
    "input": "Image",
    "preprocessed": "Image",
    "entropy/heat": "Image",
    "entropy/selected": "Boxes2D",
    "keypoints/corner": "Points2D",
    "keypoints/blob": "Points2D",
    "adaptive": "TextDocument",
    "adaptive/noise_sigma": "Scalars",
    "adaptive/smoothing_sigma": "Scalars",
    "adaptive/entropy_threshold": "Scalars",
    "adaptive/blocks_selected_share": "Scalars",
}
#: What pair.observe.log_match logs under ``match/<pair>``.
MATCH_ENTITIES = {
    "images": "Image",
    "inliers": "LineStrips2D",
    "outliers": "LineStrips2D",
    "outline": "LineStrips2D",
    "summary": "TextDocument",
    "summary/tau": "Scalars",
    "summary/inlier_share": "Scalars",
}


class ListObserver(Observer):
    """Records every verb call as (verb, path, payload, options)."""

    enabled = True

    def __init__(self) -> None:
        self.calls: list[tuple[str, str, Any, dict[str, Any]]] = []

    def _add(self, verb: str, path: str, payload: Any, **kw: Any) -> None:
        self.calls.append((verb, path, payload, kw))

    def image(self, path: str, image: np.ndarray, **kw: Any) -> None:
        self._add("image", path, image, **kw)

    def points(self, path: str, xy: np.ndarray, **kw: Any) -> None:
        self._add("points", path, xy, **kw)

    def lines(self, path: str, strips: Any, **kw: Any) -> None:
        self._add("lines", path, strips, **kw)

    def boxes(self, path: str, mins: np.ndarray, sizes: np.ndarray, **kw: Any) -> None:
        self._add("boxes", path, (mins, sizes), **kw)

    def scalar(self, path: str, value: float) -> None:
        self._add("scalar", path, value)

    def text(self, path: str, text: str, **kw: Any) -> None:
        self._add("text", path, text, **kw)

    def by_path(self) -> dict[str, tuple[str, Any, dict[str, Any]]]:
        return {path: (verb, payload, kw) for verb, path, payload, kw in self.calls}


class Exploding(Observer):
    """A disabled observer whose verbs must never be reached."""

    def _boom(self, *args: Any, **kw: Any) -> None:
        raise AssertionError("a hook logged through a disabled observer")

    image = points = lines = boxes = scalar = series = bars = text = step = flush = _boom


def free_port() -> int:
    """A local TCP port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
