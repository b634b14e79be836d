"""Entry point behind ``./penumbra demo`` and ``./penumbra bake ...``.

Runs with the project's virtual environment (bpy as a module, no Blender
executable): loads the repo root as the package ``penumbra``, imports bpy,
registers the extension as Blender would, then hands the remaining
arguments to ``penumbra.dev.demo.main`` or ``penumbra.ui.cli.main`` (bake, merge)
and exits with the code they return.

    python tools/launch.py demo [args]
    python tools/launch.py bake [args]
    python tools/launch.py merge [args]
"""
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

COMMANDS = {"demo": "dev.demo", "bake": "ui.cli", "merge": "ui.cli"}  # command -> module of the package
KEEP_COMMAND = {"merge"}  # ui.cli's main tells merge from bake by its first argument
USAGE = "usage: launch.py {demo|bake|merge} [arguments]"


def _fail(message: str) -> int:
    print(f"penumbra: {message}", file=sys.stderr)
    return 1


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        print(USAGE, file=sys.stderr)
        return 2
    command, args = argv[0], argv[1:]
    try:
        import bpy  # noqa: F401  (Blender as a module; must come first)
    except ImportError as e:
        return _fail(f"cannot import bpy ({e}); run through ./penumbra, which sets up .venv")
    try:
        from package_loader import load_package

        penumbra = load_package()
        penumbra.register()
        import importlib

        module = importlib.import_module(f"penumbra.{COMMANDS[command]}")
        entry = module.main
    except Exception as e:  # one line, not a traceback: the user ran a command
        return _fail(f"cannot load the {command!r} command: {type(e).__name__}: {e}")
    try:
        code = entry([command, *args] if command in KEEP_COMMAND else args)
    finally:
        # Blender 4.2's bpy module crashes at interpreter exit while the
        # add-on's classes are still registered: unregister first, as
        # Blender itself does when it quits.
        try:
            penumbra.unregister()
        except Exception:
            pass
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
