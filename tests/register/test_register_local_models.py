"""register.local_models: the table of local models is the package's modules."""

import sys
import textwrap

import pytest

from ahfd.errors import InvalidParameterError
from register import RegisterConfig
from register.config import OPTIONS
from register.local_models import LOCAL_MODELS, discover
from register.local_models.tps import ThinPlateSpline


def test_the_table_holds_the_spline_under_its_kind():
    assert {"thin_plate_spline": ThinPlateSpline} == LOCAL_MODELS or LOCAL_MODELS[
        "thin_plate_spline"
    ] is ThinPlateSpline
    assert all(model.kind == kind for kind, model in LOCAL_MODELS.items())


def _package(tmp_path, name, modules):
    root = tmp_path / name
    root.mkdir()
    (root / "__init__.py").write_text("")
    for module, source in modules.items():
        (root / f"{module}.py").write_text(textwrap.dedent(source))
    return root


_TOY = """
class Toy:
    kind = "{kind}"
MODEL = Toy
"""


def test_a_new_module_is_a_new_entry_and_helpers_are_skipped(tmp_path, monkeypatch):
    root = _package(
        tmp_path,
        "toy_models_a",
        {"b_toy": _TOY.format(kind="toy"), "a_other": _TOY.format(kind="other"), "helper": "X = 1\n"},
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    found = discover("toy_models_a", [str(root)])
    assert list(found) == ["other", "toy"]  # by module name
    assert found["toy"].kind == "toy"
    sys.modules.pop("toy_models_a", None)


def test_two_models_of_one_kind_are_an_error(tmp_path, monkeypatch):
    root = _package(
        tmp_path, "toy_models_b", {"one": _TOY.format(kind="same"), "two": _TOY.format(kind="same")}
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ImportError, match=r"toy_models_b\.two: a local model of kind 'same' exists already"):
        discover("toy_models_b", [str(root)])


def test_the_config_and_the_command_line_offer_the_table():
    assert OPTIONS["local_model"].__args__ == tuple(LOCAL_MODELS)
    for kind in LOCAL_MODELS:
        assert RegisterConfig(local_model=kind).local_model == kind
    with pytest.raises(InvalidParameterError, match=r"local_model='bspline' is invalid: choose one of"):
        RegisterConfig(local_model="bspline")
