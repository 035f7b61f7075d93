"""Frame source: image folders and video files, streaming, sub-ranges, bad input."""
import cv2
import numpy as np
import pytest

from keypose.engine import EngineError
from keypose.engine.frames import open_frames


def _frame(i, size=(48, 32)):
    """A frame whose grey level encodes its index (robust to lossy video codecs)."""
    w, h = size
    return np.full((h, w, 3), 20 + 20 * i, np.uint8)


def _level(image):
    return (float(image.mean()) - 20) / 20


@pytest.fixture
def folder(tmp_path):
    # Names sort differently as text and as numbers: 10 must come after 9.  (Numbered
    # without a gap: a gap is refused, test_a_gap_in_the_numbering_is_refused.)
    for i in (8, 9, 10, 11, 12):
        cv2.imwrite(str(tmp_path / f"img_{i}.png"), _frame(i - 8))
    (tmp_path / "notes.txt").write_text("not an image")
    return tmp_path


def test_folder_sorted_by_number_and_streamed(folder):
    src = open_frames(folder)
    assert len(src) == 5 and src.size == (48, 32) and src.fps == 30.0
    seen = [(i, _level(img)) for i, img in src]
    assert [i for i, _ in seen] == [0, 1, 2, 3, 4]
    assert np.allclose([lv for _, lv in seen], [0, 1, 2, 3, 4])
    image = src.read(3)
    assert image.shape == (32, 48, 3) and image.dtype == np.uint8


def test_folder_fps_override_and_subrange(folder):
    src = open_frames(folder, frames=(1, 4), fps=25)
    assert len(src) == 3 and src.fps == 25.0 and src.start == 1
    assert np.allclose([_level(img) for _, img in src], [1, 2, 3])
    with pytest.raises(IndexError):
        src.read(3)


def test_undecodable_or_mismatched_frame_is_none(folder):
    (folder / "img_10.png").write_bytes(b"not a png at all")
    cv2.imwrite(str(folder / "img_11.png"), np.zeros((10, 10, 3), np.uint8))  # wrong size
    src = open_frames(folder)
    images = dict(src)
    assert images[2] is None and images[3] is None
    assert images[0] is not None and images[4] is not None


@pytest.mark.parametrize("numbers, message", [
    ((0, 1, 2, 3, 5, 6), r"skip from f_0003\.png to f_0005\.png \(number 4 missing; 1 gap"),
    (tuple(range(40)) + tuple(range(50, 60)) + (70,),
     r"skip from f_0039\.png to f_0050\.png \(numbers 40\.\.49 missing; 2 gap"),
])
def test_a_gap_in_the_numbering_is_refused(tmp_path, numbers, message):
    # Renumbering would make file 50 frame 40: annotations and truth would no longer line up.
    for n in numbers:
        cv2.imwrite(str(tmp_path / f"f_{n:04d}.png"), _frame(n % 10))
    with pytest.raises(EngineError, match=message):
        open_frames(tmp_path)
    before = numbers.index(min(n for n in numbers if n + 1 not in numbers)) + 1
    for n in numbers[before:]:
        (tmp_path / f"f_{n:04d}.png").unlink()     # the frames before the first gap: accepted
    src = open_frames(tmp_path)
    assert len(src) == src.total == before


def test_a_folder_may_start_at_any_number(tmp_path):
    for n in (1, 2, 3):                              # Blender renders from 0001
        cv2.imwrite(str(tmp_path / f"{n:04d}.png"), _frame(n))
    src = open_frames(tmp_path)
    assert len(src) == 3 and np.allclose([_level(img) for _, img in src], [1, 2, 3])


def test_grey_and_alpha_images_become_bgr(tmp_path):
    cv2.imwrite(str(tmp_path / "0.png"), np.full((8, 8), 100, np.uint8))
    cv2.imwrite(str(tmp_path / "1.png"), np.full((8, 8, 4), 100, np.uint8))
    src = open_frames(tmp_path)
    assert all(img.shape == (8, 8, 3) for _, img in src)


def test_bad_paths_name_the_path(tmp_path):
    with pytest.raises(EngineError, match="nowhere"):
        open_frames(tmp_path / "nowhere.mp4")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(EngineError, match="empty"):
        open_frames(empty)
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(EngineError, match="junk.mp4"):
        open_frames(junk)
    one = tmp_path / "one"
    one.mkdir()
    cv2.imwrite(str(one / "0.png"), _frame(0))
    with pytest.raises(EngineError, match="range"):
        open_frames(one, frames=(3, 5))


@pytest.fixture
def video(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 24.0, (48, 32))
    assert writer.isOpened()
    for i in range(10):
        writer.write(_frame(i))
    writer.release()
    return path


def test_video_sequential_and_random_access(video):
    src = open_frames(video)
    assert len(src) == 10 and src.size == (48, 32) and src.fps == pytest.approx(24.0)
    levels = [_level(img) for _, img in src]
    assert np.allclose(levels, np.arange(10), atol=0.2)
    # Out of order: a seek backwards and forwards must still give the right frames.
    assert _level(src.read(7)) == pytest.approx(7, abs=0.2)
    assert _level(src.read(2)) == pytest.approx(2, abs=0.2)
    assert _level(src.read(3)) == pytest.approx(3, abs=0.2)
    src.close()


def test_video_subrange(video):
    with open_frames(video, frames=(4, 100), fps=50) as src:
        assert len(src) == 6 and src.fps == 50.0
        assert np.allclose([_level(img) for _, img in src], np.arange(4, 10), atol=0.2)
