"""The analysis cache is keyed on content: a changed frame invalidates it, a moved or touched video does not."""
import os
import shutil

import cv2
import numpy as np

from keypose.engine.analyse import analyse
from keypose.engine.cachekey import content_key
from keypose.engine.frames import open_frames

from tests.engine.test_analyse import POSES, SETUP, Labels, draw, still_localisation


def _folder(path, n=len(POSES)):
    path.mkdir()
    for i, up in enumerate(POSES[:n]):
        cv2.imwrite(str(path / f"{i:05d}.png"), draw(bool(up), i))
    return path


def test_the_key_follows_the_pixels_not_the_path_or_the_times(tmp_path):
    a = _folder(tmp_path / "a", 8)
    key = content_key(open_frames(a))
    for f in a.iterdir():
        os.utime(f, (1e9, 1e9))                               # touched
    assert content_key(open_frames(a)) == key
    b = tmp_path / "moved"
    shutil.move(a, b)                                         # moved
    assert content_key(open_frames(b)) == key
    # One pixel of one frame, the file's size and times kept: another key.
    f = b / "00005.png"
    st = f.stat()
    image = cv2.imread(str(f))
    image[100, 100] ^= 1
    cv2.imwrite(str(f), image)
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert content_key(open_frames(b)) != key
    assert content_key(open_frames(b, frames=(0, 4))) != content_key(open_frames(b, frames=(0, 5)))


def test_a_large_file_is_sampled_at_both_ends(tmp_path):
    f = tmp_path / "clip.bin"
    data = bytearray(np.random.default_rng(0).integers(0, 256, 3 << 20, dtype=np.uint8).tobytes())
    f.write_bytes(bytes(data))

    class Video:                                              # a video file source
        path, size, fps, start = f, (64, 48), 25.0, 0

        def __len__(self):
            return 10

    key = content_key(Video())
    data[-5] ^= 0xFF                                          # the last bytes
    f.write_bytes(bytes(data))
    changed = content_key(Video())
    data[-5] ^= 0xFF
    f.write_bytes(bytes(data) + b"x")                         # the size
    assert len({key, changed, content_key(Video())}) == 3


def test_a_changed_frame_recomputes_and_a_moved_video_does_not(tmp_path):
    video = _folder(tmp_path / "video")
    loc = still_localisation(len(POSES))
    cache = tmp_path / "cache"
    analyse(open_frames(video, fps=25), SETUP, cache_dir=cache, localisation=loc, pictures=False)
    moved = tmp_path / "elsewhere"
    shutil.move(video, moved)
    for f in moved.iterdir():
        os.utime(f)
    rec = Labels()
    analyse(open_frames(moved, fps=25), SETUP, cache_dir=cache, localisation=loc, pictures=False, progress=rec)
    assert rec.labels == ["analysis (cached)"]
    # Pixels changed behind an unchanged time stamp: the features are recomputed.
    f = moved / "00003.png"
    st = f.stat()
    cv2.imwrite(str(f), draw(True, 99))
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    rec = Labels()
    analyse(open_frames(moved, fps=25), SETUP, cache_dir=cache, localisation=loc, pictures=False, progress=rec)
    assert "edge elements" in rec.labels
