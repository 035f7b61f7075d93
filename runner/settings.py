"""What a run is asked to do and what it produced: options, exit codes, the outcome.

The exit codes are documented in :mod:`runner`.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from .providers import NAMES as PROVIDER_NAMES

PHASES = ("analyse", "reconstruct", "render", "all")
"""``analyse``: the analysis and the keyframes to annotate; ``reconstruct``: 2D joints, 3D,
``result.npz``, metrics, report; ``render``: scene.blend, motion.bvh, verify/ from the
``result.npz`` there; ``all``: the three in order."""

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
EXIT_ANNOTATE = 3
EXIT_OUTPUT_BUSY = 4
EXIT_KEYFRAMES_MISSING = 5
EXIT_CANCELLED = 130

class BatchError(Exception):
    """A failure the person can act on; ``code`` is the process exit code."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


@dataclass
class Settings:
    """What one batch run is asked to do (the command line, parsed).

    ``frames`` is ``(first, stop)`` in the video's numbering, stop exclusive, or None for all.
    ``truth`` is a scene's ``truth.npz``: the simulated annotator answers from it and the run
    is scored against it.  ``fps`` overrides the video's frame rate (image folders have none
    and are read at 30): it sets T and the refinement's smoothing.  ``reference_camera`` is a
    JSON of K, R, t, a ``truth.npz``, or a ``.blend`` holding a camera.  ``joints_2d``
    names the 2D-joint provider (:mod:`runner.providers`); ``phase`` one of :data:`PHASES`.
    """
    video: Path
    out: Path
    annotations: Optional[Path] = None
    alpha: float = 0.95
    T: Optional[int] = None
    beta: Optional[float] = None
    shared_keyframes: bool = False
    solver: str = "lsq"
    lift: str = "map"            # engine.reconstruct.LIFTS: key poses under the pose prior, or Taylor's rule
    sim_sigma: float = 2.0       # the simulated annotator's click noise (px at 640x360), bias and flags
    sim_bias: float = 0.0
    sim_flags: str = "all"
    person_height: float = 1.75   # metres: the world arrays' scale (engine.world)
    focal_px: Optional[float] = None   # the main camera's first focal length, when known
    contact_fit: bool = True      # engine.contact_refine: refine again with the contact feet held by the ground
    reference_camera: Optional[Path] = None
    reference_video: Optional[Path] = None
    truth: Optional[Path] = None
    frames: Optional[tuple] = None
    overwrite: bool = False
    setup_frame: Optional[int] = None
    verify_every: Optional[int] = None
    render: bool = True
    fps: Optional[float] = None
    keyframes: str = "select"   # engine.keyframe_choice.USES: annotated frames kept (+ selection) or only them
    joints_2d: str = "transfer"
    phase: str = "all"

    def __post_init__(self):
        self.video = Path(self.video)
        self.out = Path(self.out)
        if self.annotations is None:
            self.annotations = self.out / "annotations.json"
        self.annotations = Path(self.annotations)
        for name in ("reference_camera", "reference_video", "truth"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, Path(value))

    def identity(self) -> dict:
        """What makes two runs "the same run" for the output-folder rule."""
        return {"video": str(self.video.resolve()),
                "frames": None if self.frames is None else [int(v) for v in self.frames]}


@dataclass
class Outcome:
    """What a run produced: paths, headline figures, per-stage seconds."""
    code: int = EXIT_OK
    message: str = ""
    paths: dict = field(default_factory=dict)
    headline: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


def parse_frames(text: str) -> tuple:
    """``"A:B"`` -> ``(A, B)``; ``"A:"`` means to the end. Raises BatchError(2)."""
    try:
        a, b = text.split(":")
        first = int(a) if a.strip() else 0
        stop = int(b) if b.strip() else sys.maxsize
    except ValueError:
        raise BatchError(EXIT_BAD_INPUT, f"--frames: expected A:B (first frame, stop frame), got {text!r}") from None
    if first < 0 or stop <= first:
        raise BatchError(EXIT_BAD_INPUT, f"--frames {text}: need 0 <= A < B")
    return first, stop


def check_options(settings: Settings) -> None:
    if not (0.0 < float(settings.alpha) <= 1.0):
        raise BatchError(EXIT_BAD_INPUT, f"--alpha {settings.alpha}: must be in (0, 1]")
    if settings.T is not None and int(settings.T) < 1:
        raise BatchError(EXIT_BAD_INPUT, f"--T {settings.T}: must be at least 1 frame")
    if settings.beta is not None and not (np.isfinite(settings.beta) and settings.beta > 0):
        raise BatchError(EXIT_BAD_INPUT, f"--beta {settings.beta}: must be a positive number")
    if settings.phase not in PHASES:
        raise BatchError(EXIT_BAD_INPUT, f"--phase {settings.phase}: unknown; one of {', '.join(PHASES)}")
    if settings.joints_2d not in PROVIDER_NAMES:
        raise BatchError(EXIT_BAD_INPUT, f"--joints-2d {settings.joints_2d}: unknown; one of {', '.join(PROVIDER_NAMES)}")
    if settings.reference_video is not None and not settings.reference_video.exists():
        raise BatchError(EXIT_BAD_INPUT, f"--reference-video {settings.reference_video}: not found")
    if not (np.isfinite(settings.person_height) and 0.5 < settings.person_height < 2.6):
        raise BatchError(EXIT_BAD_INPUT, f"--person-height {settings.person_height}: a standing height "
                                         "in metres, 0.5 to 2.6")
    if settings.focal_px is not None and not (np.isfinite(settings.focal_px) and settings.focal_px > 0):
        raise BatchError(EXIT_BAD_INPUT, f"--focal-px {settings.focal_px}: must be a positive number")

