"""The kernels compiled ahead of time: the just-in-time kernels' results, without numba's start."""

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ahfd._kernels import compiled, corners, detect, hessian, match

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def aot():
    """The extension module (compiled now if it is not there yet), or a skip where it cannot be."""
    module = compiled._compiled_module()
    if module is None:
        failed = compiled.compiled_path().with_name(compiled.compiled_path().name + ".failed")
        reason = failed.read_text() if failed.exists() else "AHFD_KERNELS=jit"
        pytest.skip(f"no kernels compiled ahead of time here: {reason}")
    return module


def test_every_signature_is_exported(aot):
    for name, spec in compiled.KERNELS.items():
        for i in range(len(spec.signatures)):
            assert callable(getattr(aot, f"{name}_{i}")), f"{name}_{i}"


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_integral_and_hessian_equal_the_jit_kernels(aot, rng, dtype):
    image = rng.integers(0, np.iinfo(dtype).max, (47, 61), dtype=dtype)
    variant = 0 if dtype == np.uint8 else 1
    want = hessian.integral_u32(image, np.empty((48, 62), np.uint32))
    got = getattr(aot, f"integral_u32_{variant}")(image, np.empty((48, 62), np.uint32))
    np.testing.assert_array_equal(got, want)
    for variant, integral in enumerate([want, want.astype(np.float64)]):
        modular = integral.dtype == np.uint32
        a, b = np.empty((47, 61), np.float32), np.empty((47, 61), np.float32)
        hessian.hessian_layer(integral, 15, 1.0 / 225.0, modular, a)
        getattr(aot, f"hessian_layer_{variant}")(integral, 15, 1.0 / 225.0, modular, b)
        np.testing.assert_array_equal(a, b)


def test_harris_extrema_and_duplicates_equal_the_jit_kernels(aot, rng):
    image = rng.integers(0, 256, (40, 53), dtype=np.uint8)
    a, b = np.empty(image.shape, np.float32), np.empty(image.shape, np.float32)
    corners.harris_response(image, 0.04, a)
    aot.harris_response_0(image, 0.04, b)
    np.testing.assert_array_equal(a, b)
    layers = [rng.random((30, 40), dtype=np.float32) for _ in range(3)]
    args = (*layers, np.float32(0.5), 1, 2, 1.5, 15.0, 21.0)
    for want, got in zip(hessian.layer_extrema(*args), aot.layer_extrema_0(*args), strict=True):
        assert want.size > 0
        np.testing.assert_array_equal(got, want)
    xy = rng.random((300, 2), dtype=np.float32) * 50
    scale = rng.random(300, dtype=np.float32) * 4 + 1
    strength = rng.random(300, dtype=np.float32)
    band = np.floor(np.log2(scale)).astype(np.int64)
    want = detect.duplicate_losers(xy, scale, strength, 2.0, 1.5, band, 1)
    assert want.any()
    np.testing.assert_array_equal(aot.duplicate_losers_0(xy, scale, strength, 2.0, 1.5, band, 1), want)


def test_guided_matching_kernels_equal_the_jit_kernels(aot, rng):
    xy = (rng.random((400, 2)) * 100).astype(np.float64)
    queries = rng.random((300, 2)) * 120 - 10
    want = match.near_candidates(xy, queries, 9.0, 8)
    assert (want >= 0).any()
    np.testing.assert_array_equal(aot.near_candidates_0(xy, queries, 9.0, 8), want)
    query = rng.normal(size=(300, 64)).astype(np.float32)
    train = rng.normal(size=(400, 64)).astype(np.float32)
    for w, g in zip(
        match.best_candidate(query, train, want), aot.best_candidate_0(query, train, want), strict=True
    ):
        np.testing.assert_array_equal(g, w)


def test_a_call_off_the_signatures_runs_the_jit_kernel(aot, rng):
    image = rng.integers(0, 256, (30, 80), dtype=np.uint8)
    integral = compiled.kernel("integral_u32")
    strided = image[:, ::2]  # not C-contiguous: the compiled variant would misread it
    got = integral(strided, np.empty((31, 41), np.uint32))
    want = np.zeros((31, 41), np.int64)
    want[1:, 1:] = strided.astype(np.int64).cumsum(0).cumsum(1)
    np.testing.assert_array_equal(got, want)


def _fresh(script: str, **env: str) -> str:
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    environ = {**os.environ, "PYTHONPATH": path, **env}
    command = [sys.executable, "-c", script]
    run = subprocess.run(command, env=environ, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    return run.stdout.strip()


_EXTRACT = """
import sys
import numpy as np
import ahfd
rng = np.random.default_rng(3)
image = (rng.random((200, 240)) * 255).astype(np.uint8)
f = ahfd.extract(image)
print("numba" in sys.modules, len(f.xy), float(np.abs(f.descriptors).sum()), float(f.xy.sum()))
"""


def test_a_process_extracts_without_numba_and_as_with_it(aot):
    compiled_run = _fresh(_EXTRACT).split()
    jit_run = _fresh(_EXTRACT, AHFD_KERNELS="jit").split()
    assert compiled_run[0] == "False" and jit_run[0] == "True"
    assert compiled_run[1:] == jit_run[1:] and int(compiled_run[1]) > 0


def test_a_failed_build_is_not_retried_and_the_kernels_run_just_in_time(monkeypatch, tmp_path, caplog):
    from ahfd._kernels import build as build_module

    calls: list[Path] = []

    def no_compiler(path: Path, module: str, exports: object) -> Path:
        calls.append(path)
        raise RuntimeError("no C compiler")

    target = tmp_path / "kernels-test.so"
    monkeypatch.setattr(compiled, "compiled_path", lambda: target)
    monkeypatch.setattr(build_module, "build", no_compiler)
    monkeypatch.delenv("AHFD_KERNELS", raising=False)
    for _ in range(2):
        monkeypatch.setattr(compiled, "_module", [])
        monkeypatch.setattr(compiled, "_kernels", {})
        assert compiled.kernel("harris_response") is corners.harris_response
    assert calls == [target]
    assert [r.getMessage() for r in caplog.records if r.levelname == "WARNING"] == [
        "ahfd: compiling AHFD's kernels for this machine, once (about 20 s) ..."
    ]  # shown once, before the pause
    assert "no C compiler" in (tmp_path / "kernels-test.so.failed").read_text()


def test_an_explicit_retry_builds_after_a_failure(monkeypatch, tmp_path):
    from ahfd._kernels import build as build_module

    target = tmp_path / "kernels-test.so"
    failed = tmp_path / "kernels-test.so.failed"
    failed.write_text("RuntimeError: no C compiler\n")

    def builds(path: Path, module: str, exports: object) -> Path:
        path.write_bytes(b"built")
        return path

    monkeypatch.setattr(compiled, "compiled_path", lambda: target)
    monkeypatch.setattr(build_module, "build", builds)
    assert compiled.prepare() is None  # remembered: no second attempt by itself
    assert not target.exists()
    assert compiled.prepare(retry=True) == target
    assert target.read_bytes() == b"built"


def test_the_path_changes_with_the_kernel_table(monkeypatch):
    before = compiled.compiled_path()
    table = dict(compiled.KERNELS)
    table["harris_response"] = compiled.Kernel("corners", "void", (("u1[:, ::1]", "f4", "f4[:, ::1]"),))
    monkeypatch.setattr(compiled, "KERNELS", table)
    assert compiled.compiled_path() != before
    assert compiled.compiled_path().parent == before.parent


def test_compiled_kernels_release_the_gil(aot, rng):
    # Two threads of a GIL-holding kernel take as long as one after the other (measured 1.27x);
    # of a GIL-free one, about half (0.52x) on two cores. The best of five tries is compared: on a
    # shared virtual machine the second core is sometimes taken for seconds (once 0.96x in all
    # three of three tries, in a CI run on 2026-12-18; 0.5x in the five runs after it).
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: threads cannot overlap")
    image = rng.integers(0, 256, (1500, 2000), dtype=np.uint8)
    outs = [np.empty(image.shape, np.float32) for _ in range(2)]

    def run(out):
        for _ in range(8):
            aot.harris_response_0(image, 0.04, out)

    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        run(outs[0])
        run(outs[1])
        sequential = time.perf_counter() - start
        threads = [threading.Thread(target=run, args=(out,)) for out in outs]
        start = time.perf_counter()
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        best = min(best, (time.perf_counter() - start) / sequential)
    assert best < 0.85, f"two threads took {best:.2f}x the time of one after the other"
