"""The job runner behind the modal operators: worker thread, progress, Esc, errors."""
import time

import pytest

bpy = pytest.importorskip("bpy")

from keypose.addon import jobs  # noqa: E402
from keypose.engine import EngineError  # noqa: E402
from keypose.engine.progress import report  # noqa: E402


def counting(n, delay=0.002):
    def compute(progress):
        for i in range(n):
            report(progress, i, n, "counting")       # the engine's own cancellation point
            time.sleep(delay)
        return n
    return compute


def drive(runner, timeout=10.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        state = runner.poll(bpy.context)
        if state is not None:
            return state
        time.sleep(0.005)
    raise AssertionError("job did not end")


def test_compute_runs_off_the_main_thread_then_apply_on_it():
    applied = []
    runner = jobs.Runner(jobs.Job("count", counting(50), lambda ctx, v: applied.append(v)))
    runner.start()
    assert runner.poll(bpy.context) is None          # still running: the UI stays free
    assert drive(runner) == 'FINISHED'
    assert applied == [50] and runner.fraction == pytest.approx(49 / 50)


def test_escape_cancels_through_the_progress_callback():
    applied = []
    runner = jobs.Runner(jobs.Job("count", counting(10_000), lambda ctx, v: applied.append(v)))
    runner.start()
    time.sleep(0.05)
    runner.cancel_requested = True
    assert drive(runner) == 'CANCELLED'
    assert applied == [] and "cancelled" in runner.message


def test_engine_errors_become_one_clear_message():
    def broken(progress):
        raise EngineError("video.mp4: frame 12 cannot be decoded")
    runner = jobs.Runner(jobs.Job("broken", broken))
    runner.start()
    assert drive(runner) == 'FAILED'
    assert runner.message == "video.mp4: frame 12 cannot be decoded"
    messages = []
    assert jobs.run_blocking(bpy.context, jobs.Job("broken", broken), report=lambda k, m: messages.append((k, m))) \
        == 'FAILED'
    assert messages == [({'ERROR'}, "video.mp4: frame 12 cannot be decoded")]


def test_apply_generators_advance_one_step_per_poll():
    seen = []

    def apply(ctx, value):
        for i in range(3):
            seen.append(i)
            yield i, 3, "step"
    runner = jobs.Runner(jobs.Job("steps", None, apply))
    runner.start()
    states = []
    while True:
        state = runner.poll(bpy.context)
        states.append(state)
        if state is not None:
            break
        time.sleep(0.001)
    assert seen == [0, 1, 2] and states[-1] == 'FINISHED'
    assert states.count(None) >= 3                   # one render per timer tick
    # the blocking path runs the very same parts
    seen.clear()
    assert jobs.run_blocking(bpy.context, jobs.Job("steps", None, apply), report=lambda *a: None) == 'FINISHED'
    assert seen == [0, 1, 2]
