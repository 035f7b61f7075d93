"""Load the repository as the package ``keypose``, the way Blender loads the extension.

Engine tests then ``from keypose.engine import ...`` with no bpy; add-on tests import bpy.
Scenes built once per session are shared through the ``scene_*`` fixtures.
"""
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if "keypose" not in sys.modules:
    spec = importlib.util.spec_from_file_location(
        "keypose", ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["keypose"] = module
    spec.loader.exec_module(module)
# scenes/ and bench/ are not part of the extension; they import the engine absolutely.
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
