"""BenchConfig: validation with the field's name, normalisation of comma-separated strings, frozen."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from ahfd.errors import AHFDError
from bench.config import BenchConfig, split_names


def test_config_validates_and_normalises() -> None:
    c = BenchConfig(methods="ahfd, sift", manifest="x.json", sources=["camera"])  # type: ignore[arg-type]
    assert c.methods == ("ahfd", "sift") and c.manifest == Path("x.json") and c.sources == ("camera",)
    bad_fields: tuple[dict[str, Any], ...] = (
        {"workers": 0},
        {"ratio": 0.0},
        {"transforms": ("sv-99",)},
        {"protocols": ()},
        {"methods": ""},
        {"thresholds": (-1.0,)},
    )
    for bad in bad_fields:
        with pytest.raises(ValueError, match="BenchConfig") as caught:
            BenchConfig(**bad)
        assert isinstance(caught.value, AHFDError)
        assert next(iter(bad)) in str(caught.value)
    with pytest.raises(AttributeError):
        c.workers = 3  # type: ignore[misc]


def test_split_names_drops_blanks_and_spaces() -> None:
    assert split_names(" ahfd, sift,,orb ,") == ("ahfd", "sift", "orb")
    assert split_names("") == ()
