"""Issue 2's figures: the paper's Fig. 7 floor, core only.

    .venv/bin/python bench/core_fig7.py [--n 256] [--backend bvh|embree]

Prints the mean visibility tests per floor point at the paper's settings
(ε = 0.05, ν = 0.25, µ = 0.333; the paper reports 26.2), the shadow-factor
RMSE over the penumbra (0.01 < exact < 0.99) against the exact reference,
jittered stratified supersampling with the same mean number of tests, and
the core's throughput (points × tests per second) with the chosen backend.
"""
import argparse
import json
import os

import numpy as np
from _common import ROOT, penumbra_rmse, timed

from penumbra.core.parallel.point_baker import PointSet, bake_points
from penumbra.core.settings import QUALITY_PRESETS, Settings
from penumbra.core.visibility.backends import make_visibility
from penumbra.core.visibility.occluder_bounds import OccluderBounds
from penumbra.dev.procedural_scenes import fig7_scene
from penumbra.dev.reference import exact_shadow_factor, stratified_estimate


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=256, help="floor grid is n × n points")
    ap.add_argument("--backend", default="bvh", choices=("bvh", "embree"))
    ap.add_argument("--light", default="triangle", choices=("triangle", "square"))
    ap.add_argument("--quality", default="paper", choices=QUALITY_PRESETS)
    ap.add_argument("--set", default="", help="extra settings, e.g. 'epsilon=0.02,chord_refinement=3'")
    args = ap.parse_args()

    scene = fig7_scene(args.light)
    pts, nrm, qid, prev = scene.floor_grid(args.n)
    verts, tris = scene.occluder_mesh()
    vis, _ = make_visibility(verts, tris, backend=args.backend)
    extra = {k: type(getattr(Settings(), k))(v) for k, v in (kv.split("=") for kv in args.set.split(",") if kv)}
    settings = Settings.preset(args.quality, **extra)

    bounds = OccluderBounds(verts, tris)  # as the product bakes: fully lit points cost no rays
    res, sec = timed(lambda: bake_points(PointSet(pts, nrm, qid, prev), [scene.light], vis, settings,
                                         occluder_bounds=bounds))
    sf = res.shadow_factor()
    cache = ROOT / "out" / "bench" / "cache" / f"fig7_{args.light}_{args.n}_exact_centres.npy"
    if cache.exists():
        exact, sec_ref = np.load(cache), float("nan")
    else:
        exact, sec_ref = timed(lambda: exact_shadow_factor(pts, nrm, scene.light, scene.occluder_vertices))
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.save(cache, exact)
    rmse, emax, n_pen = penumbra_rmse(sf, exact)
    tests = res.tests.mean()

    n_strat = int(round(tests))
    vis.tests = 0
    (_, strat_sf, strat_tests), _ = timed(lambda: stratified_estimate(pts, nrm, scene.light, vis, n_strat, seed=1))
    s_rmse, s_max, _ = penumbra_rmse(strat_sf, exact)

    out = {
        "grid": args.n, "light": args.light, "quality": args.quality, "backend": type(vis).__name__,
        "tests_per_point_mean": float(tests), "penumbra_points": n_pen,
        "penumbra_rmse": rmse, "penumbra_max_error": emax,
        "stratified_samples": n_strat, "stratified_tests_per_point_mean": float(strat_tests.mean()),
        "stratified_penumbra_rmse": s_rmse, "stratified_penumbra_max_error": s_max,
        "settings": {k: getattr(settings, k) for k in ("epsilon", "nu", "mu", "chord_refinement", "max_depth",
                                                         "subdivision_tolerance")},
        "seconds": sec, "reference_seconds": sec_ref,
        "throughput_point_tests_per_second": float(res.tests.sum() / sec),
        "config_counts": res.config_counts,
    }
    print(f"Fig. 7 floor {args.n}², {args.light} light, {args.quality} settings, {out['backend']}")
    print(f"  visibility tests per point (mean): {tests:.2f}   (paper: 26.2)")
    print(f"  penumbra points: {n_pen}")
    print(f"  Penumbra   shadow-factor RMSE {rmse:.4f}  max {emax:.3f}")
    print(f"  stratified ({n_strat} jittered samples, {strat_tests.mean():.1f} tests) "
          f"RMSE {s_rmse:.4f}  max {s_max:.3f}")
    print(f"  time {sec:.2f} s, throughput {out['throughput_point_tests_per_second'] / 1e6:.2f} M point-tests/s"
          f" (reference {sec_ref:.1f} s)")
    os.makedirs(ROOT / "out" / "bench", exist_ok=True)
    with open(ROOT / "out" / "bench" / f"core_fig7_{args.light}_{args.n}_{args.quality}_{args.backend}.json", "w") as f:
        json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
