"""Property-based checks over the public API and the command line (issue 15, item 6).

Whatever the input, nothing but the project's own error family escapes, no traceback is
printed, no file is left but the declared outputs; and valid inputs in unusual forms
(non-contiguous, read-only, Fortran-ordered arrays; spaces and non-ASCII in paths) work as
their plain forms do. Bounded: a few dozen examples each, so the file runs in about a minute.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from typer.testing import CliRunner

import ahfd
import register
from ahfd.errors import AHFDError
from cli import app
from stitch import Stitcher, StitchError

QUIET = [HealthCheck.function_scoped_fixture]
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=QUIET)
DTYPES = st.sampled_from(
    ["bool", "int8", "uint8", "int16", "uint16", "int32", "float16", "float32", "float64"]
)
SHAPES = hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=40)
ANY_ARRAY = DTYPES.flatmap(lambda d: hnp.arrays(np.dtype(d), SHAPES))
CAMERA = cv2.resize(skimage.data.camera(), (128, 128), interpolation=cv2.INTER_AREA)


@SETTINGS
@given(ANY_ARRAY)
def test_extract_gives_features_or_one_of_our_errors(image: np.ndarray) -> None:
    try:
        features = ahfd.extract(image)
    except AHFDError:
        return
    assert len(features) >= 0 and np.isfinite(features.xy).all()


@SETTINGS
@given(ANY_ARRAY)
def test_the_stitcher_gives_a_panorama_or_a_stitch_error(image: np.ndarray) -> None:
    with pytest.raises(StitchError):  # one unusable image among two: never a panorama
        Stitcher().stitch([CAMERA, image])


@SETTINGS
@given(ANY_ARRAY)
def test_register_gives_a_registration_or_one_of_our_errors(image: np.ndarray) -> None:
    try:
        result = register.register(CAMERA, image)
    except AHFDError:
        return
    assert result.status in ("ok", "low_confidence", "failed") and np.isfinite(result.matrix).all()


FORMS = {
    "non-contiguous": lambda a: np.repeat(a, 2, axis=1)[:, ::2],
    "read-only": lambda a: _read_only(a),
    "Fortran-ordered": np.asfortranarray,
}


def _read_only(a: np.ndarray) -> np.ndarray:
    b = a.copy()
    b.flags.writeable = False
    return b


@pytest.mark.parametrize("form", list(FORMS))
def test_unusual_array_forms_give_what_the_plain_form_gives(form: str) -> None:
    plain = ahfd.extract(CAMERA)
    odd = FORMS[form](CAMERA)
    assert not odd.flags.c_contiguous or not odd.flags.writeable
    other = ahfd.extract(odd)
    assert len(other) == len(plain)
    np.testing.assert_allclose(other.xy, plain.xy, atol=1e-4)


NAMES = st.text(
    alphabet=st.characters(codec="utf-8", exclude_categories=("Cs", "Cc"), exclude_characters='/\\:*?"<>|.'),
    min_size=1,
    max_size=12,
).filter(lambda s: s.strip() == s and s not in (".", ".."))


@settings(max_examples=10, deadline=None, suppress_health_check=QUIET)
@given(NAMES)
def test_paths_with_spaces_and_non_ascii_work(tmp_path: Path, name: str) -> None:
    folder = tmp_path / f"{name} dir"
    folder.mkdir(exist_ok=True)
    image, out = folder / f"{name} é.png", folder / f"{name} ü.json"
    cv2.imwrite(str(tmp_path / "plain.png"), CAMERA)
    image.write_bytes((tmp_path / "plain.png").read_bytes())
    out.unlink(missing_ok=True)
    done = CliRunner().invoke(app, ["detect", str(image), "-o", str(out)])
    assert done.exit_code == 0, done.output
    assert out.is_file() and sorted(p.name for p in folder.iterdir()) == sorted([image.name, out.name])


@settings(max_examples=20, deadline=None, suppress_health_check=QUIET)
@given(st.binary(max_size=2000), st.sampled_from([".png", ".jpg", ".tif", ".csv", ".json"]))
def test_garbage_files_get_one_line_and_leave_nothing(tmp_path: Path, data: bytes, suffix: str) -> None:
    folder = tmp_path / "run"
    folder.mkdir(exist_ok=True)
    for old in folder.iterdir():
        old.unlink()
    bad = folder / f"input{suffix}"
    bad.write_bytes(data)
    cv2.imwrite(str(folder / "good.png"), CAMERA)
    for args in (
        ["detect", str(bad), "-o", str(folder / "k.json")],
        ["match", str(bad), str(folder / "good.png"), "-o", str(folder / "m.json")],
        ["register", str(folder / "good.png"), str(bad), "--report", str(folder / "r.json")],
        ["register-batch", str(bad), "-o", str(folder / "batch")],
        ["transform", "points", str(bad), str(bad), "-o", str(folder / f"out{suffix}")],
    ):
        done = CliRunner().invoke(app, args)
        assert done.exit_code in (1, 2), (args, done.output)
        assert "Traceback" not in done.output and done.output.count("ahfd: error:") == 1, (args, done.output)
        left = sorted(p.name for p in folder.iterdir())
        assert left == ["good.png", bad.name], (args, left)
