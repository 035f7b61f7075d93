"""Frame source: a video file or a folder of numbered images, read one frame at a time.

Later stages keep features, never pixels, so a source only ever holds the frame it has just
decoded.  A video is decoded sequentially; a random :meth:`FrameSource.read` seeks only when
the asked frame is not the next one.  Frames are numbered ``0 .. len(src) - 1`` relative to
the chosen sub-range (``frames=(a, b)``); :attr:`FrameSource.start` is the offset of frame
0 in the whole file or folder.

Examples
--------
>>> src = open_frames("clip.mp4", frames=(100, 400))   # doctest: +SKIP
>>> for i, image in src:                               # doctest: +SKIP
...     if image is None:
...         continue                                   # frame i failed to decode
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Iterator, Optional

import cv2
import numpy as np

from . import EngineError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
DEFAULT_FPS = 30.0
_NUMBER = re.compile(r"(\d+)(?!.*\d)")  # the last run of digits in a file name


def _as_bgr(image: Optional[np.ndarray]) -> Optional[np.ndarray]:
    """Any decoded image as (H, W, 3) uint8 BGR, or None."""
    if image is None or image.size == 0:
        return None
    if image.dtype != np.uint8:  # 16-bit PNGs: keep the top byte
        image = (image >> 8).astype(np.uint8) if image.dtype == np.uint16 else image.astype(np.uint8)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image


def _check_range(frames, total: int, path) -> tuple:
    if frames is None:
        return 0, total
    try:
        a, b = (int(v) for v in frames)
    except (TypeError, ValueError):
        raise EngineError(f"{path}: frames must be (first, stop), got {frames!r}") from None
    b = min(b, total)
    if a < 0 or a >= b:
        raise EngineError(f"{path}: frame range {frames!r} is empty or outside 0..{total}")
    return a, b


def _check_gaps(path, numbered: dict) -> None:
    """Refuse a folder whose numbers skip: renumbering would shift every later frame.

    Frame ``i`` of a folder is its ``i``-th image by number; with 00040-00049 missing, file
    00050 would silently become frame 40, and annotations and truth would no longer line up.
    """
    numbers = np.array(sorted(numbered), np.int64)
    steps = np.diff(numbers)
    gaps = np.flatnonzero(steps > 1)
    if gaps.size:
        a, b = int(numbers[gaps[0]]), int(numbers[gaps[0] + 1])
        missing = f"number {a + 1}" if b == a + 2 else f"numbers {a + 1}..{b - 1}"
        raise EngineError(f"{path}: the images skip from {numbered[a].name} to {numbered[b].name} "
                          f"({missing} missing; {gaps.size} gap(s) in all); frames are counted from the "
                          "numbers, so fill the gap (e.g. copy the frame before) or renumber the images")


class FrameSource:
    """Frames of one video or image folder; see :func:`open_frames`.

    Attributes
    ----------
    path : Path
    size : tuple (w, h)
        Frame size in pixels.
    fps : float
    start : int
        Index in the file or folder of this source's frame 0.
    total : int
        Frames in the whole file or folder (the sub-range is ``start .. start + len - 1``).
    """

    def __init__(self, path: Path, size: tuple, fps: float, start: int, stop: int, total: int = None):
        self.path = path
        self.total = int(stop if total is None else total)
        self.size = (int(size[0]), int(size[1]))
        self.fps = float(fps)
        self.start = int(start)
        self._stop = int(stop)

    def __len__(self) -> int:
        return self._stop - self.start

    def _index(self, i: int) -> int:
        i = int(i)
        if not 0 <= i < len(self):
            raise IndexError(f"{self.path}: frame {i} is outside 0..{len(self) - 1}")
        return i + self.start

    def read(self, i: int) -> Optional[np.ndarray]:
        """Frame ``i`` as (H, W, 3) uint8 BGR, or None when it fails to decode."""
        raise NotImplementedError

    def __iter__(self) -> Iterator[tuple]:
        """Yield ``(i, image_or_None)`` for every frame, streaming."""
        for i in range(len(self)):
            yield i, self.read(i)

    def close(self) -> None:
        """Release the decoder (a no-op for image folders)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _checked(self, image, i: int) -> Optional[np.ndarray]:
        image = _as_bgr(image)
        # A frame of another size cannot be compared with the rest: treat it as undecodable.
        if image is None or (image.shape[1], image.shape[0]) != self.size:
            return None
        return image


class VideoFrames(FrameSource):
    """A video file decoded with :class:`cv2.VideoCapture`."""

    def __init__(self, path: Path, frames=None, fps: Optional[float] = None):
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise EngineError(f"{path}: cannot open video (unknown format or corrupt file)")
        total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        ok, first = cap.read()
        if not ok or first is None or total <= 0 or min(size) <= 0:
            cap.release()
            raise EngineError(f"{path}: video has no decodable frames")
        meta_fps = cap.get(cv2.CAP_PROP_FPS)
        if fps is None:
            fps = meta_fps if np.isfinite(meta_fps) and meta_fps > 0 else DEFAULT_FPS
        start, stop = _check_range(frames, total, path)
        super().__init__(path, size, fps, start, stop, total)
        self._cap = cap
        self._next = 1  # file index the decoder returns on its next read()

    def read(self, i: int) -> Optional[np.ndarray]:
        k = self._index(i)
        if k != self._next:  # seek only for out-of-order access
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, k)
        ok, image = self._cap.read()
        self._next = k + 1
        return self._checked(image if ok else None, i)

    def close(self) -> None:
        self._cap.release()


class ImageFolderFrames(FrameSource):
    """A folder of images numbered in their names (``00000.png`` ...), sorted by number."""

    def __init__(self, path: Path, frames=None, fps: Optional[float] = None):
        numbered = {}
        for f in path.iterdir():
            if f.suffix.lower() not in IMAGE_SUFFIXES:
                continue
            m = _NUMBER.search(f.stem)
            if m is None:
                continue
            n = int(m.group(1))
            if n in numbered:
                raise EngineError(f"{path}: images {numbered[n].name} and {f.name} have the same number {n}")
            numbered[n] = f
        if not numbered:
            raise EngineError(f"{path}: folder holds no numbered images ({', '.join(IMAGE_SUFFIXES)})")
        _check_gaps(path, numbered)
        self._files = [numbered[n] for n in sorted(numbered)]
        start, stop = _check_range(frames, len(self._files), path)
        first = None
        for f in self._files[start:stop]:  # the size is that of the first readable image
            first = _as_bgr(cv2.imread(str(f), cv2.IMREAD_UNCHANGED))
            if first is not None:
                break
        if first is None:
            raise EngineError(f"{path}: none of the images can be decoded")
        super().__init__(path, (first.shape[1], first.shape[0]),
                         DEFAULT_FPS if fps is None else fps, start, stop, len(self._files))

    def file(self, i: int) -> Path:
        """The image file of frame ``i``."""
        return self._files[self._index(i)]

    def read(self, i: int) -> Optional[np.ndarray]:
        return self._checked(cv2.imread(str(self.file(i)), cv2.IMREAD_UNCHANGED), i)


def open_frames(path, frames=None, fps: Optional[float] = None) -> FrameSource:
    """Open a video file or a folder of numbered images.

    Parameters
    ----------
    path : str or Path
        A video file OpenCV can decode, or a folder of numbered images.
    frames : (int, int), optional
        ``(first, stop)`` sub-range in the file's own numbering; ``stop`` is exclusive and
        clipped to the length.  The source's frame 0 is then file frame ``first``.
    fps : float, optional
        Overrides the video's metadata; folders default to 30.

    Returns
    -------
    FrameSource
        ``len(src)``, ``src.size -> (w, h)``, ``src.fps``, ``src.read(i) -> (H, W, 3) uint8
        BGR or None``, iteration yielding ``(i, image_or_None)``.

    Raises
    ------
    EngineError
        Missing path, empty folder, unreadable video, empty frame range; naming the path.
    """
    path = Path(path)
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise EngineError(f"{path}: fps must be a positive number, got {fps!r}")
    if path.is_dir():
        return ImageFolderFrames(path, frames, fps)
    if not path.exists():
        raise EngineError(f"{path}: no such video file or image folder")
    return VideoFrames(path, frames, fps)
