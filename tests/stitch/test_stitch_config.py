"""The stitcher's configuration (:mod:`stitch.config`): validation messages, the choice tables the
CLI reads through ``OPTIONS``, and the choices in the docstring the CLI's help comes from."""

from __future__ import annotations

import dataclasses
import typing

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ahfd.errors import InvalidParameterError
from stitch import BLENDERS, COMPENSATORS, FINDERS, MODES, OPTIONS, SURFACES, StitchConfig
from stitch.pairs import ESTIMATORS

#: Each choice field and its table.
TABLES = {
    "mode": MODES,
    "warper": SURFACES,
    "estimator": ESTIMATORS,
    "exposure": COMPENSATORS,
    "seam_finder": FINDERS,
    "blender": BLENDERS,
}


def test_messages_name_the_flag_the_choices_and_the_closest() -> None:
    with pytest.raises(
        InvalidParameterError, match=r"--blender 'multibnd' is invalid: choose one of multiband, "
    ):
        StitchConfig(blender="multibnd")
    with pytest.raises(InvalidParameterError, match=r"\(did you mean multiband\?\)"):
        StitchConfig(blender="multibnd")
    with pytest.raises(InvalidParameterError, match=r"--seam-finder 'gc_colour' .*did you mean gc_color"):
        StitchConfig(seam_finder="gc_colour")
    with pytest.raises(
        InvalidParameterError, match=r"^--mode 'sphere' is invalid: choose one of panorama, scans$"
    ):
        StitchConfig(mode="sphere")
    with pytest.raises(InvalidParameterError, match=r"^--work-megapix 0 is invalid: use > 0"):
        StitchConfig(work_megapix=0)
    with pytest.raises(InvalidParameterError, match=r"^seam_megapix -1 is invalid"):  # no flag: the field
        StitchConfig(seam_megapix=-1)
    with pytest.raises(InvalidParameterError, match=r"--exposure 3 is invalid: choose one of gain_blocks"):
        StitchConfig(exposure=3)  # type: ignore[arg-type]


@given(st.text(max_size=12).filter(lambda s: s not in BLENDERS))
def test_any_other_blender_is_refused_with_the_flag(name: str) -> None:
    with pytest.raises(InvalidParameterError, match=r"^--blender "):
        StitchConfig(blender=name)


@pytest.mark.parametrize("field", list(TABLES))
def test_every_entry_of_every_table_is_accepted(field: str) -> None:
    for name in TABLES[field]:
        assert getattr(StitchConfig(**{field: name}), field) == name


def test_defaults_are_todays_stitcher() -> None:
    config = StitchConfig()
    assert (config.mode, config.surface, config.exposure, config.seam_finder, config.blender) == (
        "panorama",
        "spherical",
        "gain_blocks",
        "gc_color",
        "multiband",
    )
    assert config.replace(blender="feather").blender == "feather"
    with pytest.raises(InvalidParameterError, match="--blender"):
        config.replace(blender="x")


def test_options_are_fields_and_their_choices_the_tables() -> None:
    fields = {f.name for f in dataclasses.fields(StitchConfig)}
    assert set(OPTIONS) <= fields and {"blender", "exposure", "seam_finder", "warper", "mode"} <= set(OPTIONS)
    defaults = StitchConfig()
    for name, annotation in OPTIONS.items():
        members = (
            (annotation,) if typing.get_origin(annotation) is typing.Literal else typing.get_args(annotation)
        )
        literal = [a for a in members if typing.get_origin(a) is typing.Literal]
        if name in TABLES:
            assert len(literal) == 1 and typing.get_args(literal[0]) == tuple(TABLES[name])
        default = getattr(defaults, name)
        assert default is None or not literal or default in typing.get_args(literal[0])


def test_the_docstring_lists_every_choice() -> None:
    """The CLI's help and the API docs come from the ``Attributes`` section."""
    doc = StitchConfig.__doc__ or ""
    for field, table in TABLES.items():
        line = next(x for x in doc.splitlines() if x.strip().startswith(f"{field} : "))
        assert all(f'"{name}"' in line for name in table), field
    assert "%(" not in doc


@pytest.mark.parametrize("field", ["work_megapix", "compose_megapix", "seam_megapix", "blend_strength"])
def test_an_infinite_number_is_refused_naming_the_flag(field: str) -> None:
    # --work-megapix inf passed "> 0" and the stitch ran at full size, exit 0
    with pytest.raises(InvalidParameterError, match=r"inf is invalid: give a finite number"):
        StitchConfig(**{field: float("inf")})
