"""Known smooth 3D motion for the 3D-stage tests (imported as ``tests.engine.motion``)."""
import numpy as np
from scipy.spatial.transform import Rotation

from keypose.engine.lift import forward_kinematics
from keypose.engine.skeleton import L, default_limb_lengths


def smooth_motion(n, seed=0, fps=25.0, amplitude=(0.1, 0.6), hz=(0.2, 0.8)):
    """(n, J, 3) joints: every link swings about a standing pose, sinusoidally about random
    axes with rotation amplitudes (radians) and frequencies drawn from ``amplitude`` and
    ``hz``; the pelvis sways slowly.  Table limb lengths."""
    rng = np.random.default_rng(seed)  # seed: any
    t = np.arange(n)[:, None] / fps
    base = np.zeros((L, 3))
    base[:, 1] = 1.0                                # limbs down...
    base[[0, 1], 1] = -1.0                          # ...spine and head up
    base[[2, 8], :] = [-1.0, 0.0, 0.0]              # right shoulder and hip out to the right
    base[[5, 11], :] = [1.0, 0.0, 0.0]
    d = np.empty((n, L, 3))
    for k in range(L):
        rv = rng.uniform(*amplitude, 3) * np.sin(2 * np.pi * rng.uniform(*hz, 3) * t + rng.uniform(0, 6, 3))
        d[:, k] = Rotation.from_rotvec(rv).apply(base[k])
    root = np.stack([0.3 * np.sin(0.5 * t[:, 0]), 0.02 * np.sin(6 * t[:, 0]), np.zeros(n)], -1)
    return forward_kinematics(root, d, default_limb_lengths())
