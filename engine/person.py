"""Finding the person with the detectors that ship inside OpenCV: nothing to download.

The HOG people detector (``cv2.HOGDescriptor_getDefaultPeopleDetector``, Dalal & Triggs) gives
an upright person's box; the Haar frontal-face cascade under ``cv2.data.haarcascades`` finds
the face inside its top part (a head seen from behind has none, which is what makes a poor
set-up frame).  From them: a proposed set-up frame (:func:`propose_setup_frame`) and proposed
marks (:func:`propose_marks`) for the person to confirm, never used unconfirmed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

HOG_WINDOW = (64, 128)
"""The default people detector's window; a person fills ~96 of its 128 rows."""
MIN_PERSON_PX = 96
"""A person smaller than this (px tall) is searched on an enlarged image."""
FACE_CASCADE = "haarcascade_frontalface_default.xml"
# Where the person sits inside a HOG box, as shares of its height (measured on the detector's
# training layout: 16 px margins above and below a 96 px person in the 128 px window).
TOP_MARGIN, BOTTOM_MARGIN = 0.125, 0.125
HEAD_BELOW_TOP = 0.065       # head centre below the crown, share of the person's height
FEET_ABOVE_SOLE = 0.03
FEET_APART = 0.09            # each foot this far (x height) from the box's centre line
UPRIGHT_ASPECT = 1.6         # a standing person's box is at least this much taller than wide
SAMPLES = 30                 # frames examined to propose a set-up frame
SMALL_ROWS = 240             # frames with fewer rows are enlarged x2 for the detector
WORK_ROWS = 480              # larger frames are shrunk to this many rows


@dataclass
class Person:
    """One detected person.

    Attributes
    ----------
    box : ndarray of shape (4,)
        x0, y0, x1, y1 of the detector's box, px.
    score : float
        The SVM margin (higher = surer).
    face : ndarray of shape (2,) or None
        Centre of a frontal face found inside the box's top, px.
    """
    box: np.ndarray
    score: float
    face: Optional[np.ndarray] = None

    @property
    def height(self) -> float:
        """The person's height in px (the box without the detector's margins)."""
        return float((self.box[3] - self.box[1]) * (1.0 - TOP_MARGIN - BOTTOM_MARGIN))

    def contains(self, point, margin: float = 0.1) -> bool:
        """Whether ``point (x, y)`` lies in the box grown by ``margin`` of its height."""
        x0, y0, x1, y1 = self.box
        m = margin * (y1 - y0)
        return bool(x0 - m <= point[0] <= x1 + m and y0 - m <= point[1] <= y1 + m)


_HOG = None
_FACE = None


def _hog():
    global _HOG
    if _HOG is None:  # built once per process: the detector is read-only after
        _HOG = cv2.HOGDescriptor()
        _HOG.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    return _HOG


def _face_cascade():
    global _FACE
    if _FACE is None:
        _FACE = cv2.CascadeClassifier(str(cv2.data.haarcascades) + FACE_CASCADE)
    return _FACE


def detect_people(image: np.ndarray, faces: bool = True) -> list:
    """Upright people in one frame, surest first.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 BGR
    faces : bool
        Also look for a frontal face in each box's top part.

    Returns
    -------
    list of Person
        Boxes in the image's pixels.

    Examples
    --------
    >>> import numpy as np
    >>> detect_people(np.zeros((256, 340, 3), np.uint8))   # nobody in a black frame
    []
    """
    h, w = image.shape[:2]
    # The detector needs a person of ~96 px: small frames are enlarged (a 256-row frame of
    # broadcast video holds a person of ~180 px, a 180-row one of ~80); large ones are shrunk
    # to WORK_ROWS, where a broadcast person still clears 96 px, as HOG's cost grows with area.
    up = 2.0 if h < SMALL_ROWS else min(1.0, WORK_ROWS / h)
    work = cv2.resize(image, None, fx=up, fy=up, interpolation=cv2.INTER_LINEAR) if up != 1 else image
    rects, weights = _hog().detectMultiScale(work, winStride=(4, 4), padding=(16, 16), scale=1.05)
    people = []
    for (x, y, bw, bh), s in zip(np.reshape(rects, (-1, 4)), np.ravel(weights)):
        box = np.array([x, y, x + bw, y + bh], float) / up
        people.append(Person(box=box, score=float(s)))
    people.sort(key=lambda p: -p.score)
    if faces:
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        for p in people:
            p.face = find_face(gray, p)
    return people


def find_face(gray: np.ndarray, person: Person) -> Optional[np.ndarray]:
    """Centre (x, y) of a frontal face in the top part of ``person``'s box, or None.

    Parameters
    ----------
    gray : ndarray of shape (H, W), uint8
    person : Person
    """
    x0, y0, x1, y1 = person.box
    bh = y1 - y0
    top = np.array([x0, y0, x1, y0 + 0.35 * bh])
    h, w = gray.shape
    a0, b0 = int(max(0, np.floor(top[0]))), int(max(0, np.floor(top[1])))
    a1, b1 = int(min(w, np.ceil(top[2]))), int(min(h, np.ceil(top[3])))
    if a1 - a0 < 8 or b1 - b0 < 8:
        return None
    crop = gray[b0:b1, a0:a1]
    # A broadcast face is ~15 px: enlarged so it clears the cascade's 24 px minimum.
    up = max(1.0, 48.0 / max(person.height * 0.13, 1.0))
    crop = cv2.equalizeHist(cv2.resize(crop, None, fx=up, fy=up, interpolation=cv2.INTER_LINEAR))
    size = person.height * 0.13 * up  # a face is ~0.13 of the height tall
    found = _face_cascade().detectMultiScale(crop, scaleFactor=1.1, minNeighbors=3,
                                             minSize=(int(0.6 * size), int(0.6 * size)),
                                             maxSize=(int(1.6 * size) + 1, int(1.6 * size) + 1))
    if len(found) == 0:
        return None
    fx, fy, fw, fh = max(np.reshape(found, (-1, 4)), key=lambda r: r[2] * r[3])
    return np.array([a0 + (fx + fw / 2) / up, b0 + (fy + fh / 2) / up])


def propose_marks(person: Person) -> dict:
    """Head and feet marks proposed from a detection, for the person to confirm.

    Returns
    -------
    dict
        ``{"head": (x, y), "l_foot": (x, y), "r_foot": (x, y)}`` px; the subject's left
        foot is on the image's right (a subject facing the camera).
    """
    x0, y0, x1, y1 = person.box
    H = person.height
    crown, sole = y0 + TOP_MARGIN * (y1 - y0), y1 - BOTTOM_MARGIN * (y1 - y0)
    cx = 0.5 * (x0 + x1)
    head = person.face if person.face is not None else np.array([cx, crown + HEAD_BELOW_TOP * H])
    fy = sole - FEET_ABOVE_SOLE * H
    return {"head": (float(head[0]), float(head[1])),
            "l_foot": (float(cx + FEET_APART * H), float(fy)),
            "r_foot": (float(cx - FEET_APART * H), float(fy))}


def clarity(person: Optional[Person]) -> float:
    """How clearly a detection shows a set-up pose: the detector's margin, plus 1 for a frontal
    face (the head seen from the front), 0 if the box is not upright."""
    if person is None:
        return 0.0
    x0, y0, x1, y1 = person.box
    if (y1 - y0) < UPRIGHT_ASPECT * (x1 - x0):
        return 0.0
    return max(person.score, 0.0) + (1.0 if person.face is not None else 0.0)


def rank_frames(source, frames=None, samples: int = SAMPLES, near=None, progress=None) -> list:
    """Frames ranked by how clearly they show the person standing upright, best first.

    Parameters
    ----------
    source : FrameSource
    frames : iterable of int, optional
        Frames to examine; default ``samples`` frames spread over the source.
    samples : int
    near : (x, y), optional
        Keep only detections whose box holds this point (the person marked, not a bystander).
    progress : callable, optional

    Returns
    -------
    list of (frame, clarity, Person)
        Only frames where a person was found.
    """
    from .progress import report
    n = len(source)
    if frames is None:
        frames = np.unique(np.linspace(0, n - 1, min(samples, n)).round().astype(int))
    frames = [int(f) for f in frames]
    out = []
    for done, f in enumerate(frames):
        image = source.read(f)
        if image is not None:
            people = [p for p in detect_people(image) if near is None or p.contains(near)]
            best = max(people, key=clarity, default=None)
            if best is not None and clarity(best) > 0:
                out.append((f, clarity(best), best))
        report(progress, done + 1, len(frames), "looking for the person")
    out.sort(key=lambda r: (-r[1], r[0]))
    return out


def propose_setup_frame(source, samples: int = SAMPLES, progress=None):
    """The frame where the person is most clearly visible and upright, with proposed marks.

    Returns
    -------
    (frame, marks) or None
        ``marks`` as :func:`propose_marks`; None when no frame shows a person.
    """
    ranked = rank_frames(source, samples=samples, progress=progress)
    if not ranked:
        return None
    frame, _, person = ranked[0]
    return frame, propose_marks(person)
