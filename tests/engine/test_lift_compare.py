"""The report's old-lift series is computed once per result file (runner.lift_compare)."""
import numpy as np

from keypose.runner import lift_compare


def test_an_unchanged_result_reuses_the_taylor_series(tmp_path, monkeypatch):
    calls = []

    def fake(result, analysis, annotations, truth, *, solver, fps, finish=None):
        calls.append(1)
        return {lift_compare.TAYLOR_REFINED: np.arange(4.0) + len(calls)}

    monkeypatch.setattr(lift_compare, "taylor_per_frame", fake)
    result = tmp_path / "result.npz"
    result.write_bytes(b"first result")
    truth = {"joints_cam": np.zeros((4, 15, 3))}
    cache = tmp_path / "cache" / "lift_compare.npz"
    args = (cache, result, {}, None, None, truth)
    a = lift_compare.cached_taylor_per_frame(*args, solver="lsq", fps=30.0)
    b = lift_compare.cached_taylor_per_frame(*args, solver="lsq", fps=30.0)
    assert len(calls) == 1 and np.array_equal(a[lift_compare.TAYLOR_REFINED], b[lift_compare.TAYLOR_REFINED])
    result.write_bytes(b"another result")                 # a new reconstruction: computed again
    c = lift_compare.cached_taylor_per_frame(*args, solver="lsq", fps=30.0)
    assert len(calls) == 2 and c[lift_compare.TAYLOR_REFINED][0] == 2.0
    lift_compare.cached_taylor_per_frame(*args, solver="paper", fps=30.0)   # another solver too
    assert len(calls) == 3
    lift_compare.cached_taylor_per_frame(*args, solver="paper", fps=30.0, finish_key="contact_fit=False")
    assert len(calls) == 4                                # another world step after the 3D stage


def test_the_plots_put_each_new_series_beside_its_old_one():
    err = {"refined": np.ones(5), "keyframe interpolation only": np.full(5, 2.0),
           lift_compare.TAYLOR_REFINED: np.full(5, 3.0), lift_compare.TAYLOR_INTERPOLATION: np.full(5, 4.0)}
    groups = lift_compare.plot_groups(err)
    assert [[float(v[0]) for _, v in series] for _, series in groups] == [[1.0, 3.0], [2.0, 4.0]]
    assert all(label in ("MAP lift (new)", "Taylor lift (old)") for _, s in groups for label, _ in s)
    only = {"refined": np.ones(5)}
    assert lift_compare.plot_groups(only) == [("PA-MPJPE per frame", list(only.items()))]
