"""Streaming over a video: the on-line follower placing search windows, the cache, :func:`localise`."""
from __future__ import annotations

import json
from collections import deque
from dataclasses import fields
from pathlib import Path
from typing import Optional

import numpy as np

from .. import EngineError
from ..annotations import SETUP_MARKS
from ..fileio import atomic_savez
from ..progress import report
from .candidates import detect_candidates
from .common import (
    FEET_BELOW_HEAD, FOLLOW_SCORE, FOOT_RADIUS, FrameCandidates, HEAD_TO_FEET, HeadFeetModel, LOST_GRACE,
    Localisation, SIGMA_FOOT, SIGMA_HEAD, TAU, VERSION)
from .tracking import _unary, track


class _Follower:
    """On-line greedy estimate of head, feet and scale, to place the next search window.

    The final positions come from :func:`track`; this only keeps the search near the
    subject and the FRST radii at the subject's current scale.
    """

    def __init__(self, model: HeadFeetModel, fps: float, size):
        setup = model.setup
        self.head = np.asarray(setup["head"], float)
        self.feet = np.array([setup["l_foot"], setup["r_foot"]], float)
        self.height0 = self.scale = model.height
        self.misses = LOST_GRACE  # start with a full-frame search
        self.per_frame = 30.0 / fps
        self.size = size
        self.recent = deque(maxlen=max(int(round(2 * fps)), 5))  # ~2 s of height measurements

    def windows(self):
        """(head box, feet box) to search next, or (None, None) for the whole frame."""
        if self.misses >= LOST_GRACE:
            return None, None
        H = self.scale
        pad = 0.1 * H * self.misses  # widen while detections are missing
        hx, hy = self.head
        head = (hx - 0.3 * H - pad, hy - 0.3 * H - pad, hx + 0.3 * H + pad, hy + 0.3 * H + pad)
        # The feet: anywhere below the head within an arm's reach sideways, down to a full
        # body height under the head even if the last feet estimate is stale.
        xs = np.r_[self.feet[:, 0], hx]
        feet = (xs.min() - 0.45 * H - pad, hy + (FEET_BELOW_HEAD - FOOT_RADIUS * 2) * H,
                xs.max() + 0.45 * H + pad, max(self.feet[:, 1].max(), hy + 0.95 * H) + 0.2 * H + pad)
        return head, feet

    def update(self, c: FrameCandidates) -> None:
        g = self.misses + 1
        if self.misses >= LOST_GRACE:
            g *= 10  # after a loss the subject may be anywhere; nearness only breaks ties
        sh = SIGMA_HEAD * self.scale * self.per_frame * g
        sf = SIGMA_FOOT * self.scale * self.per_frame * g

        def cost(score, pos, last, sigma):
            return _unary(score) + np.minimum(((pos - last) ** 2).sum(-1) / sigma ** 2, TAU ** 2)
        uh = cost(c.head_score, c.head, self.head, sh)
        feet_score = np.where(c.feet[:, 1] < self.head[1] + FEET_BELOW_HEAD * self.scale, 0.0, c.feet_score)
        ul = cost(feet_score, c.feet, self.feet[0], sf)
        ur = cost(feet_score, c.feet, self.feet[1], sf)
        uh, ul, ur = (np.where(np.isnan(u), np.inf, u) for u in (uh, ul, ur))
        pair = ul[:, None] + ur[None, :]
        np.fill_diagonal(pair, np.inf)
        # Follow only clear detections (half the set-up response or more, within 2 sigma of
        # where the target was): a wrong lock would drag the window and the scale with it.
        good_limit = -np.log(FOLLOW_SCORE) + 4.0
        kh = int(np.argmin(uh))
        il, ir = np.unravel_index(int(np.argmin(pair)), pair.shape)
        ok_head = uh[kh] < good_limit and c.head_score[kh] >= FOLLOW_SCORE
        ok_feet = (pair[il, ir] < 2 * good_limit and min(feet_score[il], feet_score[ir]) >= FOLLOW_SCORE)
        if ok_head:
            self.head = c.head[kh]
        if ok_feet:
            self.feet = c.feet[[il, ir]]
        # The feet are searched under the head, so following the head is what matters.
        self.misses = 0 if ok_head else self.misses + 1
        if ok_head and ok_feet:
            self.recent.append(np.linalg.norm(self.head - self.feet.mean(0)) / HEAD_TO_FEET)
            # Upright frames give the height; crouches and bends shorten head-to-feet, so
            # take a high quantile of the last ~2 s, and let it move at most 2% a frame
            # (a zoom is slow).  The FRST radii spread (0.75-1.33) absorbs what is left.
            h = float(np.quantile(self.recent, 0.9))
            self.scale = float(np.clip(h, self.scale * 0.98, self.scale * 1.02))
            self.scale = float(np.clip(self.scale, 0.6 * self.height0, 1.6 * self.height0))


def _cache_key(source, setup: dict) -> str:
    from ..cachekey import code_version, content_key  # the frames' content and the tracker's code
    code = code_version(("localise", "frst", "setup_check", "person", "person_gate"))
    return json.dumps({"version": VERSION, "code": code, "content": content_key(source), "n": len(source),
                       "start": getattr(source, "start", 0), "size": list(source.size),
                       "fps": float(source.fps),
                       "setup": {k: (v if k == "frame" else [float(x) for x in v]) for k, v in setup.items()
                                 if k in ("frame",) + SETUP_MARKS}}, sort_keys=True)


def load_localisation(path, key: Optional[str] = None) -> Optional[Localisation]:
    """A saved :class:`Localisation`, or None if absent, unreadable or made for another ``key``."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if key is not None and str(z["key"]) != key:
                return None
            return Localisation(**{f.name: z[f.name] for f in fields(Localisation)})
    except (OSError, KeyError, ValueError):
        return None


def save_localisation(loc: Localisation, path, key: str = "") -> Path:
    """Write a :class:`Localisation` atomically as ``.npz``."""
    return atomic_savez(path, key=np.array(key), **loc.arrays())


def localise(source, setup: dict, progress=None, cache=None) -> Localisation:
    """Localise the subject's head and feet in every frame of a source.

    Parameters
    ----------
    source : FrameSource
        See :func:`engine.frames.open_frames`.
    setup : dict
        ``{"frame": int, "head": (x, y), "l_foot": (x, y), "r_foot": (x, y)}``, px, with
        ``frame`` indexing ``source``.
    progress : callable, optional
        ``progress(done, total, label)``; returning False cancels (:class:`engine.Cancelled`).
    cache : str or Path, optional
        An ``.npz`` file: reused when it was made from the same source and set-up, else
        (re)written.

    Returns
    -------
    Localisation

    Raises
    ------
    EngineError
        Set-up frame outside the source or undecodable, marks outside the image.
    """
    N = len(source)
    if setup is None:
        raise EngineError(f"{getattr(source, 'path', 'video')}: no set-up marks (head, l_foot, r_foot) given")
    frame = int(setup.get("frame", -1))
    if not 0 <= frame < N:
        raise EngineError(f"{getattr(source, 'path', 'video')}: set-up frame {frame} is outside 0..{N - 1}")
    key = _cache_key(source, setup) if cache is not None else None
    if cache is not None:
        hit = load_localisation(cache, key)
        if hit is not None:
            return hit
    from ..setup_check import learn_subject, person_gate  # local surround when the frame-wide colours fail
    model, notes, _ = learn_subject(source.read(frame), setup)
    gate = person_gate(model, notes, source.size)   # cluttered footage: candidates inside the person's box
    follow = _Follower(model, source.fps, source.size)
    from . import head_template   # cluttered footage: the head's own patch as one more candidate
    tmpl = (head_template.HeadTemplate(source.read(frame), setup["head"], model.height)
            if gate is not None and head_template.ENABLED else None)
    cands = []
    label = "localising head and feet"
    report(progress, 0, N, label)
    for i, image in source:
        if image is None:
            c = FrameCandidates.empty(follow.scale)
            follow.misses += 1
        else:
            hw, fw = follow.windows()
            if gate is not None:
                hw, fw = gate.windows(i, image, hw, fw)
            c = detect_candidates(image, model, follow.scale, head_window=hw, feet_window=fw)
            own = c
            if tmpl is not None:
                c = tmpl.add(image, c, follow.head, follow.scale)
            follow.update(c)
            if tmpl is not None and follow.misses == 0:
                tmpl.confirm(image, own, follow.head, follow.scale)
        cands.append(c)
        if (i + 1) % 10 == 0 or i + 1 == N:
            report(progress, i + 1, N, label)
    loc = track(cands, setup, source.fps, source.size)
    if cache is not None:
        save_localisation(loc, cache, key)
    return loc
