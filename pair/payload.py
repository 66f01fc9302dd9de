"""The JSON documents of one image's features and of a matched pair (what ``ahfd detect`` and
``ahfd match`` write), as plain builtins ready for :func:`infra.output.write_json`.

Every document starts with ``ahfd_version`` (the package's version) and ``schema_version``
(:data:`infra.output.SCHEMA_VERSION`), by :func:`infra.output.versions`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ahfd.config import AHFDConfig, MatchConfig
from ahfd.types import BLOB, CORNER, Features
from infra.output import versions

from .homography import HomographyConfig
from .run import PairResult
from .views import views_payload

__all__ = ["f32", "features_brief", "features_payload", "match_payload"]


def f32(values: np.ndarray) -> list[Any]:
    """A float32 array as nested lists of the shortest decimals that round-trip in float32.

    Parameters
    ----------
    values : array_like
        Any shape; converted to float32 first.

    Returns
    -------
    list
        Nested like ``values``; ``np.float32(result)`` gives ``values`` back exactly.
    """
    a = np.asarray(values, np.float32)
    # str() of a float32 is its shortest round-tripping decimal (vectorised, not a per-value loop).
    return np.vectorize(float, otypes=[float])(a.astype(str)).tolist()


def features_brief(f: Features) -> dict[str, Any]:
    """Counts and adaptive choices of one image (the ``features`` entries of :func:`match_payload`).

    Parameters
    ----------
    f : Features

    Returns
    -------
    dict
        ``count``, ``counts`` per branch and ``adaptive`` (None when not recorded).
    """
    return {
        "count": len(f),
        "counts": f.counts(),
        "adaptive": dataclasses.asdict(f.adaptive) if f.adaptive else None,
    }


def features_payload(
    image: Path, f: Features, config: AHFDConfig, descriptors: Path | None = None
) -> dict[str, Any]:
    """The JSON document of one image's keypoints (``ahfd detect -o``).

    Parameters
    ----------
    image : Path
        The image the features come from (recorded as given).
    f : Features
        Its features; the keypoints are written in ``f``'s order (strongest first).
    config : AHFDConfig
        The settings they were extracted with (recorded as flag options).
    descriptors : Path, optional
        Where the descriptors were saved, if they were.

    Returns
    -------
    dict
        Versions, image size, counts, adaptive choices, config, descriptor kind and
        shape, and the keypoints as columns (``xy`` (N, 2), ``scale``, ``angle``,
        ``response``, ``branch``), float32 values as their shortest decimals.
    """
    return {
        **versions(),
        "image": str(image),
        "width": f.image_size[1],
        "height": f.image_size[0],
        "count": len(f),
        "counts": f.counts(),
        "adaptive": dataclasses.asdict(f.adaptive) if f.adaptive else None,
        "config": config.options(),
        "descriptor": {
            "kind": config.describe.descriptor,
            "shape": list(f.descriptors.shape),
            "dtype": str(f.descriptors.dtype),
            "file": str(descriptors) if descriptors else None,
        },
        "branches": {"corner": CORNER, "blob": BLOB},
        "keypoints": {
            "xy": f32(f.xy),
            "scale": f32(f.scale),
            "angle": f32(f.angle),
            "response": f32(f.response),
            "branch": f.branch.tolist(),
        },
    }


def match_payload(
    pair: PairResult, config: AHFDConfig, match_config: MatchConfig, homography: HomographyConfig
) -> dict[str, Any]:
    """The JSON document of a matched pair (``ahfd match -o``).

    Parameters
    ----------
    pair : PairResult
    config, match_config, homography
        The settings the pair was matched with (recorded in full).

    Returns
    -------
    dict
        Versions, the images, each image's :func:`features_brief`, match and inlier
        counts, tau, whether the fit is verified, ``H`` (3x3 lists, or None) and its
        convention, the view-synthesis retry (``views``, :func:`pair.views.views_payload`) and the settings.
    """
    fit = pair.fit
    return {
        **versions(),
        "image1": str(pair.paths[0]),
        "image2": str(pair.paths[1]),
        "features": {"image1": features_brief(pair.features[0]), "image2": features_brief(pair.features[1])},
        "matches": len(pair.matches),
        "candidates": pair.matches.candidates,
        "tau": pair.matches.tau,
        "inliers": int(fit.inliers.sum()),
        "verified": fit.verified,
        "H": fit.H.tolist() if fit.H is not None else None,
        "convention": "x2 ~ H @ [x1, y1, 1]; (x, y) pixels, OpenCV",
        "views": views_payload(pair.views),
        "config": config.options(),
        "match_config": dataclasses.asdict(match_config),
        "homography": dataclasses.asdict(homography),
    }
