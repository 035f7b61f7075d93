"""One code path for long operators: modal with a progress bar in the UI, blocking otherwise.

An operator builds a :class:`Job` on the main thread from bpy data (``prepare``), and the
job has two parts:

``compute(progress) -> value``
    The engine calls.  Touches no bpy data, so the modal path may run it on a worker
    thread while Blender stays responsive; ``progress(done, total, label)`` returns False
    once the person pressed Esc, and the engine then raises ``Cancelled``.
``apply(context, value)``
    Writes the outcome into Blender, always on the main thread.  It may be a generator,
    whose items ``(done, total, label)`` are run one per timer tick (a render per frame).

Blocking (``bpy.ops.keypose.x()`` from Python, ``blender -b``) runs the same two parts in
order.  The choice follows bl_pkg's ``_is_modal`` rule.
"""
from __future__ import annotations

import threading
import time
import types

import bpy

from ..engine import Cancelled, EngineError


class Job:
    """A named pair of ``compute`` (pure) and ``apply`` (bpy) steps; see the module docstring."""

    def __init__(self, label: str, compute=None, apply=None):
        self.label = label
        self.compute = compute or (lambda progress: None)
        self.apply = apply or (lambda context, value: None)


class Runner:
    """Drives one :class:`Job`: ``start()``, then ``poll(context)`` until it returns a state.

    ``poll`` returns None while running, else ``'FINISHED'``, ``'CANCELLED'`` or
    ``'FAILED'`` with :attr:`message` set.  The modal operator calls ``poll`` on each timer
    event; :func:`run_blocking` calls the parts directly.
    """

    def __init__(self, job: Job):
        self.job = job
        self.cancel_requested = False
        self.done, self.total, self.label = 0, 1, job.label
        self.message = ""
        self._value = None
        self._error = None
        self._thread = None
        self._apply_iter = None
        self._changed = True

    def progress(self, done, total, label):
        self.done, self.total, self.label = int(done), max(int(total), 1), str(label)
        self._changed = True
        return not self.cancel_requested

    def start(self) -> None:
        def work():
            try:
                self._value = self.job.compute(self.progress)
            except BaseException as exc:  # handed to the main thread, which reports it
                self._error = exc
        self._thread = threading.Thread(target=work, name=f"keypose: {self.job.label}", daemon=True)
        self._thread.start()

    @property
    def fraction(self) -> float:
        return min(max(self.done / self.total, 0.0), 1.0)

    def changed(self) -> bool:
        """True once after each progress change (redraw only then)."""
        out, self._changed = self._changed, False
        return out

    def _fail(self, exc) -> str:
        if self._apply_iter is not None:    # a generator's clean-up (putting things back) runs now
            self._apply_iter.close()
        if isinstance(exc, Cancelled):
            self.message = f"{self.job.label}: cancelled"
            return 'CANCELLED'
        self.message = describe(exc)
        return 'FAILED'

    def poll(self, context):
        if self._thread is not None and self._thread.is_alive():
            return None
        if self._error is not None:
            return self._fail(self._error)
        if self.cancel_requested and self._apply_iter is None:
            return self._fail(Cancelled())
        try:
            if self._apply_iter is None:
                out = self.job.apply(context, self._value)
                if not isinstance(out, types.GeneratorType):
                    self.message = f"{self.job.label}: done"
                    return 'FINISHED'
                self._apply_iter = out
            if self.cancel_requested:
                return self._fail(Cancelled())
            step = next(self._apply_iter)
            self.progress(*step)
            return None
        except StopIteration:
            self.message = f"{self.job.label}: done"
            return 'FINISHED'
        except BaseException as exc:
            return self._fail(exc)


def describe(exc: BaseException) -> str:
    """A person-readable message: engine errors as they are, anything else with its type."""
    if isinstance(exc, (EngineError, Cancelled)):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def run_blocking(context, job: Job, report=print) -> str:
    """Run ``job`` to the end in this thread; return 'FINISHED', 'CANCELLED' or 'FAILED'."""
    t0 = time.monotonic()
    last = [0.0]

    def progress(done, total, label):
        now = time.monotonic()
        if bpy.app.background and now - last[0] > 2.0:  # a line every 2 s in batch runs
            last[0] = now
            print(f"{label}: {done}/{total}", flush=True)
        return True

    try:
        value = job.compute(progress)
        out = job.apply(context, value)
        if isinstance(out, types.GeneratorType):
            for step in out:
                progress(*step)
    except Cancelled as exc:
        report({'WARNING'}, str(exc))
        return 'CANCELLED'
    except Exception as exc:  # the boundary: every failure becomes one clear report
        report({'ERROR'}, describe(exc))
        return 'FAILED'
    report({'INFO'}, f"{job.label}: done in {time.monotonic() - t0:.1f} s")
    return 'FINISHED'


def is_modal(operator) -> bool:
    """bl_pkg's rule: modal only when invoked from the UI with a window to run in."""
    return not bpy.app.background and operator.options.is_invoke


class JobOperator:
    """Mixin for operators whose work is a :class:`Job` (``self.prepare(context) -> Job``)."""

    _runner = None
    _timer = None

    def prepare(self, context) -> Job:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def execute(self, context):
        if is_modal(self) and context.window is not None:   # invoked, e.g. after a file browser
            return self._start_modal(context)
        try:
            job = self.prepare(context)
        except Exception as exc:  # bad input found while gathering it: one clear report
            self.report({'ERROR'}, describe(exc))
            return {'CANCELLED'}
        state = run_blocking(context, job, report=self.report)
        return {'FINISHED'} if state == 'FINISHED' else {'CANCELLED'}

    def invoke(self, context, event):
        if not is_modal(self) or context.window is None:
            return self.execute(context)
        return self._start_modal(context)

    def _start_modal(self, context):
        wm = context.window_manager
        if wm.keypose_job.running:
            self.report({'ERROR'}, f"another Keypose job is running ({wm.keypose_job.operator}); press Esc to stop it")
            return {'CANCELLED'}
        try:
            job = self.prepare(context)
        except Exception as exc:  # bad input found while gathering it: one clear report
            self.report({'ERROR'}, describe(exc))
            return {'CANCELLED'}
        self._runner = Runner(job)
        state = wm.keypose_job
        state.running, state.operator, state.progress, state.label = True, self.bl_idname, 0.0, job.label
        self._runner.start()
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 1000)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        runner = self._runner
        if event.type == 'ESC':
            runner.cancel_requested = True
        if event.type != 'TIMER' and event.type != 'ESC':
            return {'PASS_THROUGH'}
        state = runner.poll(context)
        wm = context.window_manager
        if runner.changed():  # redraw only when something moved
            wm.keypose_job.progress, wm.keypose_job.label = runner.fraction, runner.label
            wm.progress_update(int(1000 * runner.fraction))
            if context.workspace is not None:
                context.workspace.status_text_set(f"{runner.label}: {int(100 * runner.fraction)}%  (Esc to cancel)")
            for area in context.screen.areas if context.screen else ():
                area.tag_redraw()
        if state is None:
            return {'RUNNING_MODAL'}
        self._finish(context)
        wm.keypose_job.message = runner.message
        if state == 'FINISHED':
            self.report({'INFO'}, runner.message)
            return {'FINISHED'}
        self.report({'WARNING'} if state == 'CANCELLED' else {'ERROR'}, runner.message)
        return {'CANCELLED'}

    def _finish(self, context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        wm.keypose_job.running = False
        wm.keypose_job.operator = ""

    def cancel(self, context):
        if self._runner is not None:
            self._runner.cancel_requested = True
        self._finish(context)
