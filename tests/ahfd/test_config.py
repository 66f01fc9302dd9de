import dataclasses

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ahfd import (
    AHFDConfig,
    DescribeConfig,
    DetectConfig,
    EntropyConfig,
    InvalidParameterError,
    MatchConfig,
    PreprocessConfig,
)
from ahfd.config import CONTRAST_METHODS, CORNER_METHODS, DESCRIPTORS, option_names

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
        # Values no image can reach: 1e300 overflowed float32 (a RuntimeWarning on stderr, no blobs),
        # sigma 1e308 exhausted the memory building its kernel, T_H above log2(bins) kept no block.
        ({"hessian_threshold": 1e300}, r"hessian_threshold=1e\+300 is invalid: use 0\.\.1"),
        ({"sigma": 1e308}, r"sigma=1e\+308 is invalid: use None or 0\.\.50 px"),
        ({"sigma": 50.5}, r"sigma=50\.5 is invalid"),
        (
            {"entropy_threshold": 5.01},
            r"entropy_threshold=5\.01 is invalid: use None \(adaptive\) or 0\.\.5 bits",
        ),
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


# Property tests: any valid options round-trip; any value at all either makes a valid
# config or raises InvalidParameterError, never another exception.


def _floats(lo=None, hi=None, **kw):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, **kw)


#: A strategy of valid values for every option (the test below checks none is missing).
VALID = {
    "sigma": st.none() | _floats(0, 10),
    "sigma_per_noise": _floats(0, 1e3),
    "sigma_range": st.tuples(_floats(0, 5), _floats(0, 5)).map(lambda t: (min(t), max(t))),
    "contrast": st.sampled_from(CONTRAST_METHODS),
    "clahe_clip": _floats(0, 100, exclude_min=True),
    "clahe_tiles": st.integers(1, 64),
    "block_size": st.integers(8, 512),
    "entropy_bins": st.integers(2, 256),
    "entropy_threshold": st.none() | _floats(0, 1),  # at most log2(entropy_bins), and bins >= 2
    "entropy_k": _floats(0, 10),
    "min_entropy": _floats(0, 8),
    "keypoints_per_block": _floats(0, 100, exclude_min=True),
    "max_keypoints": st.integers(1, 10**6),
    "block_budget_slack": _floats(1, 10),
    "corners": st.sampled_from(CORNER_METHODS),
    "blobs": st.booleans(),
    "octaves": st.integers(1, 8),
    "hessian_threshold": _floats(0, 1),
    "fast_threshold": st.integers(1, 254),
    "corner_levels": st.integers(1, 12),
    "corner_scale_factor": _floats(1, 4, exclude_min=True),
    "corner_scale": _floats(0, 10, exclude_min=True),
    "corner_share": _floats(0, 1),
    "dedupe_radius": _floats(0, 10),
    "dedupe_scale_ratio": _floats(1, 10),
    "descriptor": st.sampled_from(DESCRIPTORS),
    "upright": st.booleans(),
    "binary_bits": st.sampled_from((256, 512)),
}

#: Values of any type and range, valid ones included.
ANYTHING = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**12), 10**12),
    st.floats(),
    st.text(max_size=8),
    st.tuples(st.floats(), st.floats()),
    st.lists(st.floats(allow_nan=False), max_size=3),
    st.sampled_from(CONTRAST_METHODS + CORNER_METHODS + DESCRIPTORS),
)

PROPERTIES = settings(max_examples=150, deadline=None, database=None, derandomize=True)


def test_every_option_has_a_valid_strategy():
    assert set(VALID) == set(option_names())


@PROPERTIES
@given(st.fixed_dictionaries({}, optional=VALID))
def test_valid_options_round_trip(options):
    assume(options.get("blobs", True) or options.get("corners", "fast") != "none")
    config = AHFDConfig.from_options(**options)
    flat = config.options()
    assert {k: flat[k] for k in options} == options
    assert AHFDConfig.from_options(**flat) == config


@PROPERTIES
@given(st.dictionaries(st.sampled_from(sorted(VALID)), ANYTHING | st.one_of(*VALID.values()), max_size=4))
def test_any_values_give_a_config_or_invalid_parameter_error(options):
    try:
        config = AHFDConfig.from_options(**options)
    except InvalidParameterError:
        return
    assert AHFDConfig.from_options(**config.options()) == config


@PROPERTIES
@given(st.text(max_size=12), ANYTHING)
def test_unknown_options_raise_invalid_parameter_error(name, value):
    assume(name not in VALID)
    with pytest.raises(InvalidParameterError, match="unknown option"):
        AHFDConfig.from_options(**{name: value})


@st.composite
def _match_options(draw):
    ratio = draw(_floats(0, 1, exclude_min=True))
    return {
        "ratio": ratio,
        "adaptive_ratio": draw(st.booleans()),
        "min_matches": draw(st.integers(0, 10**6)),
        "max_ratio": draw(_floats(ratio, 1)),
        "mutual": draw(st.booleans()),
    }


@PROPERTIES
@given(_match_options())
def test_valid_match_options_round_trip(options):
    config = MatchConfig(**options)
    assert dataclasses.asdict(config) == options
    assert MatchConfig(**dataclasses.asdict(config)) == config


MATCH_FIELDS = [f.name for f in dataclasses.fields(MatchConfig)]


@PROPERTIES
@given(st.dictionaries(st.sampled_from(MATCH_FIELDS), ANYTHING, max_size=3))
def test_any_match_values_give_a_config_or_invalid_parameter_error(options):
    try:
        config = MatchConfig(**options)
    except InvalidParameterError:
        return
    assert MatchConfig(**dataclasses.asdict(config)) == config
