import numpy as np
import pytest

from ahfd.describe import (
    LEVELS,
    MSURF,
    SURF64,
    IntensityPyramid,
    binary_descriptors,
    level_of,
    orientations,
    surf_descriptors,
)

LAYOUTS = pytest.mark.parametrize("layout", [MSURF, SURF64], ids=["msurf", "surf64"])


def _circular_difference(a, b):
    d = np.mod(np.asarray(a, np.float64) - b, 360.0)
    return np.minimum(d, 360.0 - d)


@pytest.fixture(scope="module")
def ramps():
    y, x = np.mgrid[0:128, 0:128].astype(np.float32) / 254.0
    return {
        "+x": (x, 0.0),
        "+y": (y, 90.0),
        "-x": (0.5 - x, 180.0),
        "-y": (0.5 - y, 270.0),
        "x+y": (x + y, 45.0),
    }


KEYPOINTS_XY = np.array([[64, 64], [50, 70], [70.5, 60.2], [60, 55]], np.float32)
KEYPOINTS_SCALE = np.array([2.0, 3.0, 1.5, 4.0], np.float32)


def test_pyramid_level_k_is_downsampled_by_2_to_the_k_half():
    pyr = IntensityPyramid(np.zeros((100, 160), np.float32))
    assert pyr.level(0).shape == (100, 160)
    assert pyr.level(1).shape == (round(100 / 2**0.5), round(160 / 2**0.5))
    assert pyr.level(2).shape == (50, 80) and pyr.level(4).shape == (25, 40)


def test_pyramid_of_a_non_float32_image_has_float32_levels(noise_texture):
    as_float = IntensityPyramid(noise_texture).build()
    for image in ((noise_texture * 255).astype(np.uint8) / np.float64(255), noise_texture.astype(np.float64)):
        levels = IntensityPyramid(image).build()
        assert all(lv.dtype == np.float32 and lv.flags.c_contiguous for lv in levels)
    np.testing.assert_allclose(levels[3], as_float[3], atol=1e-6)


@pytest.mark.parametrize(("scale", "level"), [(1.0, 0), (2**0.5, 1), (2.0, 2), (4.0, 4), (0.3, 0), (1e6, 16)])
def test_level_of_picks_the_level_whose_pixel_is_s_wide(scale, level):
    assert level_of(np.array([scale], np.float32))[0] == level


def test_level_of_rounds_2_log2_s_exactly_next_to_every_boundary():
    # float32 scales within 4 ulps of each boundary s = 2 ** ((k + 0.5) / 2); float64 log2 is
    # far more precise than their distance to it, so it gives the exact answer.
    near = []
    for k in range(LEVELS - 1):
        s = np.float32(2.0 ** ((k + 0.5) / 2))
        for _ in range(4):
            s = np.nextafter(s, np.float32(0))
        for _ in range(9):
            near.append(s)
            s = np.nextafter(s, np.float32(np.inf))
    near = np.array(near, np.float32)
    expected = np.clip(np.rint(2.0 * np.log2(near.astype(np.float64))), 0, LEVELS - 1)
    np.testing.assert_array_equal(level_of(near), expected)


@pytest.mark.parametrize("name", ["+x", "+y", "-x", "-y", "x+y"])
def test_orientation_of_a_ramp_is_its_gradient_direction(ramps, name):
    image, expected = ramps[name]
    angle = orientations(IntensityPyramid(image), KEYPOINTS_XY, KEYPOINTS_SCALE)
    assert np.all(_circular_difference(angle, expected) < 0.5)


def test_orientation_is_below_360(ramps):
    angle = orientations(IntensityPyramid(ramps["+x"][0]), KEYPOINTS_XY, KEYPOINTS_SCALE)
    assert np.all((angle >= 0) & (angle < 360))


def test_orientation_of_no_keypoints_is_empty():
    angle = orientations(
        IntensityPyramid(np.zeros((32, 32), np.float32)), np.zeros((0, 2), np.float32), np.zeros(0)
    )
    assert angle.shape == (0,) and angle.dtype == np.float32


@LAYOUTS
def test_descriptor_of_a_ramp_along_the_orientation_has_only_dx(ramps, layout):
    d = surf_descriptors(IntensityPyramid(ramps["+x"][0]), KEYPOINTS_XY, KEYPOINTS_SCALE, np.zeros(4), layout)
    d = d.reshape(-1, 16, 4)  # per subregion: sum dx, sum dy, sum |dx|, sum |dy|
    np.testing.assert_allclose(d[..., 1], 0.0, atol=1e-5)
    np.testing.assert_allclose(d[..., 3], 0.0, atol=1e-5)
    np.testing.assert_allclose(d[..., 0], d[..., 2], atol=1e-5)
    assert np.all(d[..., 0] > 0)


@LAYOUTS
def test_descriptor_at_90_degrees_sees_the_ramp_along_minus_dy(ramps, layout):
    angle = np.full(4, 90.0, np.float32)
    d = surf_descriptors(IntensityPyramid(ramps["+x"][0]), KEYPOINTS_XY, KEYPOINTS_SCALE, angle, layout)
    d = d.reshape(-1, 16, 4)
    np.testing.assert_allclose(d[..., 0], 0.0, atol=1e-5)
    np.testing.assert_allclose(d[..., 1], -d[..., 3], atol=1e-5)
    assert np.all(d[..., 1] < 0)


@LAYOUTS
def test_descriptors_are_unit_length(noise_texture, rng, layout):
    xy = rng.uniform(20, 108, (50, 2)).astype(np.float32)
    scale = rng.uniform(1.2, 5.0, 50).astype(np.float32)
    d = surf_descriptors(IntensityPyramid(noise_texture), xy, scale, rng.uniform(0, 360, 50), layout)
    assert d.shape == (50, 64) and d.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)


def test_descriptor_of_a_flat_patch_is_zero_not_nan():
    flat = np.full((64, 64), 0.5, np.float32)
    d = surf_descriptors(IntensityPyramid(flat), np.float32([[32, 32]]), np.float32([2.0]), np.zeros(1))
    assert np.isfinite(d).all()
    np.testing.assert_allclose(d, 0.0, atol=1e-6)


def test_descriptors_of_no_keypoints_are_empty():
    d = surf_descriptors(
        IntensityPyramid(np.zeros((32, 32), np.float32)), np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    )
    assert d.shape == (0, 64) and d.dtype == np.float32


def test_batched_descriptors_do_not_depend_on_keypoint_order(noise_texture, rng):
    xy = rng.uniform(20, 108, (40, 2)).astype(np.float32)
    scale = rng.choice([1.0, 1.5, 2.0, 3.0, 4.5], 40).astype(np.float32)  # several pyramid levels
    angle = rng.uniform(0, 360, 40).astype(np.float32)
    pyr = IntensityPyramid(noise_texture)
    perm = rng.permutation(40)
    together = surf_descriptors(pyr, xy, scale, angle)
    np.testing.assert_allclose(
        surf_descriptors(pyr, xy[perm], scale[perm], angle[perm]), together[perm], atol=1e-6
    )
    np.testing.assert_allclose(orientations(pyr, xy[perm], scale[perm]), orientations(pyr, xy, scale)[perm])
    one = surf_descriptors(pyr, xy[7:8], scale[7:8], angle[7:8])
    np.testing.assert_allclose(one[0], together[7], atol=1e-6)


def _rot90_point(xy, width):
    """Where np.rot90 (counter-clockwise) moves pixel (x, y) of an image of the given width."""
    return np.stack([xy[:, 1], width - 1 - xy[:, 0]], axis=1)


def test_orientation_turns_with_the_image(noise_texture, rng):
    xy = rng.uniform(30, 98, (30, 2)).astype(np.float32)
    scale = rng.uniform(1.5, 3.0, 30).astype(np.float32)
    rotated = np.ascontiguousarray(np.rot90(noise_texture))
    before = orientations(IntensityPyramid(noise_texture), xy, scale)
    after = orientations(IntensityPyramid(rotated), _rot90_point(xy, 128), scale)
    # a direction (cos a, sin a) becomes (sin a, -cos a) under np.rot90: a -> a - 90
    assert np.median(_circular_difference(after, before - 90.0)) < 2.0


def test_descriptor_is_invariant_to_a_90_degree_rotation(noise_texture, rng):
    xy = rng.uniform(30, 98, (30, 2)).astype(np.float32)
    scale = rng.uniform(1.5, 3.0, 30).astype(np.float32)
    angle = rng.uniform(0, 360, 30).astype(np.float32)
    rotated = np.ascontiguousarray(np.rot90(noise_texture))
    before = surf_descriptors(IntensityPyramid(noise_texture), xy, scale, angle)
    after = surf_descriptors(IntensityPyramid(rotated), _rot90_point(xy, 128), scale, angle - 90.0)
    assert np.max(np.linalg.norm(after - before, axis=1)) < 0.05


def _keypoints(xy, scale, angle=0.0):
    """(xy, scale, angle) arrays as binary_descriptors takes them."""
    xy = np.asarray(xy, np.float32).reshape(-1, 2)
    return xy, np.asarray(scale, np.float32), np.full(len(xy), angle, np.float32)


@pytest.mark.parametrize("bits", [256, 512])
def test_binary_descriptors_have_the_requested_length(noise_texture, bits):
    u8 = np.rint(noise_texture * 255).astype(np.uint8)
    kept, d = binary_descriptors(u8, *_keypoints(KEYPOINTS_XY, KEYPOINTS_SCALE), bits)
    np.testing.assert_array_equal(kept, np.arange(4))
    assert d.shape == (4, bits // 8) and d.dtype == np.uint8


def test_binary_descriptors_are_per_keypoint_and_indexed(noise_texture):
    u8 = np.rint(noise_texture * 255).astype(np.uint8)
    xy = np.float32([[64, 64], [1, 1], [70, 50]])
    kept, d = binary_descriptors(u8, *_keypoints(xy, [2.0, 6.0, 2.0]))
    assert set(kept.tolist()) <= {0, 1, 2} and 2 in kept
    _, alone = binary_descriptors(u8, *_keypoints(xy[2:], [2.0]))
    np.testing.assert_array_equal(d[list(kept).index(2)], alone[0])


def test_binary_descriptors_of_no_keypoints_are_empty(noise_texture):
    kept, d = binary_descriptors(np.zeros((32, 32), np.uint8), *_keypoints(np.zeros((0, 2)), []))
    assert kept.shape == (0,) and d.shape == (0, 32) and d.dtype == np.uint8
