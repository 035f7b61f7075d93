"""Real broadcast footage end to end: clean_and_jerk gets past set-up, and the transferred 2D
joints beat interpolating the keyframe clicks on hand-clicked frames (bench/real.py).

About 70 s on the 2-core machine, so outside ``make test``: ``make test-real`` runs it
(``KEYPOSE_REAL=1``)."""
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
from bench import real  # noqa: E402

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not os.environ.get("KEYPOSE_REAL"), reason="make test-real (KEYPOSE_REAL=1)"),
              pytest.mark.skipif(not real.VIDEO.exists(), reason="needs ../shared/data/real/clean_and_jerk.mp4")]


def test_clean_and_jerk_transfer_beats_interpolation(tmp_path):
    res = real.run(tmp_path, log=lambda *a: None)
    assert res["keyframes"] < 0.2 * res["frames"]
    t, i = res["transfer"], res["interpolation"]
    assert t["pck10"] > i["pck10"] and t["pck5"] > i["pck5"], res
    assert res["transfer_moving"]["pck5"] > res["interpolation_moving"]["pck5"], res


def test_clean_and_jerk_head_stays_on_the_lifter():
    # The hand-clicked heads of the 24 annotated frames; before the head guard and template
    # (engine/localise/support.py, head_template.py) the head went to a plate from frame 180 on.
    from bench import head_guard
    fig, _ = head_guard.run(log=lambda *a: None)
    assert fig["head within 10% H"] >= 0.9, fig
