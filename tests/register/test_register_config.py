"""The configuration's command-line options: types and choices from the tables, help from the docs."""

from __future__ import annotations

import dataclasses
import inspect
import re
import typing

import pytest

from register.config import LOCAL_MODES, MODALITIES, OPTIONS, REFINEMENTS, RegisterConfig
from register.models import MODELS
from register.represent import BY_MODALITY


def _attribute_help(cls: type) -> dict[str, str]:
    """``{field: description}`` of a numpydoc "Attributes" section."""
    section = (inspect.getdoc(cls) or "").partition("Attributes\n----------\n")[2]
    helps: dict[str, str] = {}
    names: list[str] = []
    for line in section.splitlines():
        if line and not line[0].isspace():
            names = [n.strip() for n in line.partition(" :")[0].split(",")]
        elif line.strip():
            for n in names:
                helps[n] = f"{helps.get(n, '')} {line.strip()}".strip()
    return helps


def test_the_choices_come_from_the_tables():
    assert typing.get_args(OPTIONS["model"]) == ("auto", *MODELS)
    assert typing.get_args(OPTIONS["modality"]) == MODALITIES == tuple(BY_MODALITY)
    assert typing.get_args(OPTIONS["refine"]) == REFINEMENTS
    assert typing.get_args(OPTIONS["local"]) == LOCAL_MODES


def test_every_option_is_a_field_with_a_default_among_its_choices_and_a_help():
    defaults = RegisterConfig()
    fields = {f.name for f in dataclasses.fields(RegisterConfig)}
    helps = _attribute_help(RegisterConfig)
    for name, kind in OPTIONS.items():
        assert name in fields and helps.get(name), name
        if typing.get_origin(kind) is typing.Literal:
            assert getattr(defaults, name) in typing.get_args(kind), name


def test_the_model_help_does_not_repeat_the_table():
    """A new model is an entry of the table: the help names none, the choices list them all."""
    first = re.split(r"[;.] ", _attribute_help(RegisterConfig)["model"])[0]
    assert not [m for m in MODELS if m in first]


def test_a_model_outside_the_table_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match="choose auto or one of translation, rigid"):
        RegisterConfig(model="quadratic")


@pytest.mark.parametrize("seed", [-1, 2**31, 10**26])
def test_a_seed_the_estimators_cannot_take_is_refused(seed: int) -> None:
    # -1 ended in NumPy's "expected non-negative integer", 2**32 in OpenCV's "won't fit into a
    # C int", both with a traceback after the images were read
    with pytest.raises(ValueError, match=r"seed=.* is invalid: give a whole number from 0 to 2147483647"):
        RegisterConfig(seed=seed)


def test_the_largest_seed_is_taken() -> None:
    assert RegisterConfig(seed=2**31 - 1).seed == 2**31 - 1
