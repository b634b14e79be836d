"""Where a bake's CPU time goes: cProfile on process time around one bake.

    .venv/bin/python bench/profile_bake.py room [--n 64]          # bench/room_scene.py, irradiance, the API
    .venv/bin/python bench/profile_bake.py fig7 [--n 256] [--light triangle|square]
    .venv/bin/python bench/profile_bake.py fig7 --no-profile      # CPU seconds without the profiler's overhead
    PYTHONPATH=DIR .venv/bin/python bench/profile_bake.py room --numba   # the bounds as a numba kernel (measurement)

``room``: the room of ``bench/room_scene.py`` built in bpy and baked through
``api.bake_lightmaps`` (mode irradiance, the default preset, one process:
``workers=1``), as a user bakes it. ``fig7``: the Fig. 7 floor as users
build it (``bench/cycles_compare.py``'s ``user`` scene: the sphere resting
on the floor, the glowing light among the occluders) baked by the core
(``bake_points`` with the occluder bounds, as the lightmap job gives them).

Prints the bake's CPU seconds (``time.process_time``: the machine is shared,
so wall time says little), tests per texel, the CPU seconds inside the
occluder bounds (``OccluderBounds`` methods, cumulative), the top functions
by cumulative time, and a digest of the answer (sha256 of every output
array and the test counts), so two versions can be compared for identical
pixels and test counts. ``--numba`` answers the bounds' triangle-level
tests with ``bench/numba_bounds.py``'s kernel (numba is no dependency: it
must be importable, e.g. installed with ``pip install --target DIR``), and
prints its import and compile (or cache load) CPU seconds apart.
"""
from __future__ import annotations

import argparse
import cProfile
import hashlib
import pstats
import sys
import time

import numpy as np
from _common import ROOT, penumbra  # noqa: F401  (loads the package, then bpy)


def bake_room(n: int):
    """(digest parts, tests per texel) of the room at n² per receiver."""
    sys.path.insert(0, str(ROOT / "bench"))
    import room_scene

    from penumbra import api

    names = room_scene.build_room()

    def run():
        return api.bake_lightmaps(names, settings=api.BakeSettings(mode="irradiance", resolution=n, workers=1))

    def answer(outcome):
        parts = [(k, np.ascontiguousarray(outcome.arrays[k]).tobytes()) for k in sorted(outcome.arrays)]
        return parts, float(outcome.stats["tests_per_texel_mean"])

    return run, answer


def bake_fig7(n: int, light: str):
    from penumbra.core.parallel.point_baker import PointSet, bake_points
    from penumbra.core.settings import Settings
    from penumbra.core.visibility.backends import make_visibility
    from penumbra.core.visibility.occluder_bounds import OccluderBounds
    from penumbra.dev.procedural_scenes import fig7_scene

    scene = fig7_scene(light, resting=True)
    pts, nrm, qid, prev = scene.floor_grid(n)
    verts, tris = scene.occluder_mesh()  # with the glowing light, as Blender leaves it
    vis, _ = make_visibility(verts, tris, backend="embree")
    settings = Settings.preset("standard")

    def run():
        bounds = OccluderBounds(verts, tris)
        return bake_points(PointSet(pts, nrm, qid, prev), [scene.light], vis, settings, occluder_bounds=bounds)

    def answer(res):
        parts = [(k, np.ascontiguousarray(getattr(res, k)).tobytes()) for k in ("shadowed", "unshadowed", "tests")]
        return parts, float(res.tests.mean())

    return run, answer


def use_numba_kernel():
    from penumbra.core.visibility import occluder_bounds

    t0 = time.process_time()
    import numba_bounds

    t1 = time.process_time()
    numba_bounds.install(occluder_bounds)
    tri = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    ob = occluder_bounds.OccluderBounds(tri, np.array([[0, 1, 2]]))
    ob.frustum_maybe(np.zeros((1, 3)), tri + [0.0, 0.0, 1.0])  # compiles (or loads the cache)
    t2 = time.process_time()
    print(f"numba kernel: import {t1 - t0:.2f} CPU s, first call (compile or cache load) {t2 - t1:.2f} CPU s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", choices=("room", "fig7"))
    ap.add_argument("--n", type=int, default=None, help="texels per side (room: 64, fig7: 256)")
    ap.add_argument("--light", default="triangle", choices=("triangle", "square"), help="fig7's light")
    ap.add_argument("--top", type=int, default=25, help="functions listed, by cumulative time")
    ap.add_argument("--no-profile", action="store_true", help="time the bake alone (no profiler overhead)")
    ap.add_argument("--numba", action="store_true", help="the bounds' triangle tests by bench/numba_bounds.py")
    args = ap.parse_args(argv)
    if args.numba:
        use_numba_kernel()
    n = args.n or (64 if args.scene == "room" else 256)
    run, answer = bake_room(n) if args.scene == "room" else bake_fig7(n, args.light)

    prof = None if args.no_profile else cProfile.Profile(time.process_time)
    t0 = time.process_time()
    if prof is None:
        out = run()
    else:
        out = prof.runcall(run)
    cpu = time.process_time() - t0
    parts, tests = answer(out)
    h = hashlib.sha256()
    for k, b in parts:
        h.update(k.encode())
        h.update(b)
    label = f"{args.scene} {n}²" + (f" {args.light}" if args.scene == "fig7" else "")
    print(f"{label}: {cpu:.2f} CPU s{'' if prof is None else ' (profiled)'}, {tests:.3f} tests/texel, "
          f"answer sha256 {h.hexdigest()[:16]}")
    if prof is None:
        return 0
    stats = pstats.Stats(prof)
    bounds = [(f, v) for f, v in stats.stats.items() if f[0].endswith("occluder_bounds.py")]
    entry = [v[3] for f, v in bounds if f[2] in ("tiles_maybe", "frustum_maybe")]
    # Entry points call each other (frustum_maybe recurses over blocks): the
    # outermost calls' cumulative time is the largest of the nested ones.
    print(f"occluder bounds (tiles_maybe + frustum_maybe, cumulative): {sum(entry):.2f} CPU s "
          f"({100 * sum(entry) / cpu:.1f} %)")
    for f, v in sorted(bounds, key=lambda fv: -fv[1][3]):
        print(f"    {f[2]:24s} calls {v[1]:7d}  cumulative {v[3]:7.2f} s  own {v[2]:6.2f} s")
    stats.sort_stats("cumulative").print_stats(args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
