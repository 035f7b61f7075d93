"""The panel's proposed depth flags (issue 12 item 3), in Blender background mode.

Proposing fills the flags the person has not set, each with the prior's probability; the
doubtful ones are drawn for the person; toggling a flag marks it set; the annotation JSON
keeps which flags were proposed and which set, and a reload restores both.
"""
import json
import types

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from keypose.addon import depth_ops, panels, tracks  # noqa: E402
from keypose.engine import annotate_sim, annotations  # noqa: E402
from keypose.engine.prior.propose import DOUBTFUL  # noqa: E402
from keypose.engine.skeleton import LINK_NAMES, LINKS  # noqa: E402

FRAMES = (0, 20, 40, 60, 80, 100)


class RecordingLayout:
    """A headless layout that records (kind, text, alert) of every label and button drawn."""

    def __init__(self, log, alert=False):
        self.log, self.alert, self.enabled = log, alert, True

    def __getattr__(self, name):
        return lambda *a, **k: RecordingLayout(self.log, self.alert)

    def label(self, text="", **kw):
        self.log.append(("label", text, self.alert))

    def operator(self, idname, text=None, **kw):
        self.log.append(("button", text if text is not None else idname, self.alert))
        return types.SimpleNamespace()

    def prop(self, *a, **k):
        return None

    def template_list(self, *a, **k):
        return None


def _draw_annotate():
    log = []
    panels.KEYPOSE_PT_annotate.draw(types.SimpleNamespace(layout=RecordingLayout(log)), bpy.context)
    return log


@pytest.fixture
def annotated(clip, truth):
    """Every joint clicked on FRAMES, no depth flag set: what the person has before proposing."""
    s = bpy.context.scene.keypose
    ann = annotate_sim.simulate(truth, list(FRAMES), seed=3, setup_frame=0)
    ann.depth[:] = 0
    tracks.write_annotations(clip, s, ann)
    s.keyframe_index = [it.frame for it in s.keyframes].index(FRAMES[1])
    return s


def _out_of_plane(truth, frame):
    cam = truth["joints_cam"][frame]
    v = cam[LINKS[:, 1]] - cam[LINKS[:, 0]]
    return np.degrees(np.arcsin(np.abs(v[:, 2]) / np.linalg.norm(v, axis=1)))


def test_proposing_fills_the_flags_with_probabilities_and_marks_the_doubtful(annotated, truth):
    s = annotated
    item = s.keyframes[s.keyframe_index]
    assert bpy.ops.keypose.propose_depth() == {'FINISHED'}
    assert all(v != 0 for v in item.depth) and all(item.proposed)
    assert all(0.5 <= p <= 1.0 for p in item.probability)      # the flag chosen is the likelier
    others = [it for it in s.keyframes if it.frame != item.frame]
    assert all(v == 0 for it in others for v in it.depth)     # only the current keyframe
    assert bpy.ops.keypose.propose_depth(all_keyframes=True) == {'FINISHED'}
    # Against the scene's truth: links clearly out of the image plane get the true flag.
    right, total = 0, 0
    for it in s.keyframes:
        true = annotate_sim.depth_flags(truth["joints_cam"][it.frame][None])[0]
        clear = _out_of_plane(truth, it.frame) > 30
        right += int((np.array(it.depth)[clear] == true[clear]).sum())
        total += int(clear.sum())
    assert total >= 10 and right / total >= 0.75, (right, total)
    # The panel: each link says "proposed p"; the doubtful ones (and only they) in red.
    log = _draw_annotate()
    rows = [(t, a) for kind, t, a in log if kind == "label" and t.startswith("proposed ")]
    assert len(rows) == len(LINK_NAMES)
    for k, (text, alert) in enumerate(rows):
        assert text == f"proposed {item.probability[k]:.2f}"
        assert alert == (item.probability[k] < DOUBTFUL)
    n_doubtful = len(depth_ops.doubtful_links(item))
    assert any(t.startswith(f"{n_doubtful} doubtful") for _, t, _ in log) == (n_doubtful > 0)


def test_a_set_flag_is_kept_marked_set_and_survives_the_json(annotated, truth, tmp_path):
    s = annotated
    item = s.keyframes[s.keyframe_index]
    frame = item.frame
    # The person sets the left knee's flag to the wrong side before asking for proposals.
    knee = LINK_NAMES.index("l_knee-l_ankle")
    assert bpy.ops.keypose.toggle_depth(link=LINK_NAMES[knee]) == {'FINISHED'}      # unset -> away
    true = annotate_sim.depth_flags(truth["joints_cam"][frame][None])[0]
    if true[knee] == 1:
        assert bpy.ops.keypose.toggle_depth(link=LINK_NAMES[knee]) == {'FINISHED'}  # -> toward
    chosen = item.depth[knee]
    assert bpy.ops.keypose.propose_depth(all_keyframes=True) == {'FINISHED'}
    assert item.depth[knee] == chosen and not item.proposed[knee]               # the person's flag wins
    assert sum(item.proposed) == len(LINK_NAMES) - 1
    # Toggling a proposed flag makes it the person's.
    other = (knee + 1) % len(LINK_NAMES)
    before = item.depth[other]
    assert bpy.ops.keypose.toggle_depth(link=LINK_NAMES[other]) == {'FINISHED'}
    assert item.depth[other] == -before and not item.proposed[other]
    log = _draw_annotate()
    assert sum(1 for kind, t, _ in log if kind == "label" and t == "set") == 2
    probability, depth = list(item.probability), list(item.depth)

    path = tmp_path / "ann.json"
    assert bpy.ops.keypose.export_annotations(filepath=str(path)) == {'FINISHED'}
    row = next(r for r in json.loads(path.read_text())["keyframes"] if r["frame"] == frame)
    assert set(row["proposed"]) == set(LINK_NAMES) - {LINK_NAMES[knee], LINK_NAMES[other]}
    assert set(row["probability"]) == set(row["proposed"])
    assert all(abs(row["probability"][n] - probability[LINK_NAMES.index(n)]) < 1e-4 for n in row["proposed"])

    # A fresh keyframe list (as in another .blend) loaded from the file: both kinds restored.
    s.keyframes.clear()
    assert bpy.ops.keypose.import_annotations(filepath=str(path)) == {'FINISHED'}
    back = next(it for it in s.keyframes if it.frame == frame)
    assert list(back.depth) == depth
    assert [bool(v) for v in back.proposed] == [n in row["proposed"] for n in LINK_NAMES]
    assert back.depth[knee] == chosen and back.depth[other] == -before
    assert np.allclose(np.array(back.probability)[list(back.proposed)],
                       np.array(probability)[list(back.proposed)], atol=1e-4)
    ann = annotations.load(path)
    assert ann.proposed[frame] == tuple(row["proposed"])


def test_an_unreadable_prior_is_named_and_leaves_the_flags(annotated, monkeypatch, tmp_path):
    s = annotated
    item = s.keyframes[s.keyframe_index]
    bad = tmp_path / "pose_prior.npz"
    bad.write_bytes(b"not a prior")
    from keypose.engine.prior import model
    monkeypatch.setattr(model, "DEFAULT_PATH", bad)
    with pytest.raises(RuntimeError, match="pose_prior.npz"):
        bpy.ops.keypose.propose_depth()
    assert all(v == 0 for v in item.depth) and not any(item.proposed)
