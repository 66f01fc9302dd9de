"""A feature whose extra is missing stops with one line naming the pip install."""

from __future__ import annotations

import importlib.util

import pytest

from infra import cluster, extras
from infra.errors import MissingExtraError
from infra.rerun_observer import RerunSink, open_observer


def _without(monkeypatch: pytest.MonkeyPatch, *modules: str) -> None:
    find = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name in modules else find(name, *a)
    )


@pytest.mark.parametrize("extra", sorted(extras.EXTRAS))
def test_an_installed_extra_passes(extra: str) -> None:
    extras.require(extra, "the feature")  # make test installs [all]


def test_a_missing_extra_names_the_feature_and_the_install(monkeypatch: pytest.MonkeyPatch) -> None:
    _without(monkeypatch, "matplotlib")
    with pytest.raises(MissingExtraError) as info:
        extras.require("bench", "ahfd bench")
    message = str(info.value)
    assert message == "ahfd bench needs matplotlib, which is not installed: pip install 'ahfd[bench]'"
    assert "\n" not in message and isinstance(info.value, ImportError)


def test_rerun_and_dask_check_their_extras_before_any_work(monkeypatch: pytest.MonkeyPatch) -> None:
    _without(monkeypatch, "rerun", "distributed")
    with pytest.raises(MissingExtraError, match=r"--rerun save needs rerun.*ahfd\[rerun\]"):
        open_observer(RerunSink("save", "out/x.rrd"))
    with pytest.raises(MissingExtraError, match=r"--workers 2 needs distributed.*ahfd\[batch\]"):
        cluster.open_client(workers=2, scheduler=None, tasks=4)
    assert cluster.open_client(workers=1, scheduler=None, tasks=4) == (None, None)  # in-process: no Dask
