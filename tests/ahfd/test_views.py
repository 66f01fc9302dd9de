"""ahfd.views: affine views, keypoints mapped back, the MODS-style retry."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import skimage.data
from hypothesis import given, settings
from hypothesis import strategies as st

import ahfd
from ahfd.errors import InvalidParameterError
from ahfd.views import (
    BORDER_MARGIN,
    IDENTITY,
    VIEW_STEPS,
    View,
    ViewConfig,
    extract_view,
    map_back,
    match_views,
    synthesize,
    view_list,
    view_pairs,
)


def tilted(image: np.ndarray, tilt: float, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """``image`` seen under the affine ``diag(1/tilt, 1) R(phi)``, and that map as a 3x3 matrix."""
    h, w = image.shape[:2]
    a = math.radians(phi)
    lin = np.diag([1.0 / tilt, 1.0]) @ np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64) @ lin.T
    lo, hi = corners.min(0), corners.max(0)
    m = np.hstack([lin, -lo[:, None]])
    size = tuple(int(v) for v in np.ceil(hi - lo) + 1)
    return cv2.warpAffine(image, m, size, flags=cv2.INTER_LINEAR), np.vstack([m, [0.0, 0.0, 1.0]])


def corner_error(h_est: np.ndarray, h_true: np.ndarray, shape: tuple[int, int]) -> float:
    h, w = shape
    c = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64).reshape(-1, 1, 2)
    a = cv2.perspectiveTransform(c, h_est).reshape(-1, 2)
    b = cv2.perspectiveTransform(c, h_true).reshape(-1, 2)
    return float(np.linalg.norm(a - b, axis=1).mean())


def plausible(h: np.ndarray, size: tuple[int, int]) -> bool:
    """Image 1 in front of the camera and not folded (as :func:`pair.homography.plausible`)."""
    rows, cols = size
    c = np.array([[0, 0, 1], [cols - 1, 0, 1], [cols - 1, rows - 1, 1], [0, rows - 1, 1]], np.float64) @ h.T
    if np.any(c[:, 2] <= 0):
        return False
    xy = c[:, :2] / c[:, 2:]
    e = np.roll(xy, -1, 0) - xy
    f = np.roll(e, -1, 0)
    return bool(np.all(e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0] > 0))


def homography_verifier(size: tuple[int, int]):
    """A verifier as an application gives one: MAGSAC, Brown and Lowe's inlier test, plausibility."""

    def verify(fa: ahfd.Features, fb: ahfd.Features, m: ahfd.Matches):
        if len(m) < 4:
            return None, False
        p, q = m.points(fa, fb)
        h, mask = cv2.findHomography(p, q, cv2.USAC_MAGSAC, 3.0, maxIters=10000, confidence=0.999)
        if h is None:
            return None, False
        h = h / h[2, 2]
        return h, bool(mask.sum() > 8 + 0.3 * len(m)) and plausible(h, size)

    return verify


@pytest.fixture(scope="module")
def astronaut() -> np.ndarray:
    gray = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2GRAY)
    return cv2.resize(gray, None, fx=0.75, fy=0.75, interpolation=cv2.INTER_AREA)


# --- the config ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("tilts", ()),
        ("tilts", (1.0, 2.0)),
        ("tilts", (2.0, 1.5)),
        ("tilts", (2.0, 2.0)),
        ("tilts", ("2",)),
        ("tilts", (float("nan"),)),
        ("rotation_step", 0.0),
        ("rotation_step", 181.0),
        ("max_views", 0),
        ("max_views", True),
        ("max_pairs", 2.5),
        ("antialias", -0.1),
        ("steps", ("image1", "sideways")),
        ("steps", ()),
        ("steps", ("image1", "image1")),
    ],
)
def test_config_rejects_bad_values_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(InvalidParameterError, match=rf"^{field}="):
        ViewConfig(**{field: value})


def test_config_takes_lists_as_read_from_json() -> None:
    c = ViewConfig(tilts=[2.0, 4.0], steps=["image2"])  # type: ignore[arg-type]
    assert c.tilts == (2.0, 4.0) and c.steps == ("image2",)
    assert hash(c) == hash(ViewConfig(tilts=(2.0, 4.0), steps=("image2",)))


def test_default_steps_are_the_table() -> None:
    assert ViewConfig().steps == tuple(VIEW_STEPS)


# --- the views ----------------------------------------------------------------------------------


def test_view_list_samples_rotations_as_asift() -> None:
    views = view_list()
    # ASIFT: tilt t at rotations k * 72 / t below 180 deg: 4 + 5 + 8 + 10 views.
    assert len(views) == 27
    for t in ViewConfig().tilts:
        angles = np.array([v.angle for v in views if v.tilt == t])
        assert angles[0] == 0 and angles.max() < 180
        np.testing.assert_allclose(np.diff(angles), 72.0 / t, rtol=1e-9)
        assert angles.max() + 72.0 / t >= 180 - 1e-9
    assert IDENTITY not in views
    assert len(view_list(ViewConfig(max_views=7))) == 7


def test_view_pairs_order_one_side_then_both() -> None:
    views = view_list(ViewConfig(tilts=(2.0, 4.0)))
    one = list(view_pairs(VIEW_STEPS["image1"], views, 5))
    assert [b for _, b in one] == [IDENTITY] * len(views) and [a for a, _ in one] == list(views)
    two = list(view_pairs(VIEW_STEPS["image2"], views, 5))
    assert [a for a, _ in two] == [IDENTITY] * len(views)
    both = list(view_pairs(VIEW_STEPS["both"], views, 5))
    assert len(both) == 5 and all(a.tilt == b.tilt == 2.0 for a, b in both)


@settings(max_examples=100, deadline=None)
@given(
    tilt=st.floats(1.0, 8.0),
    angle=st.floats(0.0, 180.0),
    h=st.integers(16, 2000),
    w=st.integers(16, 2000),
    u=st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=1, max_size=20),
)
def test_map_back_inverts_the_view_affine(tilt: float, angle: float, h: int, w: int, u: list) -> None:
    view = View(tilt, angle)
    affine, (hv, wv) = view.affine((h, w))
    xy = np.array(u, np.float64) * [w - 1, h - 1]
    in_view = xy @ affine[:, :2].T + affine[:, 2]
    np.testing.assert_allclose(map_back(in_view, affine), xy, atol=1e-6 * max(h, w))
    # The whole image fits in the view, touching its left and top edges.
    assert in_view.min() >= -1e-6 * max(h, w)
    assert np.all(in_view.max(0) <= np.array([wv - 1, hv - 1]) + 1e-6 * max(h, w))


@pytest.mark.parametrize("view", [View(2.0, 0.0), View(2 * math.sqrt(2), 50.9), View(4.0, 126.0)])
def test_a_dot_lands_where_the_affine_sends_it(view: View) -> None:
    image = np.zeros((200, 300), np.float32)
    x0, y0 = 171.3, 88.6
    yy, xx = np.mgrid[:200, :300]
    image += np.exp(-((xx - x0) ** 2 + (yy - y0) ** 2) / (2 * 4.0**2)).astype(np.float32)
    out, mask, affine = synthesize(image, view)
    expected = affine @ [x0, y0, 1.0]
    weights = out.astype(np.float64) ** 2
    vy, vx = np.mgrid[: out.shape[0], : out.shape[1]]
    found = np.array([(weights * vx).sum(), (weights * vy).sum()]) / weights.sum()
    np.testing.assert_allclose(found, expected, atol=0.25)
    assert mask[round(expected[1]), round(expected[0])]


def test_border_distance_is_zero_outside_the_image_and_grows_inside(astronaut: np.ndarray) -> None:
    out, distance, affine = synthesize(astronaut, View(2.0, 36.0))
    assert out.dtype == np.uint8 and out.shape == distance.shape
    h, w = astronaut.shape
    rows, cols = np.indices(out.shape)
    pre = map_back(np.stack([cols.ravel(), rows.ravel()], 1).astype(np.float64), affine).reshape(
        *out.shape, 2
    )
    outside = (pre[..., 0] < -0.5) | (pre[..., 0] > w - 0.5) | (pre[..., 1] < -0.5) | (pre[..., 1] > h - 0.5)
    assert np.all(distance[outside] == 0)
    deep = distance >= 2 * BORDER_MARGIN
    assert deep.any() and not np.any(outside & deep)
    # A pixel far from the border has its whole neighbourhood from the image.
    ys, xs = np.nonzero(deep)
    for dy, dx in ((0, BORDER_MARGIN), (BORDER_MARGIN, 0), (0, -BORDER_MARGIN), (-BORDER_MARGIN, 0)):
        assert not np.any(outside[ys + int(dy), xs + int(dx)])


def test_a_flat_image_gives_no_keypoints_on_its_synthetic_border() -> None:
    flat = np.full((96, 128), 128, np.uint8)
    for view in view_list(ViewConfig(tilts=(2.0, 4.0))):
        assert len(extract_view(flat, view)) == 0, view


def test_extract_view_keeps_keypoints_inside_the_image(astronaut: np.ndarray) -> None:
    view = View(2 * math.sqrt(2), 50.9)
    f = extract_view(astronaut, view)
    h, w = astronaut.shape
    assert len(f) > 100 and f.image_size == (h, w)
    assert np.all((f.xy >= 0) & (f.xy <= [w - 1, h - 1]))
    assert f.xy.dtype == np.float32 and f.descriptors.shape[0] == len(f)
    plain = ahfd.extract(astronaut)
    assert extract_view(astronaut, IDENTITY, features=plain) is plain


def test_extract_view_keeps_to_the_mask(astronaut: np.ndarray) -> None:
    h, w = astronaut.shape
    mask = np.zeros((h, w), np.uint8)
    mask[:, : w // 2] = 1
    f = extract_view(astronaut, View(2.0, 36.0), mask=mask)
    assert len(f) > 20 and np.all(f.xy[:, 0] <= w // 2 + 1.0)
    with pytest.raises(ahfd.InvalidMaskError, match="the mask"):
        extract_view(astronaut, View(2.0, 36.0), mask=np.ones((3, 3), np.uint8))


# --- the retry ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("swap", "tilt"), [(False, 3.5), (True, 3.0)], ids=["image2-tilted", "image1-tilted"]
)
def test_views_recover_a_strong_tilt_the_plain_match_misses(
    astronaut: np.ndarray, swap: bool, tilt: float
) -> None:
    other, h_true = tilted(astronaut, tilt, 30.0)
    images = (other, astronaut) if swap else (astronaut, other)
    if swap:
        h_true = np.linalg.inv(h_true)
    features = (ahfd.extract(images[0]), ahfd.extract(images[1]))
    verify = homography_verifier(images[0].shape[:2])
    _, plain_ok = verify(*features, ahfd.match(*features))
    assert not plain_ok  # the tilt defeats the plain match
    search = match_views(images, features, verify)
    assert search.found is not None
    assert search.tried >= 1 and search.steps[-1] == search.found.step
    assert corner_error(search.found.fit, h_true, images[0].shape[:2]) < 5.0
    fa, fb = search.found.features
    assert fa.image_size == images[0].shape[:2] and fb.image_size == images[1].shape[:2]


def test_search_stops_at_the_first_verified_view(astronaut: np.ndarray) -> None:
    calls = []

    def verify(fa: ahfd.Features, fb: ahfd.Features, m: ahfd.Matches):
        calls.append(1)
        return len(calls), len(calls) == 3

    features = (ahfd.extract(astronaut), ahfd.extract(astronaut))
    config = ViewConfig(tilts=(2.0,), steps=("image1", "image2"))
    search = match_views((astronaut, astronaut), features, verify, config)
    assert search.found is not None and search.found.fit == 3 and search.tried == 3
    assert search.synthesized == (3, 0) and search.steps == ("image1",)
    assert search.found.views == (View(2.0, 72.0), IDENTITY)


def test_search_reports_when_nothing_verifies(astronaut: np.ndarray) -> None:
    features = (ahfd.extract(astronaut), ahfd.extract(astronaut))
    config = ViewConfig(tilts=(2.0,), max_views=2, max_pairs=3)
    search = match_views((astronaut, astronaut), features, lambda *_: (None, False), config)
    assert search.found is None and search.steps == ("image1", "image2", "both")
    assert search.tried == 2 + 2 + 3 and search.synthesized == (2, 2)


def test_the_callers_caches_make_each_view_once(astronaut: np.ndarray) -> None:
    features = (ahfd.extract(astronaut), ahfd.extract(astronaut))
    config = ViewConfig(tilts=(2.0,), max_views=2, max_pairs=3)
    caches: tuple[dict, dict] = ({}, {})
    first = match_views((astronaut, astronaut), features, lambda *_: (None, False), config, caches=caches)
    assert first.synthesized == (2, 2) and len(caches[0]) == len(caches[1]) == 3  # with IDENTITY
    made = {view: f for view, f in caches[0].items()}
    seen: list[int] = []

    def verify(fa: ahfd.Features, fb: ahfd.Features, m: ahfd.Matches):
        seen.append(len(fa))
        return None, False

    again = match_views((astronaut, astronaut), features, verify, config, caches=caches)
    assert again.synthesized == (0, 0) and again.tried == first.tried
    assert all(caches[0][view] is f for view, f in made.items())  # the same features, not made again


def test_views_too_small_for_the_filters_are_skipped(astronaut: np.ndarray) -> None:
    """A 48 px image tilted by 4 would be 12 px wide, below the detector's 16 px: that view is left
    out of the schedule instead of failing the whole match (found by the CLI's property suite)."""
    small = cv2.resize(astronaut, (48, 48), interpolation=cv2.INTER_AREA)
    features = (ahfd.extract(small), ahfd.extract(small))
    seen = []

    def verify(fa: ahfd.Features, fb: ahfd.Features, m: ahfd.Matches):
        seen.append(1)
        return None, False

    search = match_views((small, small), features, verify, ViewConfig(tilts=(2.0, 4.0)))
    assert search.found is None and len(seen) == search.tried > 0
    assert 0 < search.synthesized[0] < len(view_list(ViewConfig(tilts=(2.0, 4.0))))  # some left out
