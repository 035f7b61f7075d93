"""Seeded mutation fuzzing of the annotation loader: every case is accepted valid or a clean EngineError.

The mutations are the issue's attack (issue 17) and more: every field given the wrong type,
a value out of range, the wrong length, NaN, booleans for numbers, strings for numbers,
numbers too big for a float, deep nesting, damaged bytes.  Each knows its verdict
(tests/engine/fuzz.py); the default run has 500+ cases, ``-m slow`` ten times more.
"""
import copy
import json

import numpy as np
import pytest

from keypose.engine import EngineError, annotations as A
from keypose.engine.skeleton import J, JOINT_NAMES, L, LINK_NAMES, default_limb_lengths

from tests.engine.fuzz import (NORMAL_CASES, SLOW_CASES, Totals, dumps, run_case, skip_unless_asked_for_slow,
                               text_mutation)

W, H = 640, 360
NAN, INF = float("nan"), float("inf")
BAD_NUMBERS = [None, True, False, "12", "", [], {}, [1], NAN, INF, -INF, 1e20, 10 ** 20, 10 ** 400]
BAD_POINTS = [["160", "58"], [True, False], [1, 2, 3], [1], [], "12", 12, {"x": 1}, [NAN, 1], [1, INF],
              [1e308, 1], [10 ** 400, 1], [-1e7, 5], [None, 5], [[1], [2]]]
GOOD_POINTS = [[0, 0], [W, H], [-W, -H], [2 * W, 2 * H], [160.25, 58], [1.0, 2]]


def valid_doc(rng) -> dict:
    ann = A.Annotations(image_size=(W, H), video="clip.mp4",
                        setup={"frame": 0, "head": (320.5, 40.25), "l_foot": (300.0, 330.0), "r_foot": (345.0, 331.5)})
    for frame in sorted(rng.choice(200, size=int(rng.integers(1, 6)), replace=False)):
        joints = rng.uniform(0, H, (J, 2))
        joints[rng.random(J) < 0.1] = np.nan
        parts = [["upper"], ["lower"], ["upper", "lower"]][int(rng.integers(3))]
        ann.set_keyframe(int(frame), joints, rng.choice([-1, 0, 1], L).astype(np.int8), parts)
    doc = A.to_dict(ann)
    if rng.random() < 0.5:
        doc["limb_lengths"] = {n: float(v) for n, v in zip(LINK_NAMES, default_limb_lengths(1.7))}
    return doc


def _pick(rng, seq):
    return seq[int(rng.integers(len(seq)))]


def _row(doc, rng):
    return _pick(rng, doc["keyframes"])


def mutate(doc: dict, rng):
    """One targeted mutation in place: (verdict, description)."""
    table = default_limb_lengths()
    row = _row(doc, rng)
    joint = _pick(rng, JOINT_NAMES)
    link = _pick(rng, LINK_NAMES)
    choices = [
        lambda: ("invalid", "version", doc.update(version=_pick(rng, [True, 1.0, "1", 2, 0, None, [1]]))),
        lambda: ("invalid", "format", doc.update(format=_pick(rng, ["other", None, 1, ["keypose-annotations"]]))),
        lambda: ("invalid", "image_size", doc.update(image_size=_pick(rng, [
            [320.7, 180.2], [0, H], [-W, H], [W], [W, H, 1], ["640", "360"], [True, H], [1e20, H],
            [10 ** 20, H], "640x360", {}, [NAN, H], [W, None]]))),
        lambda: ("valid", "image_size", doc.update(image_size=_pick(rng, [[float(W), float(H)], None]))),
        lambda: ("invalid", "joint_names", doc.update(joint_names=_pick(rng, [
            None, 5, "head", list(JOINT_NAMES[::-1]), list(JOINT_NAMES[:-1]), list(JOINT_NAMES) + ["nose"],
            [1] * J, [["head"]] * J]))),
        lambda: ("valid", "joint_names absent", doc.pop("joint_names")),
        lambda: ("invalid", "limb_lengths", doc.update(limb_lengths=_pick(rng, [
            [1, 2], "0.5", 3, {"neck-head": 1e308}, {"neck-head": 5e-324}, {"neck-head": -1.0},
            {"neck-head": 0}, {"neck-head": True}, {"neck-head": "0.2"}, {"neck-head": NAN},
            {"neck-head": INF}, {"neck-head": [0.2]}, {"pelvis-nose": 0.3}, {"neck-head": 10 ** 400},
            {n: float(v) * (1000.0 if n == link else 1.0) for n, v in zip(LINK_NAMES, table)},
            {n: float(v) * (0.001 if n == link else 1.0) for n, v in zip(LINK_NAMES, table)}]))),
        lambda: ("valid", "limb_lengths", doc.update(limb_lengths=_pick(rng, [
            None, {}, {"neck-head": 0.25}, {n: float(v) * 1000 for n, v in zip(LINK_NAMES, table)},
            {n: float(v) * (1.5 if n == link else 1.0) for n, v in zip(LINK_NAMES, table)}]))),
        lambda: ("invalid", "setup", doc.update(setup=_pick(rng, [[0, 1], "frame 0", 3, True]))),
        lambda: ("valid", "setup", doc.update(setup=None)),
        lambda: ("invalid", "setup frame", doc["setup"].update(frame=_pick(rng, [-1, 1.5, "0", True, 1e20, 10 ** 20,
                                                                                 None, NAN, [0]]))),
        lambda: ("invalid", "setup mark", doc["setup"].update({_pick(rng, A.SETUP_MARKS): _pick(rng, BAD_POINTS + [None])})),
        lambda: ("invalid", "setup mark missing", doc["setup"].pop(_pick(rng, ("frame",) + A.SETUP_MARKS))),
        lambda: ("invalid", "video", doc.update(video=_pick(rng, [5, ["a"], {"a": 1}, True]))),
        lambda: ("invalid", "keyframes", doc.update(keyframes=_pick(rng, [{}, "x", 3, True, {"frame": 1}]))),
        lambda: ("valid", "keyframes", doc.update(keyframes=_pick(rng, [None, []]))),
        lambda: ("invalid", "keyframe entry", doc["keyframes"].append(_pick(rng, [None, 3, "x", [], {}, {"joints": {}}]))),
        lambda: ("invalid", "frame", row.update(frame=_pick(rng, [1e20, 10 ** 20, 3.5, "3", True, None, -1, NAN,
                                                                   INF, [3], 10 ** 400, 2 ** 63]))),
        lambda: ("valid", "frame", row.update(frame=float(row["frame"]))),
        lambda: ("invalid", "frame twice", doc["keyframes"].append(copy.deepcopy(row))),
        lambda: ("invalid", "parts", row.update(parts=_pick(rng, [[], ["upper", "upper"], ["middle"], 7, [["upper"]],
                                                                   "both", ["upper", None], {"upper": 1}]))),
        lambda: ("valid", "parts", row.update(parts=_pick(rng, ["lower", "upper", None, ["lower", "upper"]]))),
        lambda: ("invalid", "joints", row.update(joints=_pick(rng, [[], [1, 2], "head", 3, True]))),
        lambda: ("valid", "joints", row.update(joints=_pick(rng, [None, {}]))),
        lambda: ("invalid", "joint", row["joints"].update({joint: _pick(rng, BAD_POINTS)})),
        lambda: ("valid", "joint", row["joints"].update({joint: _pick(rng, GOOD_POINTS + [None])})),
        lambda: ("invalid", "unknown joint", row["joints"].update({_pick(rng, ["nose", "", "Head", "0"]): [1, 2]})),
        lambda: ("invalid", "depth", row.update(depth=_pick(rng, [[], ["away"], "away", 1]))),
        lambda: ("valid", "depth", row.update(depth=_pick(rng, [None, {}]))),
        lambda: ("invalid", "depth flag", row.setdefault("depth", {}).update({link: _pick(rng, [
            ["away"], None, 1, -1, True, "up", "", "Away", {"a": 1}])})),
        lambda: ("valid", "depth flag", row.setdefault("depth", {}).update({link: _pick(rng, ["away", "toward"])})),
        lambda: ("invalid", "unknown link", row.setdefault("depth", {}).update({_pick(rng, ["neck-nose", "head-neck",
                                                                                           ""]): "away"})),
        # A later writer's optional fields (e.g. whether a depth flag was proposed or set).
        lambda: ("valid", "unknown keyframe field", row.update(depth_source={link: "proposed"})),
        lambda: ("valid", "unknown top-level field", doc.update(written_by={"tool": "x", "deep": [[[1]]]})),
    ]
    verdict, what, _ = choices[int(rng.integers(len(choices)))]()
    return verdict, what


def check_sane(ann: A.Annotations) -> None:
    """What an accepted file must be, whatever the mutation: the arrays the stages rely on."""
    K = len(ann.frames)
    assert ann.frames.dtype == np.int64 and ann.frames.shape == (K,)
    assert (np.diff(ann.frames) > 0).all() and (ann.frames >= 0).all()
    assert ann.joints.shape == (K, J, 2) and ann.joints.dtype == np.float64
    marked = np.isfinite(ann.joints)
    assert (marked[..., 0] == marked[..., 1]).all() and not np.isinf(ann.joints).any()
    if ann.image_size is not None:
        w, h = ann.image_size
        assert type(w) is int and type(h) is int and w > 0 and h > 0
        xy = np.where(marked, ann.joints, 0)
        assert (np.abs(xy[..., 0] - w / 2) <= 1.5 * w).all() and (np.abs(xy[..., 1] - h / 2) <= 1.5 * h).all()
    assert ann.depth.shape == (K, L) and set(np.unique(ann.depth)) <= {-1, 0, 1}
    assert len(ann.parts) == K and all(p and set(p) <= {"upper", "lower"} and len(set(p)) == len(p)
                                       for p in ann.parts)
    lengths = ann.lengths()
    ratio = lengths / default_limb_lengths()
    assert np.isfinite(lengths).all() and (lengths > 0).all() and ratio.max() / ratio.min() <= 9 + 1e-9
    if ann.setup is not None:
        assert type(ann.setup["frame"]) is int and ann.setup["frame"] >= 0
        assert all(np.isfinite(ann.setup[m]).all() for m in A.SETUP_MARKS)
    # What is accepted writes back to the same annotations.
    back = A.from_dict(json.loads(json.dumps(A.to_dict(ann))))
    assert back.frames.tolist() == ann.frames.tolist() and (back.depth == ann.depth).all()


def fuzz(n_cases: int, seed: int, tmp_path) -> Totals:
    rng = np.random.default_rng(seed)
    totals = Totals()
    path = tmp_path / "fuzz.json"
    for case in range(n_cases):
        doc = valid_doc(rng)
        if rng.random() < 0.15:  # damaged bytes, read from a file
            data, verdict, what = text_mutation(rng, dumps(doc))
            path.write_bytes(data if isinstance(data, bytes) else data.encode())
            run_case(totals, verdict, f"case {case}: {what}", lambda: A.load(path), check_sane)
            continue
        verdict, what = mutate(doc, rng)
        if rng.random() < 0.3:
            doc["x_note"] = "unknown fields are ignored"
        if rng.random() < 0.5:  # through the file reader, with its JSON parsing
            path.write_text(dumps(doc))
            run_case(totals, verdict, f"case {case}: {what}", lambda: A.load(path), check_sane)
        else:
            run_case(totals, verdict, f"case {case}: {what} (dict)", lambda: A.from_dict(doc, "doc"), check_sane)
    return totals


def test_fuzzed_annotation_files_are_accepted_valid_or_clean_errors(tmp_path):
    fuzz(NORMAL_CASES + 100, seed=17, tmp_path=tmp_path).assert_clean("annotations")


@pytest.mark.slow
def test_fuzzed_annotation_files_many(tmp_path, request):
    skip_unless_asked_for_slow(request)
    fuzz(SLOW_CASES, seed=1717, tmp_path=tmp_path).assert_clean("annotations (slow)")


@pytest.mark.parametrize("frame, ok", [(0, True), (89, True), (90, False), (500, False)])
def test_keyframes_outside_the_video_are_refused(frame, ok):
    doc = A.to_dict(A.Annotations(image_size=(W, H)))
    doc["keyframes"] = [{"frame": frame, "joints": {"head": [10, 10]}}]
    ann = A.from_dict(doc, "f.json")
    if ok:
        A.check_against_video(ann, 90, (W, H), "f.json")
    else:
        with pytest.raises(EngineError, match=rf"f\.json: keyframe {frame} is outside the video \(frames 0\.\.89"):
            A.check_against_video(ann, 90, (W, H), "f.json")
    with pytest.raises(EngineError, match=r"f\.json: image_size \[640, 360\] does not match the video's \[320, 180\]"):
        A.check_against_video(ann, 90, (320, 180), "f.json")


def test_many_keyframes_load_in_linear_time(tmp_path):
    # 40,000 keyframes took minutes with an insertion per keyframe; now one sort.
    rng = np.random.default_rng(0)
    frames = rng.permutation(40_000)
    doc = A.to_dict(A.Annotations(image_size=(W, H)))
    doc["keyframes"] = [{"frame": int(f), "joints": {"head": [1.5, 2.5]}, "depth": {"neck-head": "away"}}
                        for f in frames]
    path = tmp_path / "big.json"
    path.write_text(json.dumps(doc))
    ann = A.load(path)
    assert ann.frames.tolist() == list(range(40_000))
    assert (ann.joints[:, 0] == [1.5, 2.5]).all() and (ann.depth[:, LINK_NAMES.index("neck-head")] == 1).all()
