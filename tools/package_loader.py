"""Load the repository root as the Python package ``penumbra``.

The repo root is the extension package itself, whatever its folder is called;
Blender's extension platform imports it as ``bl_ext.<repo>.penumbra``, and
tests and command-line tools import it under the fixed name ``penumbra``.
Everything inside uses relative imports, so either name works. Used by
``tools/launch.py`` and (once the lead switches it) ``tests/conftest.py``.
"""
import importlib.util
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def load_package(name: str = "penumbra", root: pathlib.Path = ROOT):
    """Import ``root/__init__.py`` as package ``name`` (once) and return it."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(
        name, pathlib.Path(root) / "__init__.py", submodule_search_locations=[str(root)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]  # no half-initialised package left behind
        raise
    return module
