"""Run by test_extension.py in a fresh headless Blender (the bpy wheel's Python):

    python install_extension.py -- ZIP REPO_DIR

installs the built zip into a temporary user extensions repository, enables it, runs one
operator and exits 0 only if everything worked (a real exit code, never 0 on failure).
"""
import sys
import traceback


def main(argv) -> int:
    zip_path, repo_dir = argv[argv.index("--") + 1:][:2]
    import bpy
    import addon_utils
    bpy.ops.wm.read_factory_settings(use_empty=True)
    prefs = bpy.context.preferences
    repo = prefs.extensions.repos.new(name="keypose_test", module="keypose_test",
                                      custom_directory=repo_dir, source='USER')
    bpy.ops.extensions.package_install_files(filepath=zip_path, repo=repo.module, enable_on_install=True)
    name = "bl_ext.keypose_test.keypose"
    loaded, enabled = addon_utils.check(name)
    print("loaded", loaded, "enabled", enabled)
    if not (loaded and enabled):
        return 1
    mod = sys.modules[name]
    print("module file", mod.__file__)
    scene = bpy.context.scene
    scene.keypose.use_custom_lengths = True
    scene.keypose.limb_lengths[0] = 9.0
    if bpy.ops.keypose.reset_lengths() != {'FINISHED'} or scene.keypose.limb_lengths[0] > 1.0:
        return 1
    import importlib
    importlib.import_module(name + ".engine.interpolate")   # the bundled engine imports (scipy)
    print("KEYPOSE_EXTENSION_OK")
    return 0


if __name__ == "__main__":
    try:
        code = main(sys.argv)
    except Exception:
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.exit(code)
