"""Load the repository root as the package ``keypose``, the way Blender loads the extension.

The add-on's modules import the engine relatively (``from ..engine import ...``), so they work
only inside ``keypose``.  The batch and demo entry points, the benchmarks and the tests run
from a checkout, where ``addon`` is a top-level folder: they call :func:`load` first.
Standard library only, and no relative import: this runs before the package exists.
"""
import importlib
import importlib.util
import sys
from pathlib import Path

NAME = "keypose"
ROOT = Path(__file__).resolve().parents[1]


def load(module: str = ""):
    """Import the repository as ``keypose`` (once) and return ``keypose.<module>``.

    Parameters
    ----------
    module : str
        Dotted name inside the package, e.g. ``"addon.batch"``; empty for the package.
    """
    if NAME not in sys.modules:
        spec = importlib.util.spec_from_file_location(NAME, ROOT / "__init__.py",
                                                      submodule_search_locations=[str(ROOT)])
        package = importlib.util.module_from_spec(spec)
        sys.modules[NAME] = package
        spec.loader.exec_module(package)
    return importlib.import_module(f"{NAME}.{module}") if module else sys.modules[NAME]
