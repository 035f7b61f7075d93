"""Seeded mutation fuzzing of the other readers: result.npz, truth.npz and the reference camera.

Same rules as test_fuzz_annotations.py (tests/engine/fuzz.py): every case is accepted valid
or a clean EngineError; a mutation known to make the file invalid must be refused.
"""
import zipfile

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keypose.engine import results
from keypose.engine.camera_file import load_reference_camera
from keypose.engine.evaluate import load_truth
from keypose.engine.skeleton import J, JOINT_NAMES, L, default_limb_lengths

from tests.engine.fuzz import (NORMAL_CASES, SLOW_CASES, Totals, dumps, run_case, skip_unless_asked_for_slow,
                               text_mutation)

N = 6
NAN, INF = float("nan"), float("inf")


def valid_result(rng) -> dict:
    conf = rng.uniform(0, 1, (N, J))
    conf[rng.random((N, J)) < 0.2] = 0
    x2 = rng.uniform(0, 300, (N, J, 2))
    x2[conf == 0] = np.nan
    q = rng.normal(size=(N, L, 4))
    return {"joint_names": np.array(JOINT_NAMES), "joints_3d": rng.normal(size=(N, J, 3)), "joints_2d": x2,
            "confidence": conf, "annotated_frames": np.array([0, 3], np.int64),
            "link_quats": q / np.linalg.norm(q, axis=-1, keepdims=True), "root": rng.normal(size=(N, 3)),
            "scale": rng.uniform(50, 100, N), "status": rng.integers(0, 5, N),
            "keyframes_upper": np.array([0, 3]), "assign_upper": rng.integers(0, 2, N),
            "limb_lengths": default_limb_lengths(), "fps": np.float64(30), "first_frame": np.int64(0),
            "outlier": rng.random((N, J)) < 0.1}


def valid_truth(rng) -> dict:
    R = Rotation.random(N, random_state=int(rng.integers(1 << 30))).as_matrix()
    K = np.tile(np.array([[800.0, 0, 320], [0, 800, 180], [0, 0, 1]]), (N, 1, 1))
    return {"joint_names": np.array(JOINT_NAMES), "joints_cam": rng.normal(size=(N, J, 3)),
            "joints_cam_ref": rng.normal(size=(N, J, 3)), "joints_2d": rng.uniform(0, 300, (N, J, 2)),
            "joints_2d_ref": rng.uniform(0, 300, (N, J, 2)), "visible": rng.random((N, J)) < 0.8,
            "K": K, "R": R, "t": rng.normal(size=(N, 3)), "K_ref": K.copy(), "R_ref": R[::-1].copy(),
            "t_ref": rng.normal(size=(N, 3)), "feet_2d": rng.uniform(0, 300, (N, 2, 2)),
            "height_px": rng.uniform(100, 200, N), "fps": np.float64(30), "width": np.int64(640),
            "height": np.int64(360), "frames": np.arange(N), "person_height": np.float64(1.8)}


def _spoil(a: np.ndarray, rng, value) -> np.ndarray:
    a = np.array(a, np.float64, copy=True)
    a.flat[int(rng.integers(a.size))] = value
    return a


def array_mutation(arrays: dict, rng, required, never_nan, optional_ok=True):
    """One targeted mutation of a dict of arrays: (verdict, description)."""
    key = sorted(arrays)[int(rng.integers(len(arrays)))]
    a = np.asarray(arrays[key])
    kind = int(rng.integers(9))
    if kind == 0:
        del arrays[key]
        return ("invalid" if key in required else "valid" if optional_ok else "either"), f"{key} removed"
    if kind == 1 and a.dtype.kind == "f" and key in never_nan:
        arrays[key] = _spoil(a, rng, [NAN, INF, -INF][int(rng.integers(3))])
        return "invalid", f"{key} not finite"
    if kind == 2:
        arrays[key] = a.astype(str) if a.dtype.kind != "U" else np.arange(a.size)
        return "invalid", f"{key} as text"
    if kind == 3:
        arrays[key] = np.zeros(a.shape, complex) if rng.random() < 0.5 else np.zeros(a.shape + (2,))
        return "invalid", f"{key} complex or with an extra axis"
    if kind == 4 and a.ndim >= 1 and a.shape[-1] > 1:
        arrays[key] = a[..., :-1]
        # A list of frames one shorter can still be a valid list; every fixed axis cannot.
        return ("invalid" if a.ndim > 1 or a.shape[0] == N else "either"), f"{key} one short on its last axis"
    if kind == 5 and a.ndim >= 1 and a.shape[0] == N:
        arrays[key] = a[:-1]
        return "invalid", f"{key} one frame short"
    if kind == 6:
        arrays["z_extra"] = np.arange(3)
        return "valid", "unknown extra array"
    if kind == 7 and a.dtype.kind == "f" and a.ndim >= 1:
        arrays[key] = a.astype(np.float32)
        return "valid", f"{key} as float32"
    arrays[key] = np.array([None, 1], dtype=object)
    return "invalid", f"{key} a pickled object array"


def result_mutation(arrays: dict, rng):
    kind = int(rng.integers(4))
    if kind == 0:
        key, value, what = [("annotated_frames", np.array([0, N]), "annotated frame N"),
                            ("annotated_frames", np.array([-1]), "annotated frame -1"),
                            ("annotated_frames", np.array([2.5]), "annotated frame 2.5"),
                            ("confidence", _spoil(arrays["confidence"], rng, 1.5), "confidence 1.5"),
                            ("confidence", _spoil(arrays["confidence"], rng, -0.1), "confidence -0.1"),
                            ("link_quats", arrays["link_quats"] * 2, "quaternions not unit"),
                            ("scale", _spoil(arrays["scale"], rng, 0.0), "scale 0"),
                            ("status", np.full(N, 99), "status 99"), ("status", np.full(N, 1.5), "status 1.5"),
                            ("keyframes_upper", np.array([0, N + 5]), "keyframe beyond the end"),
                            ("assign_upper", np.full(N, 2), "assigned to a keyframe that is not there"),
                            ("limb_lengths", np.zeros(L), "limb lengths 0"), ("fps", np.float64(0), "fps 0"),
                            ("fps", np.array([30.0, 30.0]), "fps two numbers"),
                            ("joint_names", np.array(JOINT_NAMES[::-1]), "joint names reversed"),
                            ("joints_2d", np.where(np.isnan(arrays["joints_2d"]), 1.0, np.nan),
                             "2D NaN where confident")][int(rng.integers(16))]
        arrays[key] = value
        return "invalid", what
    if kind == 1:
        arrays["annotated_frames"] = np.array([0.0, 3.0])
        return "valid", "annotated frames as whole floats"
    return array_mutation(arrays, rng, results.REQUIRED, {"joints_3d", "link_quats", "root", "scale",
                                                          "confidence", "limb_lengths", "fps"})


def truth_mutation(arrays: dict, rng):
    if rng.random() < 0.3:
        K = arrays["K"].copy()
        K[int(rng.integers(N)), int(rng.integers(2)), :] = 0.0
        key, value, what = [("K", K, "focal length 0"),
                            ("R", arrays["R"] * 2, "R not a rotation"), ("R_ref", -arrays["R_ref"], "det R = -1"),
                            ("height_px", _spoil(arrays["height_px"], rng, -1.0), "height -1"),
                            ("width", np.float64(640.5), "width 640.5"), ("fps", np.float64(-30), "fps -30"),
                            ("visible", np.zeros((N, J - 1), bool), "visible one joint short"),
                            ("frames", np.arange(N) - 1, "frame -1")][int(rng.integers(8))]
        arrays[key] = value
        return "invalid", what
    return array_mutation(arrays, rng, ("joints_2d", "joints_cam"),
                          {"joints_cam", "joints_cam_ref", "joints_2d", "joints_2d_ref", "K", "R", "t", "K_ref",
                           "R_ref", "t_ref", "feet_2d", "height_px", "fps", "person_height", "joints_world"})


def write_npz(path, arrays: dict, rng) -> str:
    """Save, sometimes with the bytes damaged: the verdict override (or None) and a description."""
    np.savez_compressed(path, **arrays) if rng.random() < 0.5 else np.savez(path, **arrays)
    kind = int(rng.integers(10))
    data = bytearray(path.read_bytes())
    if kind == 0:
        path.write_bytes(bytes(data[:int(rng.integers(len(data)))]))
        return "invalid", "truncated"
    if kind == 1:
        for _ in range(int(rng.integers(1, 4))):
            i = int(rng.integers(len(data)))
            data[i] ^= 1 << int(rng.integers(8))
        path.write_bytes(bytes(data))
        return "either", "bits flipped"
    if kind == 2:
        np.save(path.with_suffix(".npy"), np.zeros(3))
        path.write_bytes(path.with_suffix(".npy").read_bytes())
        return "invalid", "a bare .npy"
    if kind == 3:
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("joints_3d.npy", b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': False, "
                                        b"'shape': (100000000000,), }" + b" " * 60 + b"\n")
        return "invalid", "a header claiming 10^11 values"
    return None, ""


def fuzz_npz(n_cases, seed, tmp_path, make, mutate, read, check):
    rng = np.random.default_rng(seed)
    totals = Totals()
    path = tmp_path / "f.npz"
    for case in range(n_cases):
        arrays = make(rng)
        verdict, what = mutate(arrays, rng)
        override, damage = write_npz(path, arrays, rng)
        if override == "invalid" or (override == "either" and verdict == "valid"):
            verdict = override
        run_case(totals, verdict, f"case {case}: {what} {damage}", lambda: read(path), check)
    return totals


def check_result(r):
    assert np.isfinite(np.asarray(r["joints_3d"], float)).all()
    n = r["joints_3d"].shape[0]
    ann = np.asarray(r["annotated_frames"])
    assert ((ann >= 0) & (ann < n)).all()
    if "confidence" in r:
        c = np.asarray(r["confidence"], float)
        assert ((c >= 0) & (c <= 1)).all()


def check_truth(t):
    n = t["joints_2d"].shape[0]
    assert np.isfinite(np.asarray(t["joints_2d"], float)).all() and t["joints_cam"].shape == (n, J, 3)
    if "K" in t:
        assert (np.asarray(t["K"])[:, 0, 0] > 0).all()


@pytest.mark.parametrize("name, make, mutate, read, check", [
    ("result.npz", valid_result, result_mutation, results.load, check_result),
    ("truth.npz", valid_truth, truth_mutation, load_truth, check_truth),
])
def test_fuzzed_npz_files_are_accepted_valid_or_clean_errors(tmp_path, name, make, mutate, read, check):
    fuzz_npz(NORMAL_CASES, 12, tmp_path, make, mutate, read, check).assert_clean(name)


@pytest.mark.slow
@pytest.mark.parametrize("name, make, mutate, read, check", [
    ("result.npz", valid_result, result_mutation, results.load, check_result),
    ("truth.npz", valid_truth, truth_mutation, load_truth, check_truth),
])
def test_fuzzed_npz_files_many(tmp_path, request, name, make, mutate, read, check):
    skip_unless_asked_for_slow(request)
    fuzz_npz(SLOW_CASES, 1212, tmp_path, make, mutate, read, check).assert_clean(name + " (slow)")


# ----------------------------------------------------------------------------- camera JSON
def valid_camera(rng) -> dict:
    R = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
    doc = {"K": [[900.0, 0, 320], [0, 900, 180], [0, 0, 1]], "R": R.tolist(), "t": rng.normal(size=3).tolist(),
           "width": 640, "height": 360}
    if rng.random() < 0.5:
        doc["K_main"] = [[800.0, 0, 320], [0, 800, 180], [0, 0, 1]]
    if rng.random() < 0.3:
        doc["R"] = [R.tolist()] * 4         # per frame
    return doc


def camera_mutation(doc: dict, rng):
    key = ["K", "R", "t", "width", "height", "K_main"][int(rng.integers(6))]
    bad = {"K": [[[0.0, 0, 320], [0, 900, 180], [0, 0, 1]], [[NAN, 0, 0], [0, 1, 0], [0, 0, 1]], [[1, 2], [3, 4]],
                 [["900", 0, 0], [0, 900, 0], [0, 0, 1]], [[True, 0, 0], [0, True, 0], [0, 0, 1]], "K", None,
                 [[10 ** 400, 0, 0], [0, 1, 0], [0, 0, 1]], [[1, 0, 0], [0, 1], [0, 0, 1]]],
           "R": [np.eye(3).tolist()[:2], (2 * np.eye(3)).tolist(), (-np.eye(3)).tolist(), [np.eye(3).tolist()] * 3,
                 [[INF, 0, 0], [0, 1, 0], [0, 0, 1]], "identity", 5],
           "t": [[0, 0], [0, 0, 0, 0], ["0", "0", "0"], [NAN, 0, 0], [[0, 0, 0]] * 3, None, {"x": 0}],
           "width": [640.5, 0, -640, True, "640", None, [640], 1e20, 10 ** 20],
           "height": [360.5, 0, -360, False, "360", [360], NAN],
           "K_main": [[[-800.0, 0, 0], [0, 800, 0], [0, 0, 1]], "K", [[1, 0], [0, 1]], 3]}[key]
    good = {"width": [640.0, 1920], "height": [360.0, 1080], "K_main": [None], "t": [[1, 2, 3]]}
    if key in good and rng.random() < 0.3:
        doc[key] = good[key][int(rng.integers(len(good[key])))]
        return "valid", f"{key} = {doc[key]!r}"
    if key in ("width", "height", "K_main") and rng.random() < 0.2:
        doc.pop(key, None)
        return "valid", f"{key} absent"
    if key in ("K", "R", "t") and rng.random() < 0.1:
        del doc[key]
        return "invalid", f"{key} absent"
    doc[key] = bad[int(rng.integers(len(bad)))]
    return "invalid", f"{key} = {doc[key]!r}"[:80]


def check_camera(cam):
    K, R, t = cam["ref"]
    assert K.shape == (4, 3, 3) and R.shape == (4, 3, 3) and t.shape == (4, 3)
    assert np.isfinite(K).all() and (K[:, 0, 0] > 0).all()
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-3) and (np.linalg.det(R) > 0).all()
    assert all(type(v) is int and v > 0 for v in cam["size"])


def fuzz_camera(n_cases, seed, tmp_path) -> Totals:
    rng = np.random.default_rng(seed)
    totals = Totals()
    path = tmp_path / "cam.json"
    read = lambda: load_reference_camera(path, 4, 0, (640, 360))   # noqa: E731
    for case in range(n_cases):
        doc = valid_camera(rng)
        if rng.random() < 0.2:
            data, verdict, what = text_mutation(rng, dumps(doc).replace('"K"', '"video": 0, "K"', 1))
        else:
            verdict, what = camera_mutation(doc, rng)
            data = dumps(doc)
        path.write_bytes(data if isinstance(data, bytes) else data.encode())
        run_case(totals, verdict, f"case {case}: {what}", read, check_camera)
    return totals


def test_fuzzed_camera_files_are_accepted_valid_or_clean_errors(tmp_path):
    fuzz_camera(NORMAL_CASES, 21, tmp_path).assert_clean("camera JSON")


@pytest.mark.slow
def test_fuzzed_camera_files_many(tmp_path, request):
    skip_unless_asked_for_slow(request)
    fuzz_camera(SLOW_CASES, 2121, tmp_path).assert_clean("camera JSON (slow)")
