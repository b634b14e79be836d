"""Make the repository root importable as the package ``penumbra``.

The repo root is the extension package itself, whatever its folder is called,
so tests load it under a fixed name (``tools/package_loader.py``), the way
Blender's extension platform loads it under ``bl_ext.<repo>.penumbra``.
"""
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tools"))

from package_loader import load_package  # noqa: E402

load_package()


def pytest_sessionfinish(session, exitstatus):
    """Leave Blender as the tests found it: Blender 4.2's bpy module crashes
    at interpreter exit while the add-on's classes are still registered (the
    launcher, ``tools/launch.py``, unregisters for the same reason), and the
    in-process command-line tests register the add-on."""
    bpy = sys.modules.get("bpy")
    if bpy is not None and hasattr(bpy.types.Scene, "penumbra"):
        sys.modules["penumbra"].unregister()
