"""The embedded samples: reproducible from skimage.data, and their ground truth is exact."""

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import pytest

SAMPLES = Path(__file__).resolve().parents[2] / "samples"


def _make_samples() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_samples", SAMPLES / "make_samples.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


make_samples = _make_samples()


def _gray(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert image is not None and image.dtype == np.uint8 and image.ndim == 2, path
    return image


def _files() -> list[Path]:
    return sorted(p for p in SAMPLES.rglob("*") if p.is_file() and p.suffix in (".png", ".json"))


def test_samples_are_small() -> None:
    files = _files()
    assert {p.relative_to(SAMPLES).as_posix() for p in files} >= {
        "pair/image1.png",
        "pair/image2.png",
        "pair/H_1to2.json",
        "panorama/truth.json",
        "panorama/panorama_1.png",
    }
    assert sum(p.stat().st_size for p in files) < 600_000
    for p in files:
        if p.suffix == ".png":
            assert max(_gray(p).shape) <= 512


def _assert_close(fresh: object, committed: object, where: str = "") -> None:
    """Equal JSON trees, floats within 1e-9 relative: other CPUs round the last bit differently."""
    if isinstance(committed, dict):
        assert isinstance(fresh, dict) and fresh.keys() == committed.keys(), where
        for key in committed:
            _assert_close(fresh[key], committed[key], f"{where}/{key}")
    elif isinstance(committed, list):
        assert isinstance(fresh, list) and len(fresh) == len(committed), where
        for i, (a, b) in enumerate(zip(fresh, committed, strict=True)):
            _assert_close(a, b, f"{where}[{i}]")
    elif isinstance(committed, float):
        assert fresh == pytest.approx(committed, rel=1e-9, abs=1e-12), where
    else:
        assert fresh == committed, where


def test_regenerating_gives_the_same_samples(tmp_path: Path) -> None:
    make_samples.main(["--out", str(tmp_path)])
    for committed in _files():
        fresh = tmp_path / committed.relative_to(SAMPLES)
        if committed.suffix == ".json":
            _assert_close(json.loads(fresh.read_text()), json.loads(committed.read_text()), committed.name)
        else:  # other OpenCV/zlib builds may encode differently; the pixels must agree
            diff = np.abs(_gray(fresh).astype(int) - _gray(committed).astype(int))
            assert diff.max() <= 2 and diff.mean() < 0.05, committed


def _residual(expected: np.ndarray, actual: np.ndarray, valid: np.ndarray) -> float:
    return float(np.std((actual.astype(np.float64) - expected)[valid]))


def test_pair_homography_is_exact() -> None:
    truth = json.loads((SAMPLES / "pair" / "H_1to2.json").read_text())
    h = np.array(truth["H_1to2"])
    assert h[2, 2] == 1.0
    image1, image2 = _gray(SAMPLES / "pair" / "image1.png"), _gray(SAMPLES / "pair" / "image2.png")
    t = truth["transform"]
    size = (image2.shape[1], image2.shape[0])
    warped = make_samples.warp(image1, h, size)
    inside = make_samples.warp(np.ones_like(image1), h, size) > 0.999
    expected = 255.0 * t["gain"] * np.power(np.clip(warped, 0, 255) / 255.0, t["gamma"])
    valid = inside & (expected < 250)
    assert valid.mean() > 0.5
    # Only the added noise (plus rounding) is left when H is the true warp.
    assert _residual(expected, image2, valid) < t["noise_sigma"] + 0.5
    shifted = np.roll(expected, 1, axis=1)  # one pixel off is far worse
    assert _residual(shifted, image2, valid) > 3 * t["noise_sigma"]


@pytest.mark.parametrize("index", [0, 1, 2])
def test_panorama_homographies_map_into_the_source(index: int) -> None:
    truth = json.loads((SAMPLES / "panorama" / "truth.json").read_text())
    entry = truth["images"][index]
    source = make_samples.source_gray(truth["source"].split("(")[0].removeprefix("skimage.data."))
    assert [source.shape[1], source.shape[0]] == truth["source_size"]
    crop = _gray(SAMPLES / "panorama" / entry["image"])
    h_to_source = np.array(entry["H_to_source"])
    expected = make_samples.warp(source, np.linalg.inv(h_to_source), (crop.shape[1], crop.shape[0]))
    expected = entry["gain"] * expected
    valid = expected < 250
    assert _residual(expected, crop, valid) < truth["noise_sigma"] + 0.5
