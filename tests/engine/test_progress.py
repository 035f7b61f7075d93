import io
import time

import pytest

from keypose.engine import Cancelled, progress


def test_first_call_shows_no_rate_and_later_calls_show_the_true_rate():
    out = io.StringIO()
    bar = progress.ConsoleProgress(stream=out, interval=0.0)
    bar(0, 100, "stage")
    assert "?/s" in out.getvalue()
    time.sleep(0.2)
    bar(50, 100, "stage")
    line = out.getvalue().split("\r")[-2]
    rate = float(line.split("/s")[0].split()[-1])
    assert 50 / 0.6 < rate < 50 / 0.2 + 1, line  # 50 frames in at least 0.2 s


def test_report_raises_cancelled_when_the_callback_says_stop():
    with pytest.raises(Cancelled):
        progress.report(lambda d, t, l: False, 1, 10, "stage")
    progress.report(lambda d, t, l: None, 1, 10, "stage")


def test_scaled_maps_a_sub_stage_onto_its_share():
    seen = []
    inner = progress.scaled(lambda d, t, l: seen.append((d, t)), 0.2, 0.6, total=1000)
    inner(5, 10, "x")
    assert seen == [(400, 1000)]
