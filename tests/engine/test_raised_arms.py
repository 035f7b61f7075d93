"""Arms raised above the head for seconds (CMU 13_10 of the prior data, reaching up on tiptoe,
rendered on the court): the subject stays found and the head stays on the head, not on the
hands around it (bench/raised.py measures the whole 599-frame clip)."""
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
from bench import raised  # noqa: E402

from keypose.engine.annotate_sim import setup_marks  # noqa: E402
from keypose.engine.frames import open_frames  # noqa: E402
from keypose.engine.localise import localise  # noqa: E402

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not (raised.PRIOR / "13" / "13_10.bvh").exists(),
                                 reason="needs ../shared/data/prior (CMU 13_10)")]


@pytest.fixture(scope="module")
def raised_scene(scene_factory):
    cache = Path.home() / ".cache" / "keypose" / "scenes"     # beside the conftest's scene cache
    bvh = raised.convert(raised.PRIOR / "13" / "13_10.bvh", cache / "raised_13_10.bvh")
    # Output frames 20-100: both wrists above the head from about frame 25 on.
    return scene_factory("--bvh", str(bvh), "--frames", "20:100", "--size", "320x180", "--camera", "broadcast")


def test_raised_arms_keep_the_subject_found(raised_scene):
    truth = dict(np.load(raised_scene / "truth.npz"))
    names = list(truth["joint_names"])
    j = truth["joints_2d"]
    up = (j[:, names.index("l_wrist"), 1] < j[:, 0, 1]) & (j[:, names.index("r_wrist"), 1] < j[:, 0, 1])
    assert up.mean() > 0.8                                  # the constructed case: arms up
    loc = localise(open_frames(raised_scene / "main", fps=float(truth["fps"])), setup_marks(truth, 10))
    assert loc.lost.mean() <= 0.05
    # height_px spans the raised hands; the head is judged against the standing height.
    standing = np.linalg.norm(j[:, 0] - truth["feet_2d"].mean(axis=1), axis=1) / 0.905
    err = np.linalg.norm(loc.head - j[:, 0], axis=1) / np.maximum(standing, 1.0)
    assert np.mean(err < 0.05) >= 0.95, np.round(err, 3)
