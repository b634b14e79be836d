"""Where the per-light pipeline spends its CPU time, against the ray cost alone.

    .venv/bin/python bench/profile_pipeline.py fig7 [--n 256] [--quality standard] [--profile 25] [--save F.npz]
    .venv/bin/python bench/profile_pipeline.py room [--res 64] [--profile 25] [--save F.npz]
    .venv/bin/python bench/profile_pipeline.py compare A.npz B.npz

``fig7``: the Fig. 7 floor (core only, Embree, one process, occluder bounds
as the product bakes). Prints the whole bake's CPU seconds
(``time.process_time``), its visibility tests, and the CPU seconds Embree
alone takes for the same segments: every segment the bake traced is
recorded and traced again in ONE ``EmbreeVisibility.occluded`` call, so the
ratio bake / backend is the bookkeeping overhead per test. Both are timed
alike, best of ``--repeats`` runs in this process, bake and backend
alternating (the first bake of a process also pays for growing its heap --
tens of thousands of page faults -- and is printed on its own).
``room``: the room benchmark's scene (``room_scene.build_room``) through
``api.bake_lightmaps`` at ``--res``, one worker, irradiance.
``--profile K`` runs the bake under cProfile and prints the top K functions
by cumulative and by own time. ``--save`` writes the bake's arrays, so
``compare`` can check that two versions of the code give the same bytes.
"""
import argparse
import cProfile
import json
import pstats
import sys
import time

import numpy as np
from _common import penumbra, write_benchmark_section  # noqa: F401  (loads the package)


def _profiled(fn, top):
    if not top:
        t0 = time.process_time()
        out = fn()
        return out, time.process_time() - t0
    prof = cProfile.Profile(time.process_time)
    t0 = time.process_time()
    out = prof.runcall(fn)
    sec = time.process_time() - t0
    prof.dump_stats("/tmp/profile_pipeline.prof")
    st = pstats.Stats(prof, stream=sys.stdout)
    st.sort_stats("cumulative").print_stats(top)
    st.sort_stats("tottime").print_stats(top)
    return out, sec


class _Recorder:
    """Wraps a backend's ``_blocked`` to keep every (trimmed) segment it answers."""

    def __init__(self, vis):
        self.o, self.t = [], []
        inner = vis._blocked

        def blocked(origins, targets):
            self.o.append(np.array(origins))
            self.t.append(np.array(targets))
            return inner(origins, targets)

        vis._blocked = blocked
        self.vis, self.inner = vis, inner

    def restore(self):
        self.vis._blocked = self.inner

    def segments(self):
        return np.concatenate(self.o), np.concatenate(self.t)


def fig7(args):
    from penumbra.core.parallel.point_baker import PointSet, bake_points
    from penumbra.core.settings import Settings
    from penumbra.core.visibility.embree import EmbreeVisibility
    from penumbra.core.visibility.occluder_bounds import OccluderBounds
    from penumbra.dev.procedural_scenes import fig7_scene

    scene = fig7_scene(args.light, resting=args.resting)
    pts, nrm, qid, prev = scene.floor_grid(args.n)
    verts, tris = scene.occluder_mesh()
    vis = EmbreeVisibility(verts, tris)
    bounds = OccluderBounds(verts, tris)
    settings = Settings.preset(args.quality)
    def bake():
        return bake_points(PointSet(pts, nrm, qid, prev), [scene.light], vis, settings, occluder_bounds=bounds)

    res, first = _profiled(bake, args.profile)
    tests = int(res.tests.sum())
    if args.profile:
        print(f"fig7 {args.light} {args.n}^2 {args.quality}: bake {first:.3f} CPU s (profiled), {tests} tests")
    else:
        # One more, recorded bake (not timed) collects the segments it traces;
        # then bakes and backend runs alternate, so a machine whose speed
        # drifts slows both alike, and the best of each is kept.
        rec = _Recorder(vis)
        bake()
        rec.restore()
        o, t = rec.segments()
        pairs = []
        for _ in range(args.repeats):
            sec = _profiled(bake, 0)[1]
            t0 = time.process_time()
            rec.inner(o, t)
            pairs.append((sec, time.process_time() - t0))
        best, bsec = (min(x) for x in zip(*pairs))
        adjacent = float(np.median([a / b for a, b in pairs]))
        lines = [f"fig7 {args.light} {args.n}^2 {args.quality}: bake {best:.3f} CPU s (best of {args.repeats}; "
                 f"the process's first bake {first:.3f}), {tests} tests ({tests / len(pts):.2f} per point)",
                 f"  backend alone: {len(o)} segments in one call, {bsec:.3f} CPU s (best of {args.repeats}, "
                 f"alternating with the bakes); bake / backend = {best / bsec:.2f} "
                 f"(median over adjacent pairs {adjacent:.2f}; first bake / backend = {first / bsec:.2f})"]
        print("\n".join(lines))
        if args.doc:
            write_benchmark_section("cost-per-test",
                                    "Whole bake against the ray cost alone (`bench/profile_pipeline.py`)", lines)
    if args.save:
        np.savez(args.save, shadowed=res.shadowed, unshadowed=res.unshadowed, tests=res.tests,
                 config=res.config if hasattr(res, "config") else np.zeros(0))


def room(args):
    import room_scene

    from penumbra import api

    names = room_scene.build_room()
    st = api.BakeSettings(mode="irradiance", resolution=args.res, workers=1)
    out, sec = _profiled(lambda: api.bake_lightmaps(names, settings=st), args.profile)
    stats = out.stats
    print(f"room {args.res}^2: bake {sec:.3f} CPU s, {stats['tests_per_texel_mean']:.3f} tests per texel "
          f"over {stats['texels']} texels")
    if args.save:
        counts = {k: stats[k] for k in ("texels", "tests_per_texel_mean", "tests_per_texel_histogram",
                                        "configuration_counts", "dominant_configuration_texels")}
        np.savez(args.save, **{k: np.asarray(v) for k, v in out.arrays.items()},
                 counts=np.asarray(json.dumps(counts, sort_keys=True)))


def compare(args):
    a, b = np.load(args.a), np.load(args.b)
    same = sorted(a.files) == sorted(b.files)
    for k in a.files:
        if k not in b.files:
            print(f"  {k}: missing in {args.b}")
            continue
        eq = a[k].shape == b[k].shape and a[k].tobytes() == b[k].tobytes()
        same &= eq
        print(f"  {k}: {'identical' if eq else 'DIFFERENT'}")
    print("IDENTICAL" if same else "DIFFERENT")
    return 0 if same else 1


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    f = sub.add_parser("fig7")
    f.add_argument("--n", type=int, default=256)
    f.add_argument("--light", default="triangle", choices=("triangle", "square"))
    f.add_argument("--quality", default="standard")
    f.add_argument("--resting", action="store_true", help="occluders resting on the floor")
    f.add_argument("--repeats", type=int, default=3,
                   help="bakes and backend runs timed, alternating (the best of each is kept)")
    r = sub.add_parser("room")
    r.add_argument("--res", type=int, default=64)
    for p in (f, r):
        p.add_argument("--profile", type=int, default=0, help="print the top K of a cProfile run")
        p.add_argument("--save", default="")
        p.add_argument("--doc", action="store_true", help="write the figures as a section of docs/benchmark.md")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    args = ap.parse_args()
    if args.what == "compare":
        sys.exit(compare(args))
    (fig7 if args.what == "fig7" else room)(args)


if __name__ == "__main__":
    main()
