"""The panel's workflow on a synthetic scene, operator by operator, as a person would do it.

The person is the engine's simulated annotator (engine/annotate_sim.py): it says where the
set-up marks, joints and depth flags go; the test moves the markers there, as G would.
"""
import re

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from keypose.addon import armature, operators, tracks  # noqa: E402
from keypose.engine import annotate_sim, results, skeleton  # noqa: E402
from keypose.engine.annotations import SETUP_MARKS  # noqa: E402
from keypose.engine.skeleton import JOINT_INDEX, LINK_NAMES, LINKS  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("keypose_cache")     # shared: analyse() caches on disk


def place_setup(clip, truth):
    s = bpy.context.scene.keypose
    bpy.context.scene.frame_current = tracks.engine_to_scene_frame(clip, 0)
    assert bpy.ops.keypose.add_setup_tracks() == {'FINISHED'}
    assert s.setup_frame == 0
    marks = annotate_sim.setup_marks(truth, 0, seed=0)
    for m in SETUP_MARKS:
        tracks.set_marker(clip, tracks.setup_track_name(m), 0, marks[m])


def analysed(clip, truth, cache_dir):
    s = bpy.context.scene.keypose
    place_setup(clip, truth)
    s.cache_dir = str(cache_dir)
    assert bpy.ops.keypose.find_keyframes() == {'FINISHED'}
    return s


def annotate(clip, truth, frames):
    s = bpy.context.scene.keypose
    ann = annotate_sim.simulate(truth, frames, seed=2)
    for k, frame in enumerate(ann.frames):
        s.keyframe_index = [it.frame for it in s.keyframes].index(int(frame))
        assert operators.current_frame(bpy.context) == frame          # selecting moved the clip
        assert bpy.ops.keypose.add_joint_markers() == {'FINISHED'}
        assert tracks.marked_count(clip, int(frame)) == 15
        for j, name in enumerate(ann.joints[k]):
            tracks.set_marker(clip, tracks.joint_track_name(list(JOINT_INDEX)[j]), int(frame), ann.joints[k, j])
        s.keyframes[s.keyframe_index].depth = [int(v) for v in ann.depth[k]]
    return ann


def test_buttons_say_why_they_are_disabled(clip):
    with pytest.raises(RuntimeError, match="set-up marks"):
        bpy.ops.keypose.find_keyframes()
    with pytest.raises(RuntimeError, match="find the keyframes first"):
        bpy.ops.keypose.reconstruct()
    with pytest.raises(RuntimeError, match="reconstruct or load a result first"):
        bpy.ops.keypose.export_bvh(filepath="/tmp/never.bvh")
    with pytest.raises(RuntimeError, match="reference camera"):
        bpy.ops.keypose.render_verification()


def test_a_clip_that_does_not_load_is_reported(kp, tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"not a video")
    with pytest.raises(RuntimeError, match="broken.mp4"):
        bpy.ops.keypose.load_clip(filepath=str(bad))
    assert bpy.context.scene.keypose.clip is None


def test_learn_subject_checks_the_setup(clip, truth):
    place_setup(clip, truth)
    assert bpy.ops.keypose.learn_subject() == {'FINISHED'}
    tracks.set_marker(clip, tracks.setup_track_name("head"), 0, (-50.0, 10.0))   # off the image
    with pytest.raises(RuntimeError, match="head"):
        bpy.ops.keypose.learn_subject()


def test_find_keyframes_fills_the_list_and_keeps_markers(clip, truth, cache_dir):
    # a frame the person annotated before the analysis is never dropped
    tracks.set_marker(clip, tracks.joint_track_name("head"), 3, (100.0, 50.0))
    s = analysed(clip, truth, cache_dir)
    frames = [it.frame for it in s.keyframes]
    assert frames == sorted(frames) and 3 in frames
    assert any(it.upper for it in s.keyframes) and any(it.lower for it in s.keyframes)
    assert s.keyframes[frames.index(3)].kept
    assert s.beta_default > 0
    assert s.T_default == round(10 * float(truth["fps"]) / 25)         # the paper's T = 10 at 25 fps
    assert any(i.name.startswith("matrix_") for i in bpy.data.images)        # pictures in the Image Editor
    # the head marker of frame 3 is still there after a second analysis
    assert bpy.ops.keypose.find_keyframes() == {'FINISHED'}
    assert np.allclose(tracks.joints_at(clip, 3)[0], (100.0, 50.0), atol=1e-3)
    # ... and, being annotated and in the list, it is now a keyframe of the analysis itself
    item = next(it for it in s.keyframes if it.frame == 3)
    assert not item.kept and item.upper and item.lower
    # Any frame can be made a keyframe by hand: it joins the list, to be annotated.
    free = next(f for f in range(len(truth["frames"])) if f not in frames)
    bpy.context.scene.frame_current = tracks.engine_to_scene_frame(clip, free)
    assert bpy.ops.keypose.use_frame_as_keyframe() == {'FINISHED'}
    assert free in [it.frame for it in s.keyframes] and s.keyframes[s.keyframe_index].frame == free
    with pytest.raises(RuntimeError, match="already a keyframe"):
        bpy.ops.keypose.use_frame_as_keyframe()
    # Shared keyframes: one selection for both parts, never more frames, each chosen by both.
    chosen = {it.frame for it in s.keyframes if not it.kept}
    s.shared_keyframes = True
    try:
        assert bpy.ops.keypose.find_keyframes() == {'FINISHED'}
        shared = [it for it in s.keyframes if not it.kept]
        assert 0 < len(shared) <= len(chosen) and all(it.upper and it.lower for it in shared)
    finally:
        s.shared_keyframes = False


def test_propose_toggle_preview(clip, truth, cache_dir):
    s = analysed(clip, truth, cache_dir)
    key = [it.frame for it in s.keyframes if not it.kept]
    annotate(clip, truth, key[:-1])
    last = key[-1]
    s.keyframe_index = [it.frame for it in s.keyframes].index(last)
    assert bpy.ops.keypose.propose_joints() == {'FINISHED'}
    got = tracks.joints_at(clip, last)
    ok = np.isfinite(got).all(1)
    assert ok.sum() >= 10
    height = float(truth["height_px"][last])
    err = np.linalg.norm(got[ok] - truth["joints_2d"][last][ok], axis=1)
    assert np.median(err) < 0.2 * height, np.median(err)      # a proposal, not noise
    # fix it the way the person would, then look at the key pose and flip a link
    annotate(clip, truth, [last])
    assert bpy.ops.keypose.preview_lift() == {'FINISHED'}
    preview = bpy.data.objects[operators.PREVIEW_NAME]
    # the link most out of the image plane: its depth is clear of Taylor's clamping at 0
    cam = truth["joints_cam"][last]
    link = int(np.argmax(np.abs(cam[LINKS[:, 1], 2] - cam[LINKS[:, 0], 2])))
    p, c = LINKS[link]

    def depth_sign():
        bpy.context.view_layer.update()
        x = armature.joint_world_positions(preview)
        cam = x @ np.linalg.inv(armature.fixed_transform()[:3, :3]).T     # back to the camera frame
        return np.sign(cam[c, 2] - cam[p, 2])

    before = s.keyframes[s.keyframe_index].depth[link]
    assert depth_sign() == before
    assert bpy.ops.keypose.toggle_depth(link=LINK_NAMES[link]) == {'FINISHED'}
    assert s.keyframes[s.keyframe_index].depth[link] == -before
    assert depth_sign() == -before                                    # the preview followed the toggle
    assert bpy.ops.keypose.toggle_depth(link=LINK_NAMES[link], unset=True) == {'FINISHED'}
    assert s.keyframes[s.keyframe_index].depth[link] == 0             # back to "not known"
    assert bpy.ops.keypose.toggle_depth(link=LINK_NAMES[link]) == {'FINISHED'}
    assert s.keyframes[s.keyframe_index].depth[link] == 1             # unset -> away, as before
    s.use_custom_lengths = True
    s.limb_lengths[0] = 3.0
    assert bpy.ops.keypose.reset_lengths() == {'FINISHED'}
    assert not s.use_custom_lengths
    assert np.allclose(s.limb_lengths, skeleton.default_limb_lengths(), rtol=1e-6)   # the table


def test_reconstruct_keys_the_result_and_exports(clip, truth, cache_dir, tmp_path):
    s = analysed(clip, truth, cache_dir)
    key = [it.frame for it in s.keyframes if not it.kept]
    annotate(clip, truth, key[:-1])
    s.result_path = str(tmp_path / "result.npz")
    with pytest.raises(RuntimeError, match=f"without annotation: \\[{key[-1]}\\]"):
        bpy.ops.keypose.reconstruct()
    annotate(clip, truth, [key[-1]])
    assert bpy.ops.keypose.reconstruct() == {'FINISHED'}
    result = results.load(tmp_path / "result.npz")
    # The batch's run path: its first frame and the world arrays (the scene's camera is seen).
    assert int(result["first_frame"]) == 0 and result["joints_world"].shape == result["joints_3d"].shape
    obj = bpy.data.objects[armature.ARMATURE_NAME]
    # World placement (the default with world arrays): the armature walks on joints_world (m).
    for row in (0, len(result["joints_3d"]) // 2, len(result["joints_3d"]) - 1):
        bpy.context.scene.frame_set(tracks.engine_to_scene_frame(clip, row))
        assert np.abs(armature.joint_world_positions(obj) - result["joints_world"][row]).max() < 1e-3

    assert bpy.ops.keypose.export_result(filepath=str(tmp_path / "copy.npz")) == {'FINISHED'}
    assert np.array_equal(results.load(tmp_path / "copy.npz")["joints_3d"], result["joints_3d"])
    assert bpy.ops.keypose.export_bvh(filepath=str(tmp_path / "motion.bvh")) == {'FINISHED'}
    bvh = (tmp_path / "motion.bvh").read_text()
    assert len(re.findall(r"^\s*(ROOT|JOINT) ", bvh, re.M)) == 15
    assert int(re.search(r"Frames:\s*(\d+)", bvh).group(1)) == len(result["joints_3d"])
    assert bpy.ops.keypose.export_fbx(filepath=str(tmp_path / "motion.fbx")) == {'FINISHED'}
    assert (tmp_path / "motion.fbx").stat().st_size > 10000
