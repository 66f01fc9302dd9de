import cv2
import numpy as np
import pytest

import ahfd
from ahfd import AHFDConfig, InvalidParameterError
from ahfd.config import DESCRIPTORS, DescribeConfig
from ahfd.descriptors import DESCRIPTOR_TABLE, Described, Descriptor, Keypoints

ENTRIES = pytest.mark.parametrize("name", list(DESCRIPTOR_TABLE))


def test_the_config_offers_the_names_of_the_table():
    assert DESCRIPTORS == tuple(DESCRIPTOR_TABLE) == ("surf", "binary")


@ENTRIES
def test_every_entry_gives_what_it_declares(name, camera):
    entry = DESCRIPTOR_TABLE[name]
    config = AHFDConfig.from_options(descriptor=name, max_keypoints=300)
    f = ahfd.extract(camera, config)
    assert len(f) > 50
    assert f.norm == entry.norm
    assert f.descriptors.dtype == entry.dtype
    assert f.descriptors.shape == (len(f), entry.length(config.describe))
    det = ahfd.AHFD(config)
    assert det.defaultNorm() == entry.norm and det.descriptorType() == entry.cv_type
    assert det.descriptorSize() == entry.length(config.describe)
    assert len(ahfd.match(f, f)) > 0.9 * len(f)  # each feature finds itself


@ENTRIES
def test_every_entry_describes_no_keypoints_as_an_empty_array(name):
    entry = DESCRIPTOR_TABLE[name]
    f = ahfd.extract(np.zeros((64, 64), np.uint8), AHFDConfig.from_options(descriptor=name))
    assert f.descriptors.shape == (0, entry.length(DescribeConfig(descriptor=name)))
    assert f.descriptors.dtype == entry.dtype


def test_binary_length_follows_binary_bits():
    entry = DESCRIPTOR_TABLE["binary"]
    assert [entry.length(DescribeConfig(binary_bits=b)) for b in (256, 512)] == [32, 64]


def test_an_unknown_descriptor_names_the_choices():
    with pytest.raises(InvalidParameterError, match=r"descriptor=.sift. is invalid.*surf, binary"):
        AHFDConfig.from_options(descriptor="sift")


# A descriptor added to the table is usable everywhere without other edits: the
# 3 x 3 intensities around each keypoint at steps of 2 s, matched with the L1 norm.
_OFFSETS = np.array([(dx, dy) for dy in (-2, 0, 2) for dx in (-2, 0, 2)], np.float32)


def _toy_describe(keypoints: Keypoints, options: object) -> Described:
    image = keypoints.pyramid.image
    h, w = image.shape
    at = keypoints.xy[:, None, :] + keypoints.scale[:, None, None] * _OFFSETS[None]
    col = np.clip(np.rint(at[..., 0]).astype(np.int64), 0, w - 1)
    row = np.clip(np.rint(at[..., 1]).astype(np.int64), 0, h - 1)
    desc = np.ascontiguousarray(image[row, col], np.float32).reshape(-1, _OFFSETS.shape[0])
    angle = np.zeros(keypoints.xy.shape[0], np.float32)
    return Described(angle, desc)


TOY = Descriptor(
    norm=cv2.NORM_L1,
    dtype=np.float32,
    length=lambda options: _OFFSETS.shape[0],
    describe=_toy_describe,
    summary="3 x 3 intensities (test only)",
)


@pytest.fixture
def toy(monkeypatch):
    monkeypatch.setitem(DESCRIPTOR_TABLE, "toy", TOY)
    return TOY


def test_a_new_table_entry_is_extracted_and_matched_with_its_norm(toy, camera):
    config = AHFDConfig.from_options(descriptor="toy", max_keypoints=400)
    shifted = np.ascontiguousarray(np.roll(camera, (7, 11), axis=(0, 1)))
    f1, f2 = ahfd.extract(camera, config), ahfd.extract(shifted, config)
    assert f1.norm == f2.norm == cv2.NORM_L1
    assert f1.descriptors.shape == (len(f1), 9) and f1.descriptors.dtype == np.float32
    m = ahfd.match(f1, f2)
    assert len(m) > 20
    p1, p2 = m.points(f1, f2)
    moved = np.linalg.norm(p2 - p1 - np.float32([11, 7]), axis=1) < 1.0
    assert moved.mean() > 0.5  # most ratio-test matches follow the shift
    det = ahfd.AHFD(descriptor="toy")
    assert (det.defaultNorm(), det.descriptorSize(), det.descriptorType()) == (cv2.NORM_L1, 9, cv2.CV_32F)
