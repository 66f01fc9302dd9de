"""infra.io: reading image files as OpenCV shows them, with errors that name the file."""

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from ahfd.errors import InvalidImageError
from infra.io import read_image


def _exif(orientation: int) -> np.ndarray:
    """A little-endian TIFF block with one IFD entry: Orientation (SHORT)."""
    block = b"II" + struct.pack("<HI", 42, 8) + struct.pack("<HHHIHHI", 1, 0x0112, 3, 1, orientation, 0, 0)
    return np.frombuffer(block, np.uint8)


@pytest.mark.parametrize("suffix", [".jpg", ".png"])
@pytest.mark.parametrize("orientation", range(1, 9))
def test_read_image_applies_exif_orientation_like_opencv(
    tmp_path: Path, suffix: str, orientation: int
) -> None:
    rng = np.random.default_rng(orientation)
    image = rng.integers(0, 256, (24, 40, 3), dtype=np.uint8)
    ok, buf = cv2.imencodeWithMetadata(suffix, image, [cv2.IMAGE_METADATA_EXIF], [_exif(orientation)])
    assert ok
    path = tmp_path / f"o{orientation}{suffix}"
    path.write_bytes(buf.tobytes())
    np.testing.assert_array_equal(read_image(path), cv2.imread(str(path), cv2.IMREAD_COLOR))


def test_read_image_keeps_depth_and_alpha(tmp_path: Path) -> None:
    deep = np.arange(32 * 48, dtype=np.uint16).reshape(32, 48) * 40
    bgra = np.dstack([np.full((32, 48), v, np.uint8) for v in (10, 20, 30, 128)])
    for name, image in (("deep.png", deep), ("alpha.png", bgra)):
        cv2.imwrite(str(tmp_path / name), image)
        loaded = read_image(tmp_path / name)
        assert loaded.dtype == image.dtype and loaded.shape == image.shape
        np.testing.assert_array_equal(loaded, image)


def test_missing_empty_and_undecodable_files_name_the_file(tmp_path: Path) -> None:
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    cases = {
        tmp_path / "missing.png": "no such file",
        empty: "empty",
        text: "not an image OpenCV can decode",
        tmp_path: "is a folder",
    }
    for path, words in cases.items():
        with pytest.raises(InvalidImageError, match=words) as err:
            read_image(path)
        assert str(path) in str(err.value)


def test_accepts_a_string_path(tmp_path: Path) -> None:
    image = np.full((20, 30), 7, np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), image)
    np.testing.assert_array_equal(read_image(str(tmp_path / "a.png")), image)


def test_a_name_too_long_for_the_file_system_is_named_not_a_traceback(tmp_path: Path) -> None:
    path = tmp_path / ("y" * 300 + ".png")  # Path.exists() raised "File name too long"
    with pytest.raises(InvalidImageError, match=r"yyyy\.png: cannot be read \(File name too long\)"):
        read_image(path)


def test_a_truncated_png_is_said_once_by_our_error_not_by_opencvs_log_too(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "cut.png"
    path.write_bytes(cv2.imencode(".png", np.zeros((32, 32), np.uint8))[1].tobytes()[:40])
    with pytest.raises(InvalidImageError, match=r"cut\.png: not an image OpenCV can decode"):
        read_image(path)
    assert "WARN" not in capfd.readouterr().err  # was "[ WARN:0@...] ... PNG input buffer is incomplete"


def test_opencv_quiet_on_two_threads_restores_the_level_of_before() -> None:
    import threading

    from infra.io import opencv_quiet

    before = cv2.utils.logging.getLogLevel()
    first_in, second_in, first_out = threading.Event(), threading.Event(), threading.Event()

    def first() -> None:
        with opencv_quiet():
            first_in.set()
            second_in.wait(5)
        first_out.set()

    def second() -> None:
        first_in.wait(5)
        with opencv_quiet():  # entered while the first is quiet: it saved ERROR as its "before"
            second_in.set()
            first_out.wait(5)

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert cv2.utils.logging.getLogLevel() == before  # the second restored ERROR for good
