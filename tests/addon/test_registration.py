"""Registration: everything added is removed; the manifest and package layout are sound."""
import ast
import tomllib
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")

import keypose  # noqa: E402
from keypose.addon import operators, panels, properties, retarget_ui  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CLASSES = properties.CLASSES + operators.CLASSES + panels.CLASSES + retarget_ui.CLASSES
OURS = [c.__name__ for c in CLASSES]


def _registered():
    return sorted(n for n in dir(bpy.types) if n.startswith("KEYPOSE_"))


def test_register_unregister_register_leaves_nothing_behind():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for _ in range(2):
        keypose.register()
        assert all(c.is_registered for c in CLASSES)
        assert _registered() == sorted(n for n in OURS if not n.startswith("KEYPOSE_PG_"))
        assert hasattr(bpy.types.Scene, "keypose") and hasattr(bpy.types.WindowManager, "keypose_job")
        assert bpy.context.scene.keypose.alpha == pytest.approx(0.95)
        keypose.unregister()
        assert not any(c.is_registered for c in CLASSES)
        assert _registered() == []
        assert not hasattr(bpy.types.Scene, "keypose")
        assert not hasattr(bpy.types.WindowManager, "keypose_job")
        assert not hasattr(bpy.types.Scene, "keypose_retarget")
        with pytest.raises((AttributeError, RuntimeError, KeyError)):
            bpy.ops.keypose.reset_lengths()


def test_operators_follow_the_naming_and_have_descriptions():
    for cls in operators.CLASSES + tuple(c for c in retarget_ui.CLASSES if "_OT_" in c.__name__):
        assert cls.__name__.startswith("KEYPOSE_OT_")
        assert cls.bl_idname == "keypose." + cls.__name__[len("KEYPOSE_OT_"):]
        assert (cls.__doc__ or "").strip(), cls.__name__
        # each says when it can run (its own poll, or one shared with its sibling operators)
        assert any("poll" in base.__dict__ for base in cls.__mro__ if base.__module__ == cls.__module__), cls.__name__
        changes_data = cls.__name__ not in ("KEYPOSE_OT_learn_subject", "KEYPOSE_OT_render_verification",
                                            "KEYPOSE_OT_turntable",
                                            "KEYPOSE_OT_export_annotations", "KEYPOSE_OT_export_bvh",
                                            "KEYPOSE_OT_export_fbx", "KEYPOSE_OT_export_result")
        assert ('UNDO' in getattr(cls, "bl_options", set())) == changes_data, cls.__name__
    for cls in panels.CLASSES:
        assert cls.__name__.startswith(("KEYPOSE_PT_", "KEYPOSE_UL_"))
    for cls in properties.CLASSES:
        assert cls.__name__.startswith("KEYPOSE_PG_")
    # PropertyGroups come first so PointerProperty/CollectionProperty targets exist.
    assert properties.CLASSES[0].__name__ == "KEYPOSE_PG_keyframe"


def test_manifest_lists_existing_wheels_and_no_numpy():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["id"] == "keypose" and manifest["name"] == "Keypose Mocap"
    assert manifest["blender_version_min"] == "4.2.0"
    assert set(manifest["platforms"]) == {"linux-x64", "windows-x64", "macos-arm64", "macos-x64"}
    wheels = manifest["wheels"]
    assert not any("numpy" in w for w in wheels)
    for package in ("scipy", "opencv_python_headless"):
        for platform in ("manylinux", "win_amd64", "macosx_", "arm64"):
            assert any(Path(w).name.startswith(package + "-") and platform in w for w in wheels), (package, platform)
    for pattern in ("/tests/", "/scenes/", "/bench/"):
        assert pattern in manifest["build"]["paths_exclude_pattern"]


def test_package_imports_nothing_heavy_and_uses_relative_imports():
    tree = ast.parse((ROOT / "__init__.py").read_text())
    assert not [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    tree = ast.parse((ROOT / "addon" / "__init__.py").read_text())
    assert not [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    for path in [*(ROOT / "addon").glob("*.py"), *(ROOT / "runner").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0:
                assert node.module.split(".")[0] not in ("engine", "addon", "keypose"), f"{path.name}: {node.module}"
            if isinstance(node, ast.Import):
                assert all(a.name.split(".")[0] not in ("engine", "addon", "keypose") for a in node.names), path.name
