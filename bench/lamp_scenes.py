"""Point-wise accuracy of spot and sun lamps on scenes unlike the room: a spot through slats, a sun over a chair.

    .venv/bin/python bench/lamp_scenes.py [--n 40] [--presets paper standard]

No Blender: boxes as triangles (Embree, with the occluder bounds a bake
uses), shading points on a floor grid swept in rows (TDF's coherence as in
a bake). Reference: the dense quadrature over each lamp's
cone of directions (``dev/soft_light_reference.cone_reference``, 64 x 128
directions), independent of the per-point polygons. "Cycles-256" is what
an unbiased 256-sample estimator of the same integral (samples uniform over
the cone, as Cycles samples a disk light) would err by at each point:
sqrt(v (1 - v) / 256) x the unshadowed value, v the visible fraction (the
cos-weighted binomial noise; Cycles' own noise is at least this). Errors
are relative to the mean reference over the lit points.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np
from _common import penumbra  # noqa: F401  (loads the package)

from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light
from penumbra.core.soft_lights import SphereLight, SpotCone, SunLight
from penumbra.core.visibility.embree import EmbreeVisibility
from penumbra.core.visibility.occluder_bounds import OccluderBounds
from penumbra.dev.procedural_scenes import box, merge
from penumbra.dev.soft_light_reference import cone_reference

BOUNDS = ([-3.0, -3.0, -0.1], [3.0, 3.0, 3.0])


def box_planes(lo, hi):
    """A box [lo, hi] as a triangle mesh."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return box(0.5 * (lo + hi), hi - lo)


def slats(n=9, pitch=0.08, width=0.045, z=0.8, length=1.2, thick=0.015):
    """A louvre of ``n`` thin boxes along x (slats along y) at height z."""
    x0 = -0.5 * pitch * (n - 1)
    return [box_planes([x0 + i * pitch - 0.5 * width, -0.5 * length, z], [x0 + i * pitch + 0.5 * width,
                                                                           0.5 * length, z + thick])
            for i in range(n)]


def chair(seat=0.45, size=0.45, leg=0.035, back=0.5):
    """A chair-like object: seat, four legs, a back of three vertical bars and a top rail."""
    h = 0.5 * size
    parts = [box_planes([-h, -h, seat - 0.03], [h, h, seat])]
    for sx in (-1, 1):
        for sy in (-1, 1):
            cx, cy = sx * (h - leg), sy * (h - leg)
            parts.append(box_planes([cx - 0.5 * leg, cy - 0.5 * leg, 0.0], [cx + 0.5 * leg, cy + 0.5 * leg,
                                                                              seat - 0.03]))
    for bx in (-0.15, 0.0, 0.15):
        parts.append(box_planes([bx - 0.015, h - 0.03, seat], [bx + 0.015, h, seat + back - 0.05]))
    parts.append(box_planes([-h, h - 0.035, seat + back - 0.05], [h, h, seat + back]))
    return parts


SCENES = {
    "spot through slats": (lambda: SphereLight("spot", [0.1, 0.05, 2.0], 0.15, [1, 1, 1],
                                               spot=SpotCone([0, 0, -1.0], math.radians(70), 0.3)),
                           slats, 0.9),
    "spot through slats, sphere": (lambda: SphereLight("spot", [0.1, 0.05, 2.0], 0.15, [1, 1, 1],
                                                       soft_falloff=False,
                                                       spot=SpotCone([0, 0, -1.0], math.radians(70), 0.3)),
                                   slats, 0.9),
    "sun over a chair": (lambda: SunLight("sun", [0.35, 0.25, -1.0], math.radians(8), [3, 3, 3], BOUNDS),
                         chair, 0.9),
    "sun 4 deg over a chair": (lambda: SunLight("sun", [0.35, 0.25, -1.0], math.radians(4), [3, 3, 3], BOUNDS),
                               chair, 0.9),
}


def floor_rows(n, half):
    x = np.linspace(-half, half, n)
    X, Y = np.meshgrid(x, x)
    pts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    prev = np.arange(pts.shape[0]) - 1
    prev[::n] = -1
    return pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), np.arange(len(pts), dtype=np.int64), prev


def run_scene(name, n, presets, rings=64, sectors=128):
    make_light, occluders, half = SCENES[name]
    light = make_light()
    verts, tris = merge(occluders())
    vis = EmbreeVisibility(verts, tris)
    bounds = OccluderBounds(verts, tris)
    pts, nrm, q, prev = floor_rows(n, half)
    t0 = time.process_time()
    ref_un, ref_sh = cone_reference(pts, nrm, light, vis, rings, sectors)
    t_ref = time.process_time() - t0
    un, sh = ref_un[:, 0], ref_sh[:, 0]
    lit = un > 1e-3 * un.max()
    mean = sh[lit].mean()
    v = np.where(un > 0, sh / np.where(un > 0, un, 1), 0)
    cyc = np.sqrt(v * (1 - v) / 256) * un
    pen_mask = lit & (v > 0.01) & (v < 0.99)
    out = dict(points=int(lit.sum()), penumbra_points=int(pen_mask.sum()),
               cycles256_rel_rmse=float(np.sqrt((cyc[lit] ** 2).mean()) / mean), ref_cpu_s=t_ref)
    for preset in presets:
        t0 = time.process_time()
        r = shade_light(pts, nrm, light, vis, Settings.preset(preset), q, prev, occluder_bounds=bounds)
        cpu = time.process_time() - t0
        e = r.shadowed[:, 0] - sh
        out[preset] = dict(rel_rmse=float(np.sqrt((e[lit] ** 2).mean()) / mean),
                           rel_max=float(np.abs(e[lit]).max() / mean),
                           unshadowed_rel_max=float(np.abs(r.unshadowed[lit, 0] - un[lit]).max() / mean),
                           tests_per_point=float(r.tests[lit].mean()), cpu_s=cpu,
                           fallback_points=int(r.config_counts.get("fallback", 0)))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--presets", nargs="*", default=["paper", "standard"])
    ap.add_argument("--scenes", nargs="*", default=list(SCENES))
    args = ap.parse_args()
    for name in args.scenes:
        o = run_scene(name, args.n, args.presets)
        line = [f"{name:28s} {o['points']} lit points ({o['penumbra_points']} in penumbra); "
                f"Cycles-256 rel RMSE {o['cycles256_rel_rmse']:.4f}"]
        for p in args.presets:
            d = o[p]
            line.append(f"  {p:9s} rel RMSE {d['rel_rmse']:.4f} max {d['rel_max']:.3f} "
                        f"({d['tests_per_point']:.1f} tests/point, {d['fallback_points']} fell back, "
                        f"{d['cpu_s']:.1f} CPU s)")
        print("\n".join(line), flush=True)


if __name__ == "__main__":
    main()
