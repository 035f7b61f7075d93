"""Annotations survive the clip tracks, a .blend save + reopen, and the JSON file."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from keypose.addon import tracks  # noqa: E402
from keypose.engine import annotate_sim, annotations  # noqa: E402


def simulated(truth, frames=(0, 12, 30)):
    return annotate_sim.simulate(truth, list(frames), seed=1, setup_frame=int(frames[0]),
                                 parts=None)


def assert_same(a, b, atol=1e-3):
    assert np.array_equal(a.frames, b.frames)
    assert np.allclose(a.joints, b.joints, atol=atol, equal_nan=True)
    assert np.array_equal(np.isnan(a.joints), np.isnan(b.joints))
    assert np.array_equal(a.depth, b.depth)
    assert [sorted(p) for p in a.parts] == [sorted(p) for p in b.parts]
    assert a.setup["frame"] == b.setup["frame"]
    for m in annotations.SETUP_MARKS:
        assert np.allclose(a.setup[m], b.setup[m], atol=atol)


def test_pixel_and_frame_conventions(clip, truth):
    w, h = int(truth["width"]), int(truth["height"])
    assert tuple(clip.size) == (w, h)
    # engine pixels: (0, 0) is the centre of the top-left pixel, as image arrays index them;
    # Blender's co runs from the image's bottom-left corner (0, 0) to its top-right one (1, 1)
    assert tracks.to_co((0.0, 0.0), (w, h)) == pytest.approx((0.5 / w, 1.0 - 0.5 / h))
    assert tracks.to_co(((w - 1) / 2, (h - 1) / 2), (w, h)) == pytest.approx((0.5, 0.5))
    assert tracks.to_co((-0.5, -0.5), (w, h)) == pytest.approx((0.0, 1.0))
    assert tracks.to_pixels(tracks.to_co((12.25, 80.5), (w, h)), (w, h)) == pytest.approx((12.25, 80.5))
    # engine row 0 is clip frame 1, which Blender reads from the first image
    assert tracks.to_clip_frame(clip, 0) == 1
    bpy.context.scene.frame_current = clip.frame_start + 7
    from keypose.addon import operators
    assert operators.current_frame(bpy.context) == 7


def test_an_image_sequence_runs_at_the_scene_frame_rate(clip):
    """A sequence has no rate of its own (Blender reports 0): the scene's, with its base."""
    assert clip.fps == 0
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.001          # NTSC 29.97
    assert tracks.clip_fps(clip, scene) == pytest.approx(30 / 1.001)
    scene.render.fps_base = 1.0


def test_tracks_round_trip_and_blend_reopen(clip, truth, tmp_path):
    s = bpy.context.scene.keypose
    ann = simulated(truth)
    ann.joints[1, 3] = np.nan                       # a joint not marked yet stays unmarked
    tracks.write_annotations(clip, s, ann)
    assert tracks.marked_count(clip, 12) == 14 and tracks.marked_count(clip, 0) == 15
    assert_same(tracks.read_annotations(clip, s), ann)

    path = tmp_path / "annotated.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.context.scene.keypose.clip is None
    bpy.ops.wm.open_mainfile(filepath=str(path))
    s = bpy.context.scene.keypose
    assert_same(tracks.read_annotations(s.clip, s), ann)


def test_json_export_import_with_backup(clip, truth, tmp_path):
    s = bpy.context.scene.keypose
    ann = simulated(truth)
    ann.limb_lengths = ann.lengths() * 1.1
    tracks.write_annotations(clip, s, ann)
    out = tmp_path / "ann.json"
    assert bpy.ops.keypose.export_annotations(filepath=str(out)) == {'FINISHED'}
    back = annotations.load(out)
    assert_same(back, ann)
    assert np.allclose(back.limb_lengths, ann.limb_lengths)
    # a changed annotation saved again keeps the old file as a backup
    bpy.context.scene.frame_current = clip.frame_start + 12
    tracks.set_marker(clip, tracks.joint_track_name("head"), 12, (5.0, 6.0))
    assert bpy.ops.keypose.export_annotations(filepath=str(out)) == {'FINISHED'}
    assert len(list(tmp_path.glob("ann.json.*.bak"))) == 1
    assert annotations.load(out).joints[1, 0] == pytest.approx((5.0, 6.0), abs=1e-3)

    # import into an empty scene gives the same annotations back
    clip_path = bpy.path.abspath(clip.filepath)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.keypose.load_clip(filepath=clip_path)
    assert bpy.ops.keypose.import_annotations(filepath=str(out)) == {'FINISHED'}
    s = bpy.context.scene.keypose
    assert_same(tracks.read_annotations(s.clip, s), annotations.load(out))
    assert s.use_custom_lengths


def test_import_of_a_broken_file_reports_and_keeps_markers(clip, truth, tmp_path):
    s = bpy.context.scene.keypose
    ann = simulated(truth)
    tracks.write_annotations(clip, s, ann)
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "keypose-annotations", "version": 1, "keyframes": [{"frame": 3, '
                   '"joints": {"nose": [1, 2]}}]}')
    with pytest.raises(RuntimeError, match="unknown joint"):
        bpy.ops.keypose.import_annotations(filepath=str(bad))
    assert_same(tracks.read_annotations(clip, s), ann)
