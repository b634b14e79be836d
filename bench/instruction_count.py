"""Instructions a Fig. 7 bake and its segments' backend call execute (valgrind, deterministic).

    .venv/bin/python bench/instruction_count.py [--light triangle] [--n 256]

Timings on a shared VM drift by 5-10 % between runs; instruction counts do
not. Each figure is the difference between two runs under valgrind's
cachegrind (``--cache-sim=no``: counting only): the set-up with and without
one bake, and the set-up with and without one ``EmbreeVisibility._blocked``
call over every segment the bake traced (recorded by a first, unmeasured
bake), so the ratio is ``bench/profile_pipeline.py fig7``'s bake / backend
in instructions. Instructions are not time (numpy's memory-bound passes run
fewer instructions a second than Embree's traversal); read the two together.
Needs ``valgrind`` on the PATH; about two minutes at 256².
"""
import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def _child(args):
    sys.path.insert(0, HERE)
    import numpy as np
    from _common import penumbra  # noqa: F401  (loads the package)

    from penumbra.core.parallel.point_baker import PointSet, bake_points
    from penumbra.core.settings import Settings
    from penumbra.core.visibility.embree import EmbreeVisibility
    from penumbra.core.visibility.occluder_bounds import OccluderBounds
    from penumbra.dev.procedural_scenes import fig7_scene

    scene = fig7_scene(args.light)
    pts, nrm, qid, prev = scene.floor_grid(args.n)
    verts, tris = scene.occluder_mesh()
    vis = EmbreeVisibility(verts, tris)
    bounds = OccluderBounds(verts, tris)
    vis.occluded(pts[:8], pts[:8] + 1.0)  # the first call's one-off costs, in both runs
    if args.child == "record":
        o, t = [], []
        inner = vis._blocked

        def blocked(a, b):
            o.append(np.array(a))
            t.append(np.array(b))
            return inner(a, b)

        vis._blocked = blocked
    if args.child in ("bake", "record"):
        for _ in range(args.count):
            bake_points(PointSet(pts, nrm, qid, prev), [scene.light], vis, Settings.preset(args.quality),
                        occluder_bounds=bounds)
    if args.child == "record":
        np.savez(args.segments, o=np.concatenate(o), t=np.concatenate(t))
    if args.child == "backend":
        seg = np.load(args.segments)
        o, t = seg["o"], seg["t"]
        for _ in range(args.count):
            vis._blocked(o, t)


def _instructions(args, child, count, segments):
    cmd = ["valgrind", "--tool=cachegrind", "--cache-sim=no", "--cachegrind-out-file=/dev/null",
           sys.executable, os.path.abspath(__file__), "--child", child, "--count", str(count),
           "--segments", segments, "--light", args.light, "--n", str(args.n), "--quality", args.quality]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stderr
    m = re.search(r"I\s+refs:\s+([\d,]+)", out)
    if not m:
        raise RuntimeError("valgrind printed no instruction count:\n" + out[-2000:])
    return int(m.group(1).replace(",", ""))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--light", default="triangle", choices=("triangle", "square"))
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--quality", default="standard")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--count", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--segments", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return _child(args)
    if not shutil.which("valgrind"):
        sys.exit("instruction_count.py: valgrind is not on the PATH")
    with tempfile.TemporaryDirectory() as tmp:
        segments = os.path.join(tmp, "segments.npz")
        subprocess.run([sys.executable, os.path.abspath(__file__), "--child", "record", "--segments", segments,
                        "--light", args.light, "--n", str(args.n), "--quality", args.quality], check=True)
        bake = _instructions(args, "bake", 1, segments) - _instructions(args, "bake", 0, segments)
        backend = _instructions(args, "backend", 1, segments) - _instructions(args, "backend", 0, segments)
    print(f"fig7 {args.light} {args.n}^2 {args.quality}: bake {bake / 1e9:.3f} G instructions, backend alone "
          f"{backend / 1e9:.3f} G; bake / backend = {bake / backend:.2f} (valgrind cachegrind)")


if __name__ == "__main__":
    main()
