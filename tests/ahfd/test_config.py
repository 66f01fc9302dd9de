import dataclasses

import numpy as np
import pytest

from ahfd import (
    AHFDConfig,
    DescribeConfig,
    DetectConfig,
    EntropyConfig,
    InvalidParameterError,
    MatchConfig,
    PreprocessConfig,
)
from ahfd.config import option_names

STAGES = (PreprocessConfig, EntropyConfig, DetectConfig, DescribeConfig)


def test_defaults_are_valid_and_match_the_paper():
    config = AHFDConfig()
    assert config.preprocess.contrast == "clahe"
    assert config.detect.corners == "fast" and config.detect.blobs
    assert config.describe.descriptor == "surf"
    assert MatchConfig().ratio == 0.75


def test_option_names_are_unique_across_stages():
    names = [f.name for stage in STAGES for f in dataclasses.fields(stage)]
    assert len(names) == len(set(names))
    assert set(option_names()) == set(names)


@pytest.mark.parametrize(
    ("option", "value", "stage"),
    [
        ("contrast", "equalize", "preprocess"),
        ("sigma", 1.5, "preprocess"),
        ("max_keypoints", 123, "entropy"),
        ("block_size", 16, "entropy"),
        ("corners", "harris", "detect"),
        ("octaves", 2, "detect"),
        ("descriptor", "binary", "describe"),
        ("upright", True, "describe"),
    ],
)
def test_from_options_routes_each_option_to_its_stage(option, value, stage):
    config = AHFDConfig.from_options(**{option: value})
    assert getattr(getattr(config, stage), option) == value
    others = {f.name for f in dataclasses.fields(AHFDConfig)} - {stage}
    assert all(getattr(config, o) == getattr(AHFDConfig(), o) for o in others)


def test_options_is_the_inverse_of_from_options():
    config = AHFDConfig.from_options(max_keypoints=77, corners="harris", descriptor="binary", sigma=0.5)
    assert AHFDConfig.from_options(**config.options()) == config


def test_unknown_option_suggests_the_close_name():
    with pytest.raises(InvalidParameterError, match=r"'max_keypoint' \(did you mean max_keypoints\?\)"):
        AHFDConfig.from_options(max_keypoint=10)


def test_unknown_option_without_close_name_lists_the_known_options():
    with pytest.raises(InvalidParameterError, match=r"unknown option 'zzz'; known options: .*max_keypoints"):
        AHFDConfig.from_options(zzz=1)


def test_every_unknown_option_is_reported():
    with pytest.raises(InvalidParameterError, match=r"'descripter'.*descriptor.*'octave'.*octaves"):
        AHFDConfig.from_options(descripter="binary", octave=2)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"sigma": -1.0}, r"sigma=-1\.0 is invalid"),
        ({"sigma_per_noise": -1.0}, r"sigma_per_noise=-1\.0 is invalid"),
        ({"sigma_range": (2.0, 1.0)}, r"sigma_range=\(2\.0, 1\.0\) is invalid"),
        ({"sigma_range": (-1.0, 1.0)}, "sigma_range=.* is invalid"),
        ({"contrast": "gamma"}, "contrast='gamma' is invalid: choose one of clahe, equalize, none"),
        ({"clahe_clip": 0.0}, "clahe_clip=0.0 is invalid"),
        ({"clahe_tiles": 0}, "clahe_tiles=0 is invalid"),
        ({"block_size": 4}, "block_size=4 is invalid: use >= 8 px"),
        ({"entropy_bins": 1}, "entropy_bins=1 is invalid"),
        ({"entropy_bins": 257}, "entropy_bins=257 is invalid"),
        ({"entropy_threshold": -0.1}, r"entropy_threshold=-0\.1 is invalid"),
        ({"entropy_k": -1.0}, "entropy_k=-1.0 is invalid"),
        ({"min_entropy": -1.0}, "min_entropy=-1.0 is invalid"),
        ({"max_keypoints": 0}, "max_keypoints=0 is invalid: use >= 1"),
        ({"block_budget_slack": 0.5}, "block_budget_slack=0.5 is invalid"),
        ({"corners": "sift"}, "corners='sift' is invalid: choose one of fast, harris, none"),
        ({"octaves": 0}, "octaves=0 is invalid"),
        ({"octaves": 9}, "octaves=9 is invalid"),
        ({"hessian_threshold": -1e-5}, "hessian_threshold=.* is invalid"),
        ({"hessian_threshold": float("nan")}, "hessian_threshold=nan is invalid"),
        ({"fast_threshold": 0}, "fast_threshold=0 is invalid"),
        ({"fast_threshold": 255}, "fast_threshold=255 is invalid"),
        ({"corner_levels": 0}, "corner_levels=0 is invalid"),
        ({"corner_scale_factor": 1.0}, "corner_scale_factor=1.0 is invalid"),
        ({"corner_scale": 0.0}, "corner_scale=0.0 is invalid"),
        ({"corner_share": 1.5}, "corner_share=1.5 is invalid"),
        ({"dedupe_radius": -1.0}, "dedupe_radius=-1.0 is invalid"),
        ({"dedupe_scale_ratio": 0.9}, "dedupe_scale_ratio=0.9 is invalid"),
        ({"corners": "none", "blobs": False}, "blobs=False is invalid: with corners='none'"),
        ({"descriptor": "orb"}, "descriptor='orb' is invalid: choose one of surf, binary"),
        ({"binary_bits": 128}, "binary_bits=128 is invalid: use 256 or 512"),
    ],
)
def test_invalid_values_raise_and_name_the_field(options, message):
    with pytest.raises(InvalidParameterError, match=message):
        AHFDConfig.from_options(**options)


def test_keypoints_per_block_must_be_positive():
    if "keypoints_per_block" not in option_names():
        pytest.skip("this version has no keypoints_per_block option")
    with pytest.raises(InvalidParameterError, match="keypoints_per_block=0 is invalid"):
        AHFDConfig.from_options(keypoints_per_block=0)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"ratio": 0.0}, "ratio=0.0 is invalid"),
        ({"ratio": 1.5}, "ratio=1.5 is invalid"),
        ({"ratio": float("nan")}, "ratio=nan is invalid"),
        ({"min_matches": -1}, "min_matches=-1 is invalid"),
        ({"max_ratio": 0.5}, "max_ratio=0.5 is invalid: the adaptive ceiling must lie between ratio"),
        ({"max_ratio": 1.2}, "max_ratio=1.2 is invalid"),
    ],
)
def test_invalid_match_config_raises_and_names_the_field(options, message):
    with pytest.raises(InvalidParameterError, match=message):
        MatchConfig(**options)


def test_configs_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        AHFDConfig().entropy.max_keypoints = 5


def test_numpy_integers_are_accepted():
    config = AHFDConfig.from_options(max_keypoints=np.int64(50), block_size=np.int32(16))
    assert config.entropy.max_keypoints == 50


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"octaves": 2.0}, "octaves=2.0 is invalid: expected int, got float"),
        ({"block_size": 32.0}, "block_size=32.0 is invalid: expected int"),
        ({"entropy_bins": 32.0}, "entropy_bins=32.0 is invalid: expected int"),
        ({"fast_threshold": 15.0}, "fast_threshold=15.0 is invalid: expected int"),
        ({"clahe_tiles": 4.0}, "clahe_tiles=4.0 is invalid: expected int"),
        ({"max_keypoints": True}, "max_keypoints=True is invalid: expected int, got bool"),
        ({"block_size": "32"}, "block_size='32' is invalid: expected int, got str"),
        ({"blobs": "yes"}, "blobs='yes' is invalid: expected bool"),
        ({"contrast": 1}, "contrast=1 is invalid"),
        ({"hessian_threshold": "0.1"}, "hessian_threshold='0.1' is invalid"),
        ({"sigma_range": 2.0}, "sigma_range=2.0 is invalid"),
        ({"corner_scale": float("inf")}, "corner_scale=inf is invalid"),
    ],
)
def test_values_of_the_wrong_type_are_rejected(options, message):
    # before the fix these escaped as bare TypeErrors (or crashed extract later)
    with pytest.raises(InvalidParameterError, match=message):
        AHFDConfig.from_options(**options)


def test_match_config_rejects_a_string_ratio():
    with pytest.raises(InvalidParameterError, match=r"ratio='0\.7' is invalid"):
        MatchConfig(ratio="0.7")


def test_numpy_booleans_are_accepted_like_numpy_integers():
    assert AHFDConfig.from_options(blobs=np.True_, upright=np.False_).detect.blobs
