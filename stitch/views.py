"""Stage 2b, views: the view-synthesis retry of images the plain matches leave out (MODS style).

An image that no confident pair joins to the largest group of images would be dropped. Its
view may be too oblique for the descriptors (a document or a facade shot at a slant). When
``StitchConfig.views`` is on, each of its matched pairs with the group (most plain matches
first, at most :data:`MAX_PARTNERS`) is matched again on affine-simulated views
(:func:`ahfd.views.match_views`: tilts and rotations as in ASIFT, one image first, then the
other, then both), stopping at the first view pair whose matches fit the mode's motion with
the pair's confidence and is a possible view (:func:`plausible`). The inlier keypoints of a
synthetic view are appended to its image's features (an image matched as it is already has
them), so that the pair's fit refers to them as every other fit refers to its own; the cameras,
the bundle adjustment and the control points then use them unchanged. Sets whose images all join
pay nothing. When the cameras cannot hold what the views found, the stitcher plans again without
them (:meth:`stitch.Stitcher._without_views`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ahfd.config import AHFDConfig
from ahfd.types import Features, Matches
from ahfd.views import View, ViewConfig, ViewMatch, ViewSearch, match_views

from .pairs import Fitting, duplicates, fit_matches, groups
from .types import PairFit, ViewRetry

__all__ = ["MAX_AREA_CHANGE", "MAX_PARTNERS", "appended", "plausible", "retry_left_out"]

#: Pairs of a left-out image retried on views, its pairs with the most plain matches first. A
#: retry that verifies nothing runs every step (86 view pairs with the default views: 1.9 s for
#: a 512 x 512 image that overlaps nothing, 1.0 s for its second pair, whose views of it are made
#: already; measured), so an image that belongs to no group costs at most this many of them.
MAX_PARTNERS = 2
#: Most change of image i's area under a verifying view pair's motion (either way): a tilt of 4
#: with a scale of 2 between the images.
MAX_AREA_CHANGE = 16.0


def appended(features: Features, extra: Features, index: np.ndarray) -> tuple[Features, np.ndarray]:
    """``features`` with ``extra``'s keypoints ``index`` appended, and their new indices.

    Parameters
    ----------
    features, extra : Features
        Of the same image, the same descriptor and norm (``extra`` from a view, mapped back).
    index : (K,) int
        Keypoints of ``extra`` to append.

    Returns
    -------
    Features, (K,) int32
    """

    def grow(name: str) -> np.ndarray:
        return np.concatenate([getattr(features, name), getattr(extra, name)[index]])

    at = np.arange(len(features), len(features) + len(index), dtype=np.int32)
    grown = dataclasses.replace(
        features,
        xy=grow("xy"),
        scale=grow("scale"),
        angle=grow("angle"),
        response=grow("response"),
        branch=grow("branch"),
        descriptors=grow("descriptors"),
    )
    return grown, at


def plausible(hom: np.ndarray | None, size: tuple[int, int], centred: bool) -> bool:
    """Whether ``hom`` maps image i onto a real view of it: in front of the camera, not folded, its
    area changed by at most :data:`MAX_AREA_CHANGE` either way.

    Many view pairs are judged, so a fit that passes the confidence by chance must also be a
    possible view (measured: a tilt-4 view of random noise gave 21 of 30 matches to a similarity
    of scale 0, all points sent to one).

    Parameters
    ----------
    hom : (3, 3) or None
        ``x_j ~ hom x_i``.
    size : (int, int)
        (height, width) of image i.
    centred : bool
        Whether ``hom`` works on points relative to the image centre (homographies,
        :func:`stitch.pairs.centred`).

    Returns
    -------
    bool
        False for no ``hom``.
    """
    if hom is None:
        return False
    h, w = size
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float64)
    if centred:
        corners -= [w * 0.5, h * 0.5]
    warped = np.c_[corners, np.ones(4)] @ np.asarray(hom, np.float64).T
    if not np.all(warped[:, 2] > 1e-9):
        return False
    xy = warped[:, :2] / warped[:, 2:]
    edges = np.roll(xy, -1, axis=0) - xy
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    area = 0.5 * float(np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1]))
    # The corners turn clockwise on screen (y down): positive cross products and area.
    return bool(np.all(turns > 0)) and 1.0 / MAX_AREA_CHANGE <= area / (w * h) <= MAX_AREA_CHANGE


def _verified(fit: PairFit, size: tuple[int, int], fitting: Fitting) -> bool:
    """Whether a view pair's fit would join its two images: confident, not the same view twice,
    and a possible view (:func:`plausible`)."""
    return (
        fit.confidence >= fitting.confidence_threshold
        and not fit.duplicate
        and plausible(fit.hom, size, fitting.model == "homography")
    )


@dataclass(frozen=True)
class _Inputs:
    """The work images, their feature masks, their plain features, and each one's synthetic views'
    features once made (shared by its retries: ``ahfd.views.match_views``'s ``caches``)."""

    images: Sequence[np.ndarray]
    masks: Sequence[np.ndarray | None]
    features: Sequence[Features]
    views: Sequence[dict[View, Features]]


def _retry_pair(
    pair: tuple[int, int], inputs: _Inputs, fitting: Fitting, settings: tuple[ViewConfig, AHFDConfig]
) -> ViewSearch[PairFit]:
    """The view search of one pair ``(i, j)``, ``i < j``, judged by :func:`stitch.pairs.fit_matches`."""
    i, j = pair
    views, detector = settings

    def verify(fa: Features, fb: Features, m: Matches) -> tuple[PairFit, bool]:
        fit = fit_matches(i, j, fa, fb, m, fitting)
        return fit, _verified(fit, fa.image_size, fitting)

    return match_views(
        (inputs.images[i], inputs.images[j]),
        (inputs.features[i], inputs.features[j]),
        verify,
        views,
        detector,
        fitting.matching,
        (inputs.masks[i], inputs.masks[j]),
        (inputs.views[i], inputs.views[j]),
    )


def _partners(k: int, group: Sequence[int], fits: Sequence[PairFit]) -> list[int]:
    """Positions in ``fits`` of image ``k``'s pairs with the images of ``group``, most plain
    matches first."""
    mine = [n for n, f in enumerate(fits) if k in (f.i, f.j) and ({f.i, f.j} - {k}) <= set(group)]
    return sorted(mine, key=lambda n: -fits[n].matches)[:MAX_PARTNERS]


def retry_left_out(
    images: Sequence[np.ndarray],
    masks: Sequence[np.ndarray | None],
    names: Sequence[str],
    features: Sequence[Features],
    fits: Sequence[PairFit],
    fitting: Fitting,
    settings: tuple[ViewConfig, AHFDConfig],
) -> tuple[list[Features], list[PairFit], tuple[ViewRetry, ...]]:
    """The view-synthesis retry of every image the confident pairs leave out of the largest group:
    against the group, and again against the images that join it later.

    Parameters
    ----------
    images, masks : sequence
        The work images and feature masks the features come from.
    names : sequence of str
    features : sequence of Features
    fits : sequence of PairFit
        The plain fits of the candidate pairs.
    fitting : Fitting
    settings : (ViewConfig, AHFDConfig)
        The views simulated, and the detector's settings.

    Returns
    -------
    features : list of Features
        With the verifying view pairs' inlier keypoints of synthetic views appended (the inputs
        when nothing was verified).
    fits : list of PairFit
        With the verifying fits in place of the plain ones.
    retries : tuple of ViewRetry
        One per pair retried, in order.
    """
    inputs = _Inputs(images, masks, tuple(features), [{} for _ in features])
    features, fits = list(features), list(fits)
    retries: list[ViewRetry] = []
    copies = frozenset(duplicates(fits))  # a copy of another view is dropped, not retried
    seen: dict[int, frozenset[int]] = {}  # the group each left-out image was last retried against
    while True:
        group = max(groups(len(names), fits, fitting.confidence_threshold, copies), key=len)
        # An image is retried against the images that joined the group since its last retry, so
        # that the outcome does not depend on the images' order; each pair is retried once.
        pick = next(
            (
                (k, new)
                for k in range(len(names))
                if k not in group and k not in copies and (new := set(group) - seen.get(k, frozenset()))
            ),
            None,
        )
        if pick is None:
            return features, fits, tuple(retries)
        k, new = pick
        seen[k] = frozenset(group)
        for at in _partners(k, sorted(new), fits):
            before, start = fits[at], time.perf_counter()
            # Matched on the plain features: an image matched as it is then gives indices into
            # them, which stay the prefix of its grown features.
            search = _retry_pair((before.i, before.j), inputs, fitting, settings)
            found = search.found
            if found is not None:
                query = _joined(features, before.i, found, 0)
                train = _joined(features, before.j, found, 1)
                fits[at] = dataclasses.replace(found.fit, query=query, train=train)
            retries.append(_record(names, before, search, time.perf_counter() - start))
            if found is not None:
                break


def _joined(features: list[Features], k: int, found: ViewMatch[PairFit], side: int) -> np.ndarray:
    """Indices into image ``k``'s features of the verifying fit's keypoints on ``side`` (0: query,
    1: train): as they are for an image matched as it is, else appended to ``features[k]`` (in
    place)."""
    index = found.fit.query if side == 0 else found.fit.train
    if found.views[side].identity:
        return np.asarray(index, np.int32)
    features[k], at = appended(features[k], found.features[side], index)
    return at


def _record(names: Sequence[str], plain: PairFit, search: ViewSearch[PairFit], seconds: float) -> ViewRetry:
    """The report's entry of one retried pair."""
    found = search.found
    return ViewRetry(
        images=(names[plain.i], names[plain.j]),
        verified=found is not None,
        step=found.step if found else None,
        views=(found.views[0].label(), found.views[1].label()) if found else None,
        tried=search.tried,
        plain_inliers=plain.inliers,
        inliers=found.fit.inliers if found else 0,
        confidence=round(found.fit.confidence if found else plain.confidence, 4),
        seconds=round(seconds, 3),
    )
