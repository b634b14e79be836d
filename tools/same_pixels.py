"""Do two versions of Penumbra bake the same pixels?

Bakes the demo scene (Fig. 7: lightmaps in shadow, per-light and irradiance
modes, and the camera pass) and the room benchmark's scene (irradiance and
shadow lightmaps) with the code at a git commit (unpacked with ``git
archive`` into a temporary folder, each side with its own ``bench/`` scene
builders) and with the working tree, each in a fresh Python process, through
the Python API; then compares every array's bytes and every image file's
bytes (stats files hold timings and are left out, as are the write times
image files carry: OpenEXR's ``capDate`` and PNG's ``tIME``). Prints one
line per case and exits 0 when all are the same, 1 otherwise.

    .venv/bin/python tools/same_pixels.py --commit 3c00626
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import pathlib
import re
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- one side (a child process)


def _load(tree: pathlib.Path):
    import bpy  # noqa: F401  (first: the package's modules expect Blender loaded)

    spec = importlib.util.spec_from_file_location("penumbra", tree / "__init__.py",
                                                  submodule_search_locations=[str(tree)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["penumbra"] = module
    spec.loader.exec_module(module)
    return module


def _first_module(*names):
    for name in names:
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    raise ImportError(f"none of {names}")


def child(tree: pathlib.Path, out: pathlib.Path, demo_res: int, room_res: int) -> None:
    import numpy as np

    _load(tree)
    import bpy

    from penumbra import api

    demo = _first_module("penumbra.dev.demo", "penumbra.operators.demo")

    def bake(case, fn, *args, **settings):
        """``fn(*args)`` (an API bake) writing into its own folder; its arrays saved."""
        folder = out / case
        folder.mkdir(parents=True)
        result = fn(*args, settings=api.BakeSettings(workers=1, **settings), write=True, output_dir=str(folder))
        np.savez(out / f"{case}.npz", **{k.replace("/", "|"): v for k, v in result.arrays.items()})

    demo.build_fig7_scene()
    bake("demo_shadow", api.bake_lightmaps, ["Floor"], resolution=demo_res, seed=1)
    bake("demo_irradiance", api.bake_lightmaps, ["Floor"], mode="irradiance", resolution=demo_res, seed=2)
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 64, 48, 100
    bake("demo_camera", api.bake_camera_pass, None, seed=3)

    sys.path.insert(0, str(tree / "bench"))
    room_scene = importlib.import_module("room_scene")
    names = room_scene.build_room()
    bake("room_irradiance", api.bake_lightmaps, names, mode="irradiance", resolution=room_res)
    bake("room_shadow_per_light", api.bake_lightmaps, names, per_light=True, resolution=room_res, seed=4)


# ---------------------------------------------------------------- comparing


def _run_side(tree: pathlib.Path, out: pathlib.Path, args) -> None:
    cmd = [sys.executable, __file__, "--child", str(tree), str(out), "--demo-res", str(args.demo_res),
           "--room-res", str(args.room_res)]
    subprocess.run(cmd, check=True, cwd=str(tree))


_EXR_DATE = re.compile(rb"capDate\x00string\x00\x13\x00\x00\x00.{19}", re.S)


def _without_write_time(data: bytes) -> bytes:
    """The file's bytes with the time it was written blanked: OpenEXR's
    ``capDate`` attribute, PNG's ``tIME`` chunk (its data and CRC)."""
    data = _EXR_DATE.sub(lambda m: m.group(0)[:-19] + b"0" * 19, data)
    i = data.find(b"tIME")
    if data.startswith(b"\x89PNG") and i > 0:
        data = data[:i + 4] + b"\x00" * 11 + data[i + 15:]
    return data


def _same_file(a: pathlib.Path, b: pathlib.Path) -> bool:
    return _without_write_time(a.read_bytes()) == _without_write_time(b.read_bytes())


def compare(a: pathlib.Path, b: pathlib.Path) -> tuple[list, bool]:
    import numpy as np

    lines, same = [], True
    for npz in sorted(a.glob("*.npz")):
        case = npz.stem
        left, right = np.load(npz), np.load(b / npz.name)
        keys_same = sorted(left.files) == sorted(right.files)
        arrays_same = keys_same and all(
            left[k].dtype == right[k].dtype and left[k].shape == right[k].shape
            and left[k].tobytes() == right[k].tobytes()
            for k in left.files)
        files = sorted(p.name for p in (a / case).iterdir() if not p.name.endswith(".json"))
        other = sorted(p.name for p in (b / case).iterdir() if not p.name.endswith(".json"))
        files_same = files == other and all(_same_file(a / case / f, b / case / f) for f in files)
        same &= arrays_same and files_same
        lines.append(f"{case:24s} {len(left.files):2d} arrays {'same' if arrays_same else 'DIFFERENT'}, "
                     f"{len(files):2d} image files {'same bytes' if files_same else 'DIFFERENT'}")
    return lines, same


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--commit", default="3c00626", help="the version to compare the working tree with")
    p.add_argument("--demo-res", type=int, default=48, help="demo lightmap resolution")
    p.add_argument("--room-res", type=int, default=32, help="room lightmap resolution")
    p.add_argument("--child", nargs=2, metavar=("TREE", "OUT"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        child(pathlib.Path(args.child[0]), pathlib.Path(args.child[1]), args.demo_res, args.room_res)
        return 0
    with tempfile.TemporaryDirectory(prefix="penumbra-same-pixels-") as tmp:
        tmp = pathlib.Path(tmp)
        old = tmp / "tree"
        old.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.commit],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
        for side, tree in (("old", old), ("new", ROOT)):
            label = args.commit if side == "old" else "the working tree"
            print(f"baking with {label} ...", file=sys.stderr, flush=True)
            _run_side(tree, tmp / side, args)
        lines, same = compare(tmp / "old", tmp / "new")
    print(f"same pixels: {args.commit} vs the working tree "
          f"(demo {args.demo_res}², room {args.room_res}², camera 64x48)")
    for line in lines:
        print("  " + line)
    print("ALL SAME" if same else "SOME DIFFER")
    return 0 if same else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONDONTWRITEBYTECODE", "1")
    sys.exit(main())
