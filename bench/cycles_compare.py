"""Issue 6's benchmark: Penumbra against supersampling and Cycles on Fig. 7.

    .venv/bin/python bench/cycles_compare.py            # = --full
    .venv/bin/python bench/cycles_compare.py --quick    # 256² only, fewer repeats
    .venv/bin/python bench/cycles_compare.py --report   # rewrite docs from saved results

On the paper's Fig. 7 floor (``dev/procedural_scenes.fig7_scene``) with the
triangular and the square light, at 256² (and 1024² with ``--full``), it
times and scores the following. By default the scene is built as users
build it (``--scene user``): the sphere rests on the floor like the cone and
the box, and the emissive triangle keeps Blender's default Visibility >
Shadow on, so it is among the occluders Penumbra gets (as the lightmap job
gathers them) and casts shadows in Cycles; ``--scene paper`` is the paper's
set-up (sphere 2 cm up, no light shadow).

- Penumbra at ``Settings.preset("standard")`` (the default), ``("paper")`` (the paper alone) and ``("high")``;
- jittered stratified and regular-grid supersampling of the light
  (``dev/reference.stratified_estimate``) through the same visibility
  backend, at the tests per texel of the standard (default) preset (matched), at 4x that,
  and (stratified) at the tests of the high preset;
- Cycles' bake (DIFFUSE, direct only, colour off, no denoising, adaptive
  sampling off, CPU) at 16, 64, 256 and 1024 samples, on the same scene built
  in bpy by ``dev/demo.build_fig7_scene``.

Scores: shadow-factor RMSE and maximum error over the penumbra (0.01 < exact
< 0.99) against the exact reference (``dev/reference.exact_form_factor``,
shapely), and the RMSE of the discrete 5-point Laplacian of the error image
over the penumbra (noise and banding show up there; a smooth bias does not).
Penumbra and the supersamplers are scored at texel centres; Cycles, which
bakes each texel as the average over its central half (jittered samples),
against the exact reference averaged over a 2x2 sub-grid of that half-texel.
Cycles' shadow factor = baked value / (radiance x F_unoccluded), F averaged
the same way.

Exact references are cached under out/bench/cache/ (several minutes each
to compute). They are computed only where a 256-sample jittered estimate is
strictly between 0 and 1, dilated by 3 texels at 256² (texels outside are in
full light or umbra; the report checks that the outer ring of that set holds
no penumbra texel). At 1024² only a subset is computed: every 4th row and
column (a lattice, 1/16 of the texels) plus every texel of a central crop.
Results go to out/bench/results/*.json (after every method, so a run that is
cut short still reports what it has) and docs/benchmark.md + docs/*.png.
"""
from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import platform
import statistics
import subprocess
import sys
import time
import traceback

import numpy as np
import plots
from _common import ROOT, kept_sections, write_doc_section

from penumbra.core.integrate import lambert
from penumbra.core.parallel.point_baker import PointSet, bake_points
from penumbra.core.settings import Settings
from penumbra.core.visibility.backends import make_visibility
from penumbra.dev.procedural_scenes import fig7_scene, merge
from penumbra.dev.reference import exact_form_factor, stratified_estimate

OUT = ROOT / "out" / "bench"
CACHE = OUT / "cache"
RESULTS = OUT / "results"
IMAGES = OUT / "images"  # every method's full shadow-factor image, for --rescore
DOCS = ROOT / "docs"
LIGHTS = ("triangle", "square")
CYCLES_SAMPLES = (16, 64, 256, 1024)
# The sweep multiplies the high preset's own subdivision_tolerance by these.
SWEEP_FACTORS = (8.0, 4.0, 2.0, 1.0, 0.5, 0.25, 0.125, 0.0625)
BACKEND = "embree"
# Figure crop at 256² (rows = y bottom-up, cols = x): the box's penumbra and
# the cone's tail. The 1024² scoring crop is the central half of it.
CROP256 = (96, 160, 168, 232)
MASK_SAMPLES, MASK_DILATE = 256, 3
LO, HI = 0.01, 0.99
# The scene as users build it in Blender (the default) or as the paper drew
# it: "user" = the sphere rests on the floor (the cone and the box always
# stand on it) and the emissive triangle keeps Blender's default
# Visibility > Shadow on, so it is one of the occluders, as the lightmap job
# gathers them; "paper" = the sphere floats 2 cm up, the light casts no shadow.
SCENES = {"user": dict(resting=True, light_shadow=True), "paper": dict(resting=False, light_shadow=False)}
SCENE = "user"  # set by main(--scene)


def the_scene(light, scene=None):
    return fig7_scene(light, resting=SCENES[scene or SCENE]["resting"])


def occluders(scene, light):
    """(vertices, triangles) of everything that casts shadows in the Blender
    scene: the occluders, plus the emissive triangle when its shadow is on.
    The exact reference uses the convex occluders alone: a light cannot
    block a segment that ends on itself."""
    if SCENES[SCENE]["light_shadow"]:
        return scene.occluder_mesh()  # with the glowing triangle (Fig7Scene.light_is_mesh)
    return merge(scene.occluders)


def tag(light, n, scene=None):
    """File-name stem of one (scene, light, resolution) block; the paper
    scene keeps the names it had before there was a choice."""
    scene = scene or SCENE
    return f"{light}_{n}" if scene == "paper" else f"{scene}_{light}_{n}"


def geometry_key(light):
    """Hash of the geometry a reference depends on (occluders and light)."""
    sc = the_scene(light)
    h = hashlib.sha256()
    for v, t in sc.occluders:
        h.update(np.ascontiguousarray(v, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(t, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(sc.light.vertices, dtype=np.float64).tobytes())
    h.update(repr((sc.light.faces, sc.light.one_sided, sc.floor_half_size)).encode())
    return h.hexdigest()[:12]


def log(*a):
    print(time.strftime("%H:%M:%S"), *a, flush=True)


# ----------------------------------------------------------------- helpers


def _shift_or(m, r):
    out = m.copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            s = np.zeros_like(m)
            ys = slice(max(0, dy), m.shape[0] + min(0, dy))
            yd = slice(max(0, -dy), m.shape[0] + min(0, -dy))
            xs = slice(max(0, dx), m.shape[1] + min(0, dx))
            xd = slice(max(0, -dx), m.shape[1] + min(0, -dx))
            s[yd, xd] = m[ys, xs]
            out |= s
    return out


def dilate(m, r):
    return _shift_or(m, r)


def erode(m, r):
    return ~_shift_or(~m, r)


def crop_box(n, central=False):
    k = n // 256
    r0, r1, c0, c1 = (v * k for v in CROP256)
    if central:
        hr, hc = (r1 - r0) // 4, (c1 - c0) // 4
        r0, r1, c0, c1 = r0 + hr, r1 - hr, c0 + hc, c1 - hc
    return r0, r1, c0, c1


def half_texel_offsets(n, half_size):
    """2x2 sub-grid of the central half-texel: offsets in world units."""
    texel = 2 * half_size / n
    o = np.array([-0.125, 0.125]) * texel
    ox, oy = np.meshgrid(o, o)
    return np.stack([ox.ravel(), oy.ravel(), np.zeros(4)], axis=1)


def unoccluded_half_texel(scene, pts, n):
    """Exact unshadowed form factor (N,) averaged over the 2x2 sub-grid of
    the central half-texel (Lambert's formula, no occluders)."""
    offs = half_texel_offsets(n, scene.floor_half_size)
    poly = scene.light.vertices[scene.light.faces[0]]
    out = np.zeros(len(pts))
    for lo in range(0, len(pts), 1 << 17):
        p = pts[lo:lo + (1 << 17)]
        sub = (p[:, None, :] + offs[None]).reshape(-1, 3)
        nrm = np.tile([0.0, 0.0, 1.0], (len(sub), 1))
        f = lambert.form_factor(sub, nrm, np.broadcast_to(poly, (len(sub),) + poly.shape), np.full(len(sub), len(poly)))
        f = np.maximum(f, 0.0) if scene.light.one_sided else np.abs(f)
        out[lo:lo + len(p)] = f.reshape(-1, 4).mean(axis=1)
    return out


def candidates256(light):
    """Texels (256, 256) bool that may lie in the penumbra."""
    path = CACHE / f"mask_{light}_256_{geometry_key(light)}.npy"
    if path.exists():
        return np.load(path)
    log(f"penumbra candidates: {light} 256², {MASK_SAMPLES} jittered samples")
    scene = the_scene(light)
    pts, nrm, _, _ = scene.floor_grid(256)
    vis, _ = make_visibility(*occluders(scene, light), backend=BACKEND)
    _, sf, _ = stratified_estimate(pts, nrm, scene.light, vis, MASK_SAMPLES, seed=12345)
    sf = sf.reshape(256, 256)
    m = dilate((sf > 0.0) & (sf < 1.0), MASK_DILATE)
    np.save(path, m)
    np.save(CACHE / f"mask_estimate_{light}_256_{geometry_key(light)}.npy", sf)
    return m


def reference(light, n):
    """dict: centre, half (n, n) exact shadow factors (NaN where not
    computed), known (n, n) bool, fill (n, n) (0/1 guess where not computed,
    for pictures only), F_half (n, n) unoccluded half-texel form factor."""
    path = CACHE / f"ref_{light}_{n}_{geometry_key(light)}.npz"
    if path.exists():
        out = dict(np.load(path))
        if "refined" not in out:
            out = refine_half(light, n, out)
            np.savez(path, **out)
        return out
    scene = the_scene(light)
    pts, nrm, _, _ = scene.floor_grid(n)
    cand = candidates256(light)
    k = n // 256
    cand = np.kron(cand, np.ones((k, k), bool)) if k > 1 else cand
    known = cand.copy()
    if n > 256:
        yy, xx = np.mgrid[0:n, 0:n]
        r0, r1, c0, c1 = crop_box(n, central=True)
        keep = ((yy % 4 == 0) & (xx % 4 == 0)) | ((yy >= r0) & (yy < r1) & (xx >= c0) & (xx < c1))
        known &= keep
    idx = np.flatnonzero(known.ravel())
    log(f"exact reference {light} {n}²: {len(idx)} texel centres + {4 * len(idx)} half-texel points (shapely) ...")
    t0 = time.perf_counter()
    un, sh = exact_form_factor(pts[idx], nrm[idx], scene.light, scene.occluder_vertices)
    t1 = time.perf_counter()
    offs = half_texel_offsets(n, scene.floor_half_size)
    sub = (pts[idx][:, None, :] + offs[None]).reshape(-1, 3)
    un_h, sh_h = exact_form_factor(sub, np.tile([0.0, 0.0, 1.0], (len(sub), 1)), scene.light, scene.occluder_vertices)
    t2 = time.perf_counter()
    centre = np.full(n * n, np.nan)
    half = np.full(n * n, np.nan)
    centre[idx] = np.where(un > 0, sh / np.where(un > 0, un, 1.0), 1.0)
    su, ss = un_h.reshape(-1, 4).sum(axis=1), sh_h.reshape(-1, 4).sum(axis=1)
    half[idx] = np.where(su > 0, ss / np.where(su > 0, su, 1.0), 1.0)
    # Outside the candidates: umbra (0) or full light (1); guess from the
    # mask estimate, upsampled (pictures only, never scored).
    est = np.load(CACHE / f"mask_estimate_{light}_256_{geometry_key(light)}.npy")
    est = np.kron(est, np.ones((k, k))) if k > 1 else est
    fill = np.where(np.isfinite(centre.reshape(n, n)), centre.reshape(n, n), np.round(est))
    out = dict(centre=centre.reshape(n, n), half=half.reshape(n, n), known=known, fill=fill,
               F_half=unoccluded_half_texel(scene, pts, n).reshape(n, n),
               seconds=np.array([t1 - t0, t2 - t1]))
    log(f"  reference done in {t1 - t0:.0f} s + {t2 - t1:.0f} s")
    out = refine_half(light, n, out)
    np.savez(path, **out)
    return out


REFINE = 8  # sub-grid per side of the central half-texel where 2x2 is not enough


def refine_half(light, n, ref):
    """Where the shadow factor jumps inside a texel (contact shadows at the
    bases of the cone and the box), a 2x2 average of the half-texel is far
    from Cycles' jittered average. Recompute those texels' half-texel value
    on an 8x8 sub-grid: texels whose centre and 2x2 values differ by more
    than 0.002, or whose centre differs from a 4-neighbour by more than 0.1."""
    c, h, known = ref["centre"], ref["half"], ref["known"]
    jump = np.zeros_like(known)
    cc = np.where(known, c, np.nan)
    for axis in (0, 1):
        d = np.abs(np.diff(cc, axis=axis)) > 0.1
        if axis == 0:
            jump[1:] |= d
            jump[:-1] |= d
        else:
            jump[:, 1:] |= d
            jump[:, :-1] |= d
    sel = known & ((np.abs(c - h) > 0.002) | jump)
    idx = np.flatnonzero(sel.ravel())
    scene = the_scene(light)
    pts, _, _, _ = scene.floor_grid(n)
    texel = 2 * scene.floor_half_size / n
    o = ((np.arange(REFINE) + 0.5) / REFINE - 0.5) * 0.5 * texel
    ox, oy = np.meshgrid(o, o)
    offs = np.stack([ox.ravel(), oy.ravel(), np.zeros(REFINE * REFINE)], axis=1)
    log(f"refining the half-texel reference {light} {n}²: {len(idx)} texels x {len(offs)} points")
    t0 = time.perf_counter()
    if len(idx):
        sub = (pts[idx][:, None, :] + offs[None]).reshape(-1, 3)
        un, sh = exact_form_factor(sub, np.tile([0.0, 0.0, 1.0], (len(sub), 1)), scene.light, scene.occluder_vertices)
        su, ss = un.reshape(-1, len(offs)).sum(axis=1), sh.reshape(-1, len(offs)).sum(axis=1)
        h = h.copy().ravel()
        h[idx] = np.where(su > 0, ss / np.where(su > 0, su, 1.0), 1.0)
        ref = {**ref, "half": h.reshape(n, n)}
    return {**ref, "refined": sel, "refine_seconds": np.array(time.perf_counter() - t0)}


def score(est, ref, known, edge=None):
    """RMSE, max |error| and Laplacian-of-error RMSE over the penumbra;
    ``edge``: texels with a jump inside (max error also given without them)."""
    m = known & (ref > LO) & (ref < HI)
    err = np.where(known, est - np.where(known, ref, 0.0), np.nan)
    e = err[m]
    smooth = np.abs(err[m & ~edge]) if edge is not None and (m & ~edge).any() else None
    lap = 4 * err[1:-1, 1:-1] - err[:-2, 1:-1] - err[2:, 1:-1] - err[1:-1, :-2] - err[1:-1, 2:]
    lm = m[1:-1, 1:-1] & np.isfinite(lap)
    return dict(rmse=float(np.sqrt(np.mean(e ** 2))), max_error=float(np.abs(e).max()),
                max_error_smooth=None if smooth is None else float(smooth.max()),
                mean_error=float(e.mean()), penumbra_texels=int(m.sum()),
                laplacian_rmse=float(np.sqrt(np.mean(lap[lm] ** 2))) if lm.any() else None,
                laplacian_texels=int(lm.sum()))


def lit_mean(img, ref):
    """Units check: the mean Cycles shadow factor over scored texels in full
    light (exact half-texel value >= 0.999) near the penumbra; 1 expected."""
    m = ref["known"] & (ref["half"] >= 0.999)
    return float(np.mean(img[m])) if m.any() else None


def run_timed(fn, max_runs):
    """Median wall seconds: 5 runs if one takes < 2 s, 3 if < 20 s, else 1 (capped)."""
    t0 = time.perf_counter()
    out = fn()
    times = [time.perf_counter() - t0]
    runs = 5 if times[0] < 2 else 3 if times[0] < 20 else 1
    for _ in range(min(runs, max_runs) - 1):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times), len(times)


def occluder_bounds(scene, light):
    """The occluder bounds the lightmap job gives the core (pipeline/lightmap_job),
    so Penumbra is measured as the product runs it; None where the core has none."""
    try:
        from penumbra.core.visibility.occluder_bounds import OccluderBounds
    except ImportError:
        return None
    return OccluderBounds(*occluders(scene, light))


def bounds_kw(bounds):
    """bake_points keyword for the bounds (one worker thread: the comparison is per core)."""
    return {} if bounds is None else {"occluder_bounds": bounds}


# ----------------------------------------------------------------- Cycles


class CyclesBaker:
    def __init__(self, light, n):
        import bpy

        from penumbra.dev.demo import build_fig7_scene

        self.bpy, self.n = bpy, n
        bpy.ops.wm.read_factory_settings(use_empty=True)
        build_fig7_scene(light, resting=SCENES[SCENE]["resting"], light_shadow=SCENES[SCENE]["light_shadow"])
        sc = bpy.context.scene
        sc.render.engine = "CYCLES"
        sc.cycles.device = "CPU"
        sc.cycles.use_denoising = False
        sc.cycles.use_adaptive_sampling = False
        sc.cycles.max_bounces = 0
        sc.render.bake.margin = 0
        self.floor = bpy.data.objects["Floor"]
        self.img = bpy.data.images.new("PenumbraBench", n, n, float_buffer=True)
        mat = self.floor.data.materials[0]
        tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
        tex.image = self.img
        mat.node_tree.nodes.active = tex
        self.scene = sc
        self.info = dict(sampling_pattern=str(sc.cycles.sampling_pattern), threads=sc.render.threads, scene=SCENE,
                         light_visible_shadow=bool(getattr(bpy.data.objects.get("TriangleLight"), "visible_shadow",
                                                           False)),
                         light_tree=bool(getattr(sc.cycles, "use_light_tree", False)))

    def bake(self, samples):
        bpy = self.bpy
        self.scene.cycles.samples = samples
        bpy.ops.object.select_all(action="DESELECT")
        self.floor.select_set(True)
        bpy.context.view_layer.objects.active = self.floor
        bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT"}, margin=0)
        px = np.array(self.img.pixels[:], dtype=np.float64).reshape(self.n, self.n, 4)
        return px[..., :3].mean(axis=2)  # bottom-up rows = floor_grid order


# ----------------------------------------------------------------- one block


def results_path(light, n, scene=None):
    return RESULTS / f"{tag(light, n, scene)}.json"


def load_results(light, n):
    p = results_path(light, n)
    return json.loads(p.read_text()) if p.exists() else {"methods": {}}


def save_results(light, n, data):
    RESULTS.mkdir(parents=True, exist_ok=True)
    results_path(light, n).write_text(json.dumps(data, indent=1))


def run_block(light, n, args):
    ref = reference(light, n)
    known = ref["known"]
    data = load_results(light, n)
    prev_meta = data.get("meta", {})
    data["meta"] = dict(light=light, n=n, scene=SCENE, known_texels=int(known.sum()), mode=args.mode,
                        reference_seconds=ref["seconds"].tolist(), command=args.command,
                        date=datetime.datetime.now().astimezone().isoformat(timespec="seconds"), commit=commit())
    if args.only and prev_meta.get("command"):
        data["meta"]["command"] = f"{prev_meta['command']}; then {args.command}"
    data["meta"]["refined_texels"] = int(ref["refined"].sum())
    ring = known & ~erode(known, 1) if n == 256 else None
    if ring is not None:
        c = ref["centre"]
        data["meta"]["mask_ring_penumbra_texels"] = int((ring & (c > LO) & (c < HI)).sum())
    crops = {}
    r0, r1, c0, c1 = crop_box(n)
    crops["exact"] = ref["fill"][r0:r1, c0:c1]
    crops["exact_half"] = np.where(known, ref["half"], ref["fill"])[r0:r1, c0:c1]
    crop_path = OUT / f"crops_{tag(light, n)}.npz"
    if crop_path.exists():
        crops = {**dict(np.load(crop_path)), **crops}

    scene = the_scene(light)
    pts, nrm, qid, prev = scene.floor_grid(n)
    vis, _ = make_visibility(*occluders(scene, light), backend=BACKEND)
    data["meta"]["backend"] = type(vis).__name__
    max_runs = 3 if args.quick else 5

    def record(key, label, fn, against="centre", tests_of=None, **extra):
        if args.only and not any(key.startswith(o) for o in args.only):
            return None
        log(f"{light} {n}²: {label} ...")
        try:
            (sf, tests), sec, runs = run_timed(fn, extra.pop("max_runs", max_runs))
        except Exception as exc:  # the algorithm is being changed by others: report, go on
            traceback.print_exc()
            data["methods"][key] = dict(label=label, error=f"{type(exc).__name__}: {exc}")
            save_results(light, n, data)
            return None
        sf = sf.reshape(n, n)
        s = score(sf, ref[against], known, ref["refined"])
        entry = dict(label=label, seconds=sec, runs=runs, tests_per_texel=float(tests), against=against, **s, **extra)
        data["methods"][key] = entry
        crops[key] = sf[r0:r1, c0:c1]
        (IMAGES / tag(light, n)).mkdir(parents=True, exist_ok=True)
        np.save(IMAGES / tag(light, n) / f"{key}.npy", sf.astype(np.float32))
        save_results(light, n, data)
        np.savez(crop_path, **crops)
        log(f"   {sec:.2f} s x{runs}, {tests:.1f} tests, RMSE {s['rmse']:.5f}, max {s['max_error']:.4f}, "
            f"lap {s['laplacian_rmse'] or float('nan'):.5f}")
        return entry

    bounds = occluder_bounds(scene, light)
    data["meta"]["penumbra_occluder_bounds"] = bounds is not None

    def penumbra(q):
        def fn():
            r = bake_points(PointSet(pts, nrm, qid, prev), [scene.light], vis, Settings.preset(q), **bounds_kw(bounds))
            return r.shadow_factor(), r.tests.mean()
        return fn

    def sampler(k, jitter):
        def fn():
            _, sf, t = stratified_estimate(pts, nrm, scene.light, vis, k, seed=1, jitter=jitter)
            return sf, t.mean()
        return fn

    # "standard" is the default preset; "paper" the paper's algorithm exactly.
    std = record("penumbra_standard", "Penumbra, standard preset (default)", penumbra("standard"))
    record("penumbra_paper", "Penumbra, paper preset (the paper's algorithm)", penumbra("paper"))
    high = record("penumbra_high", "Penumbra, high preset", penumbra("high"))
    old = data["methods"].get("penumbra_standard", {})
    t_paper = std["tests_per_texel"] if std else old.get("tests_per_texel", 26.0)
    t_high = (high["tests_per_texel"] if high
              else data["methods"].get("penumbra_high", {}).get("tests_per_texel", 4 * t_paper))
    km, k4, kh = max(1, round(t_paper)), max(1, round(4 * t_paper)), max(1, round(t_high))
    record("strat_matched", f"Stratified, {km} samples (matched)", sampler(km, True), requested=km)
    record("regular_matched", f"Regular grid, {km} samples (matched)", sampler(km, False), requested=km)
    record("strat_4x", f"Stratified, {k4} samples (4x)", sampler(k4, True), requested=k4)
    record("regular_4x", f"Regular grid, {k4} samples (4x)", sampler(k4, False), requested=k4)
    record("strat_high", f"Stratified, {kh} samples (= high)", sampler(kh, True), requested=kh)

    if not args.skip_cycles:
        cb = None
        radiance = float(scene.light.radiance[0, 0])
        for s in args.cycles_samples:
            if n > 256 and s > args.cycles_max_samples_1024:
                continue
            if cb is None:
                cb = CyclesBaker(light, n)
                data["meta"]["cycles"] = cb.info

            def fn(s=s, cb=cb):
                v = cb.bake(s)
                return v / (radiance * ref["F_half"]), s
            e = record(f"cycles_{s}", f"Cycles, {s} samples", fn, against="half",
                       max_runs=min(max_runs, 3 if s <= 64 else 1))
            if e is not None:
                e["lit_mean"] = lit_mean(np.load(IMAGES / tag(light, n) / f"cycles_{s}.npy"), ref)
                save_results(light, n, data)
    return data


def rescore(light, n):
    """Score the saved images again against the (possibly refined) reference."""
    data = load_results(light, n)
    if not data["methods"]:
        return
    ref = reference(light, n)
    data.setdefault("meta", {})["refined_texels"] = int(ref["refined"].sum())
    r0, r1, c0, c1 = crop_box(n)
    crop_path = OUT / f"crops_{tag(light, n)}.npz"
    crops = dict(np.load(crop_path)) if crop_path.exists() else {}
    crops["exact"] = ref["fill"][r0:r1, c0:c1]
    crops["exact_half"] = np.where(ref["known"], ref["half"], ref["fill"])[r0:r1, c0:c1]
    for key, e in data["methods"].items():
        img = IMAGES / tag(light, n) / f"{key}.npy"
        if "rmse" in e and img.exists():
            e.update(score(np.load(img).astype(np.float64), ref[e["against"]], ref["known"], ref["refined"]))
            e.pop("lit_crop_mean", None)
            if key.startswith("cycles_"):
                e["lit_mean"] = lit_mean(np.load(img), ref)
            log(f"rescored {light} {n}² {key}: RMSE {e['rmse']:.5f} max {e['max_error']:.4f}")
    save_results(light, n, data)
    np.savez(crop_path, **crops)


def run_sweep(light, args):
    n = 256
    ref = reference(light, n)
    scene = the_scene(light)
    pts, nrm, qid, prev = scene.floor_grid(n)
    vis, _ = make_visibility(*occluders(scene, light), backend=BACKEND)
    path = RESULTS / f"sweep_{tag(light, n)}.json"
    bounds = occluder_bounds(scene, light)
    rows = []
    base = Settings.preset("high")
    if args.sweep_max_depth is not None:
        base = base.with_(max_depth=args.sweep_max_depth)
    t0_ = base.subdivision_tolerance or 0.002
    tols = args.sweep or [t0_ * f for f in SWEEP_FACTORS]
    for tol in tols:
        log(f"sweep {light}: subdivision_tolerance {tol} ...")
        try:
            t0 = time.perf_counter()
            # The high preset's one knob: its depth limit and RSB tolerance follow
            # the outline tolerance (Settings.preset), so the error keeps falling.
            settings = Settings.preset("high", subdivision_tolerance=tol)
            if args.sweep_max_depth is not None:
                settings = settings.with_(max_depth=args.sweep_max_depth)
            r = bake_points(PointSet(pts, nrm, qid, prev), [scene.light], vis, settings, **bounds_kw(bounds))
            sec = time.perf_counter() - t0
        except Exception as exc:
            traceback.print_exc()
            rows.append(dict(tolerance=tol, error=f"{type(exc).__name__}: {exc}"))
            continue
        s = score(r.shadow_factor().reshape(n, n), ref["centre"], ref["known"], ref["refined"])
        rows.append(dict(tolerance=tol, max_depth=settings.max_depth, epsilon=settings.epsilon, seconds=sec,
                         tests_per_texel=float(r.tests.mean()), **s))
        log(f"   RMSE {s['rmse']:.5f} max {s['max_error']:.4f} tests {r.tests.mean():.1f} {sec:.1f} s")
        RESULTS.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(dict(light=light, n=n, base=repr(base), rows=rows), indent=1))


# ----------------------------------------------------------------- report


def machine():
    model = ""
    try:
        for ln in open("/proc/cpuinfo"):
            if ln.startswith("model name"):
                model = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        mem = f"{int(open('/proc/meminfo').readline().split()[1]) / 2 ** 20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    try:
        import bpy
        bv = bpy.app.version_string
    except ImportError:
        bv = "?"
    return f"{model or platform.processor()}, {os.cpu_count()} cores, {mem}; {platform.platform()}; " \
           f"Python {platform.python_version()}, numpy {np.__version__}, bpy {bv}"


def commit():
    """HEAD, with "-dirty" when tracked files other than docs/ (which this
    script itself rewrites between blocks) differ from it."""
    try:
        run = lambda *a: subprocess.run(["git", "-C", str(ROOT), *a], capture_output=True, text=True,  # noqa: E731
                                        check=True).stdout.strip()
        head = run("rev-parse", "--short=12", "HEAD")
        dirty = run("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)docs")
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


ORDER = ["penumbra_standard", "penumbra_paper", "penumbra_high", "penumbra_paper_nobounds", "penumbra_high_nobounds",
         "strat_matched", "regular_matched", "strat_4x", "regular_4x",
         "strat_high"] + [f"cycles_{s}" for s in CYCLES_SAMPLES]
SHORT = {"penumbra_standard": "Penumbra standard", "penumbra_paper": "Penumbra paper", "penumbra_high": "Penumbra high",
         "penumbra_paper_nobounds": "Penumbra paper (no bounds)", "penumbra_high_nobounds": "Penumbra high (no bounds)",
         "strat_matched": "Stratified matched",
         "regular_matched": "Regular grid matched", "strat_4x": "Stratified 4x", "regular_4x": "Regular grid 4x",
         "strat_high": "Stratified = high", **{f"cycles_{s}": f"Cycles {s}" for s in CYCLES_SAMPLES}}
COLOURS = {"penumbra_standard": plots.PALETTE[0], "penumbra_paper": plots.PALETTE[0], "penumbra_high": plots.PALETTE[9],
           "strat_matched": plots.PALETTE[2],
           "strat_4x": plots.PALETTE[2], "strat_high": plots.PALETTE[2], "regular_matched": plots.PALETTE[1],
           "regular_4x": plots.PALETTE[1], **{f"cycles_{s}": plots.PALETTE[3] for s in CYCLES_SAMPLES}}


def _fmt(v, f):
    return "–" if v is None else format(v, f)


def write_plots(blocks, sweeps, scene="paper"):
    DOCS.mkdir(exist_ok=True)
    written = []
    pre = "" if scene == "paper" else f"{scene}_"  # file names
    what_scene = "FIG. 7 FLOOR" if scene == "paper" else "FIG. 7 AS USERS BUILD IT"
    for n in sorted({k[1] for k in blocks}):
        for what, xkey, xlabel in (("tests", "tests_per_texel", "VISIBILITY TESTS (SAMPLES) PER TEXEL"),
                                   ("time", "seconds", "WALL SECONDS")):
            panels = []
            for light in LIGHTS:
                d = blocks.get((light, n))
                if not d:
                    continue
                m = d["methods"]
                ser = []
                groups = (("penumbra", ["penumbra_standard", "penumbra_paper", "penumbra_high"], "o"),
                          ("strat", ["strat_matched", "strat_high", "strat_4x"], "s"),
                          ("regular", ["regular_matched", "regular_4x"], "^"),
                          ("cycles", [f"cycles_{s}" for s in CYCLES_SAMPLES], "d"))
                for _g, keys, mk in groups:
                    pts = sorted((m[k][xkey], m[k]["rmse"]) for k in keys if k in m and "rmse" in m[k])
                    if pts:
                        ser.append(([p[0] for p in pts], [p[1] for p in pts], COLOURS[keys[0]], mk, True))
                panels.append((f"{light.upper()} LIGHT, {n}x{n}", ser))
            if not panels:
                continue
            leg = [("PENUMBRA (STANDARD, PAPER, HIGH)", COLOURS["penumbra_standard"], "o"),
                   ("JITTERED STRATIFIED (MATCHED, = HIGH, 4X)", COLOURS["strat_matched"], "s"),
                   ("REGULAR GRID (MATCHED, 4X)", COLOURS["regular_matched"], "^"),
                   ("CYCLES BAKE (16, 64, 256, 1024 SAMPLES)", COLOURS["cycles_16"], "d")]
            img = plots.loglog_figure(panels, xlabel, "PENUMBRA RMSE", f"{what_scene} {n}x{n}: ERROR VS "
                                      + ("TESTS PER TEXEL" if what == "tests" else "WALL TIME"), leg)
            p = DOCS / f"bench_{pre}error_vs_{what}_{n}.png"
            plots.save_png(p, img)
            written.append(p)
    # Crops side by side (256², or the largest resolution available).
    for (light, n), _d in sorted(blocks.items()):
        cp = OUT / f"crops_{tag(light, n, scene)}.npz"
        if not cp.exists():
            continue
        c = dict(np.load(cp))
        if n > 256:  # only the central crop is fully scored at 1024²
            h, w = c["exact"].shape
            c = {k: v[h // 4:h - h // 4, w // 4:w - w // 4] for k, v in c.items()}
        keys = [("exact", "EXACT"), ("penumbra_standard", "PENUMBRA STANDARD"), ("penumbra_high", "PENUMBRA HIGH"),
                ("strat_matched", "STRATIFIED MATCHED"), ("regular_matched", "REGULAR GRID"),
                ("cycles_256", "CYCLES 256")]
        scale = 4 if n == 256 else 2
        vals, errs = [], []
        for k, _ in keys:
            if k not in c:
                vals.append(None)
                errs.append(None)
                continue
            vals.append(plots.gray_panel(c[k], scale))
            refk = c["exact_half"] if k.startswith("cycles") else c["exact"]
            errs.append(None if k == "exact" else plots.diverging_panel(c[k] - refk, 0.05, scale))
        img = plots.panel_grid([vals, errs], [t for _, t in keys], ["SHADOW", "ERROR"],
                               f"{light.upper()} LIGHT {n}x{n}, CROP (ERROR: BLUE -0.05 .. RED +0.05)")
        p = DOCS / f"bench_{pre}crops_{light}_{n}.png"
        plots.save_png(p, img)
        written.append(p)
    if sweeps:
        ser, leg = [], []
        for i, (light, rows) in enumerate(sorted(sweeps.items())):
            ok = [r for r in rows if "rmse" in r]
            if not ok:
                continue
            col = plots.PALETTE[i]
            ser.append(([r["tolerance"] for r in ok], [r["rmse"] for r in ok], col, "o", True))
            ser.append(([r["tolerance"] for r in ok], [r["max_error"] for r in ok], col, "^", True))
            leg += [(f"{light.upper()}: RMSE", col, "o"), (f"{light.upper()}: MAX ERROR", col, "^")]
        if ser:
            img = plots.loglog_figure([("HIGH PRESET, 256x256", ser)], "SUBDIVISION_TOLERANCE",
                                      "PENUMBRA ERROR", "HIGH PRESET: ERROR VS SUBDIVISION TOLERANCE", leg)
            p = DOCS / f"bench_{pre}tolerance_sweep.png"
            plots.save_png(p, img)
            written.append(p)
    return written


def summary(m):
    """A few computed sentences comparing the rows of one table."""
    ok = {k: v for k, v in m.items() if "rmse" in v}
    out = []
    for p in ("penumbra_standard", "penumbra_paper", "penumbra_high"):
        if p not in ok:
            continue
        e = ok[p]
        bits = []
        for k in ("strat_matched", "regular_matched", "strat_high"):
            if k in ok:
                bits.append(f"{SHORT[k]} ({ok[k]['tests_per_texel']:.0f} tests) has {ok[k]['rmse'] / e['rmse']:.1f}x "
                            f"its RMSE")
        cyc = sorted((int(k.split("_")[1]), v) for k, v in ok.items() if k.startswith("cycles_"))
        reach = [s for s, v in cyc if v["rmse"] <= e["rmse"]]
        if reach:
            hit = dict(cyc)[reach[0]]
            bits.append(f"Cycles reaches its RMSE at {reach[0]} samples ({hit['seconds']:.2f} s, "
                        f"Penumbra takes {e['seconds'] / hit['seconds']:.2f}x that)")
        elif cyc:
            # Monte Carlo error falls as 1/sqrt(samples) (the table's Cycles rows
            # follow it): extrapolate the largest run to Penumbra's RMSE.
            n, last = cyc[-1]
            factor = (last["rmse"] / e["rmse"]) ** 2
            bits.append(f"no Cycles run up to {n} samples reaches its RMSE; at 1/sqrt(samples) Cycles would need "
                        f"about {n * factor:,.0f} samples, about {last['seconds'] * factor:,.0f} s (extrapolated "
                        f"from its {n}-sample run): {last['seconds'] * factor / e['seconds']:,.0f}x Penumbra's time")
        bits = [b for b in bits if b]
        if not bits:
            continue
        out.append(f"- {SHORT[p]} ({e['tests_per_texel']:.1f} tests/texel, {e['seconds']:.2f} s, RMSE "
                   f"{e['rmse']:.5f}): " + "; ".join(bits) + ".")
    return ([""] + out) if out else []


# Issue 17's "done when" for the user-built scene: the default (standard) preset's tests
# per texel, and the high preset's speed against Cycles at its error.
TARGET_TESTS = {"triangle": 26.2, "square": 52.4}
TARGET_SPEEDUP = 10.0


def cycles_seconds_at(methods, rmse):
    """Cycles' seconds to reach ``rmse``: its first measured run that does, else
    its largest run extrapolated at 1/sqrt(samples); (seconds, how)."""
    cyc = sorted((int(k.split("_")[1]), v) for k, v in methods.items() if k.startswith("cycles_") and "rmse" in v)
    if not cyc:
        return None, None
    for n, v in cyc:
        if v["rmse"] <= rmse:
            return v["seconds"], f"measured, {n} samples"
    n, last = cyc[-1]
    f = (last["rmse"] / rmse) ** 2
    return last["seconds"] * f, f"extrapolated from {n} samples to about {n * f:,.0f}"


def targets(light, methods):
    """The issue-17 targets, checked against one table."""
    out = []
    p, h = methods.get("penumbra_standard"), methods.get("penumbra_high")
    old = results_path(light, 256, "paper")
    old = json.loads(old.read_text())["methods"].get("penumbra_paper") if old.exists() else None
    if p and "rmse" in p:
        ok = p["tests_per_texel"] <= TARGET_TESTS[light]
        out.append(f"- Target: default (standard) preset ≤ {TARGET_TESTS[light]} tests per texel: "
                   f"{p['tests_per_texel']:.1f} "
                   f"({'met' if ok else 'NOT met'}); its RMSE {p['rmse']:.5f}"
                   + (f" (paper scene, its then-default preset: {old['rmse']:.5f}, {old['tests_per_texel']:.1f} tests)"
                      if old and "rmse" in old else "")
                   + ".")
    if h and "rmse" in h:
        sec, how = cycles_seconds_at(methods, h["rmse"])
        if sec is not None:
            x = sec / h["seconds"]
            out.append(f"- Target: high preset ≥ {TARGET_SPEEDUP:.0f}x faster than Cycles at its RMSE "
                       f"({h['rmse']:.5f}): Cycles {sec:,.1f} s ({how}) / Penumbra {h['seconds']:.2f} s = {x:,.1f}x "
                       f"({'met' if x >= TARGET_SPEEDUP else 'NOT met'}).")
    return out


def scene_report(scene):
    """The tables of one scene variant (and its plots, written): (lines, pngs)."""
    blocks = {}
    for light in LIGHTS:
        for n in (256, 1024):
            p = results_path(light, n, scene)
            if p.exists():
                blocks[(light, n)] = json.loads(p.read_text())
    sweeps, sweep_base, sweep_notes = {}, {}, {}
    for light in LIGHTS:
        p = RESULTS / f"sweep_{tag(light, 256, scene)}.json"
        if p.exists():
            sweeps[light] = json.loads(p.read_text())["rows"]
            sweep_base[light] = json.loads(p.read_text())["base"]
            sweep_notes[light] = json.loads(p.read_text()).get("note", "")
    pngs = write_plots(blocks, sweeps, scene)
    title = "Fig. 7 as users build it: " if scene == "user" else ""
    L = []
    for n in (256, 1024):
        for light in LIGHTS:
            d = blocks.get((light, n))
            if not d:
                continue
            meta = d.get("meta", {})
            L += [f"## {title}{light.capitalize()} light, {n}×{n}", "",
                  f"Exact reference on {meta.get('known_texels')} texels "
                  f"({_fmt(meta.get('reference_seconds', [None])[0], '.0f')} s centres + "
                  f"{_fmt((meta.get('reference_seconds') or [0, None])[1], '.0f')} s half-texel points, cached)"
                  + (f"; half-texel reference refined to 8×8 sub-points in {meta['refined_texels']} texels "
                     "with a jump inside" if "refined_texels" in meta else "")
                  + (f"; ring check: {meta['mask_ring_penumbra_texels']} penumbra texels on the outer ring"
                     if "mask_ring_penumbra_texels" in meta else "")
                  + (f"; Cycles sampling pattern {meta['cycles']['sampling_pattern']}" if "cycles" in meta else "")
                  + f"; mode `{meta.get('mode')}`. Run by `{meta.get('command')}` on {meta.get('date')} at "
                  f"commit `{meta.get('commit')}`.", "",
                  "| method | wall s | runs | tests / texel | penumbra RMSE | max error | max error off edges | "
                  "mean error | Laplacian RMSE | scored texels |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
            for k in ORDER:
                e = d["methods"].get(k)
                if e is None:
                    continue
                if "error" in e and "rmse" not in e:
                    L.append(f"| {e['label']} | failed: {e['error']} | | | | | | | | |")
                    continue
                L.append(f"| {e['label']} | {e['seconds']:.2f} | {e['runs']} | {e['tests_per_texel']:.1f} | "
                         f"{e['rmse']:.5f} | {e['max_error']:.4f} | {_fmt(e.get('max_error_smooth'), '.4f')} | "
                         f"{e['mean_error']:+.5f} | "
                         f"{_fmt(e.get('laplacian_rmse'), '.5f')} | {e['penumbra_texels']} |")
            L += summary(d["methods"])
            if scene == "user":
                L += targets(light, d["methods"])
            lit = [(k, d["methods"][k].get("lit_mean")) for k in ORDER if k.startswith("cycles_") and k in d["methods"]]
            lit = [f"{SHORT[k]}: {v:.4f}" for k, v in lit if v is not None]
            if lit:
                L += ["", "Units check: Cycles' mean shadow factor over scored texels in full light (exact "
                      "≥ 0.999, near the penumbra), 1 expected: " + ", ".join(lit) + "."]
            L.append("")
    if sweeps:
        L += [f"## {title}High preset: error as `subdivision_tolerance` shrinks (256²)", "",
              "`Settings.preset(\"high\", subdivision_tolerance=τ)`: the preset's one knob (its own value is "
              f"{Settings.preset('high').subdivision_tolerance}); the depth limit and RSB's ε follow τ"
              + (" (rows that lack them in the table were run before that, with depth 3 and ε 0.02 fixed)"
                 if any("max_depth" not in r for rows in sweeps.values() for r in rows) else "")
              + "; one run each."]
        notes = sorted({n for n in sweep_notes.values() if n})
        L += [f"{n}" for n in notes] + ["",
              "| light | tolerance | max depth | ε | wall s | tests / texel | penumbra RMSE | max error | "
              "Laplacian RMSE |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for light, rows in sorted(sweeps.items()):
            for r in rows:
                if "rmse" not in r:
                    L.append(f"| {light} | {r['tolerance']} | failed: {r.get('error')} | | | | | | |")
                    continue
                L.append(f"| {light} | {r['tolerance']} | {r.get('max_depth', '–')} | "
                         f"{_fmt(r.get('epsilon'), '.4f')} | "
                         f"{r['seconds']:.2f} | {r['tests_per_texel']:.1f} | "
                         f"{r['rmse']:.5f} | {r['max_error']:.4f} | {_fmt(r.get('laplacian_rmse'), '.5f')} |")
        L.append("")
    return L, pngs


def write_report(command):
    L = ["# Benchmark: Penumbra against supersampling and Cycles (Fig. 7 floor)", "",
         "Generated by `bench/cycles_compare.py` (issue 6); do not edit by hand: rerun it.", "",
         "- Command (reruns everything and rewrites this page and its plots): "
         "`.venv/bin/python bench/cycles_compare.py --full` (or `--quick`: 256² only); each table below says "
         "which command, date and commit produced it (`-dirty`: uncommitted changes to the code (outside docs/) were "
         "measured).",
         f"- Page written: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')} by `{command}`, "
         f"commit `{commit()}`.",
         f"- Machine: {machine()}",
         "- Penumbra runs `core/parallel/point_baker.bake_points` with one worker thread and, where the core has "
         "them, the occluder bounds the lightmap job uses (`penumbra_occluder_bounds` in the results JSON).",
         f"- Visibility backend for Penumbra and the supersamplers: {BACKEND} (one thread); Cycles: CPU, "
         "all cores (`threads_mode` AUTO), the bake of a DIFFUSE pass with pass_filter {DIRECT}, colour off, "
         "no denoising, adaptive sampling off, max bounces 0, margin 0.", "",
         "## What is measured", "",
         "- Scene: `dev/procedural_scenes.fig7_scene` (sphere, cone, box on a 4 m floor), triangular light "
         "(two-sided emissive triangle in Cycles) and square light (a Blender square area light, radiance = "
         "power / (π·area)). Cycles uses the same geometry built by `dev/demo.build_fig7_scene`.",
         "- Error = estimated shadow factor − exact shadow factor, over the penumbra texels (0.01 < exact < "
         "0.99). RMSE and max |error|. \"Laplacian RMSE\" is the RMSE of the 5-point discrete Laplacian of the "
         "error image over penumbra texels whose four neighbours are scored: noise and banding raise it, a "
         "smooth bias does not (for white noise of standard deviation σ it is about 4.5 σ).",
         "- Penumbra and the supersamplers are scored at texel centres. Cycles bakes each texel as the "
         "average over its central half-texel (jittered), so it is scored against the exact reference averaged "
         "over a 2×2 sub-grid of that half-texel; its shadow factor is baked value / (radiance × F), F the exact "
         "unoccluded form factor averaged the same way.",
         "- \"Max error off edges\": the max over penumbra texels that no hard shadow edge crosses (edge "
         "texels: the centre and 2×2 half-texel values differ by > 0.002, or a 4-neighbour differs by > 0.1; "
         "the contact shadows at the bases of the cone and the box). In edge texels Cycles' half-texel "
         "reference is recomputed on an 8×8 sub-grid, but a texel's value there still depends on exactly "
         "how its footprint is sampled.",
         "- Tests per texel: visibility (shadow-ray) tests counted by the backend; for Cycles, the sample count "
         "(one light sample and one BSDF ray per sample; Cycles' rays are not counted).",
         "- Supersampling: `dev/reference.stratified_estimate`, the light fan-triangulated, a g×g grid per "
         "triangle (so the actual test count differs from the request), jittered (stratified) or cell centres "
         "(regular grid, the paper's Fig. 7 baseline). \"Matched\" = the tests per texel of the standard (default) "
         "preset, \"4x\" = four times that, \"= high\" = the tests of the high preset.",
         "- Wall seconds: median over the number of runs given (5 runs when one takes under 2 s, 3 under 20 s, "
         "1 otherwise; `--quick` at most 3; Cycles at 256 and 1024 samples once).",
         "- Exact reference: `dev/reference.exact_form_factor` (convex occluders, shapely), cached under "
         "`out/bench/cache/`. Computed only on texels where a 256-sample jittered estimate is strictly between "
         "0 and 1, dilated by 3 texels (256²; the ring check counts penumbra texels on the outer ring of "
         "that set: 0 means the set is wide enough). At 1024² (too slow in full) it is computed on a sub-set: "
         "the lattice of every 4th row and column plus all texels of a central crop "
         f"(rows {crop_box(1024, True)[0]}–{crop_box(1024, True)[1]}, cols {crop_box(1024, True)[2]}–"
         f"{crop_box(1024, True)[3]}); the Laplacian there comes from the crop only.",
         "- Two versions of the scene. **As users build it** (the default, `--scene user`): the sphere rests "
         "on the floor like the cone and the box, and the emissive triangle keeps Blender's default "
         "*Visibility › Shadow* on, so in Cycles it casts shadows and Penumbra gets it among the occluders, as "
         "the lightmap job gathers them (the exact reference is unchanged by it: a light cannot block a segment "
         "that ends on itself). **As the paper drew it** (`--scene paper`, the tables without a prefix): the "
         "sphere floats 2 cm above the floor and the triangle's shadow is off. Cached references are keyed by a "
         "hash of the geometry.", ""]
    pngs = []
    for scene in SCENES:
        lines, p = scene_report(scene)
        L += lines
        pngs += p
    # Other scripts' sections (bench/room.py); not this script's own partial ones (--section-only).
    L += kept_sections(DOCS / "benchmark.md", skip=tuple(f"fig7_{sc}" for sc in SCENES))
    if pngs:
        L += ["## Plots", ""]
        for p in pngs:
            L += [f"![{p.stem}]({p.name})", ""]
    (DOCS / "benchmark.md").write_text("\n".join(L))
    log(f"wrote {DOCS / 'benchmark.md'} and {len(pngs)} plots")


# ----------------------------------------------------------------- main


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="256² only, at most 3 runs per timing")
    g.add_argument("--full", action="store_true", help="256² and 1024² (default)")
    g.add_argument("--report", action="store_true", help="only rewrite docs/benchmark.md and plots from saved results")
    g.add_argument("--section-only", action="store_true", help="write only the --scene's tables from saved results, "
                   "as a section of the existing page (the rest of the page is left as it is)")
    g.add_argument("--rescore", action="store_true", help="score the saved images again (after a reference change), "
                   "then rewrite the report")
    ap.add_argument("--res", type=int, nargs="+", choices=(256, 1024), help="override the resolutions")
    ap.add_argument("--lights", nargs="+", choices=LIGHTS, default=list(LIGHTS))
    ap.add_argument("--scene", choices=tuple(SCENES), default="user", help="user: as users build it in Blender "
                    "(sphere resting on the floor, the light's shadow on; the default); paper: as the paper drew it")
    ap.add_argument("--only", nargs="+", help="run only methods whose key starts with one of these "
                    "(penumbra_paper, penumbra_high, strat_, regular_, cycles_)")
    ap.add_argument("--skip-cycles", action="store_true")
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--cycles-samples", type=int, nargs="+", default=list(CYCLES_SAMPLES))
    ap.add_argument("--cycles-max-samples-1024", type=int, default=1024,
                    help="largest Cycles sample count at 1024² (1024 samples take about 15 min per light)")
    ap.add_argument("--sweep", type=float, nargs="+", help="subdivision tolerances to sweep "
                    "(default: the high preset's value times 8, 4, ..., 1/16)")
    ap.add_argument("--sweep-max-depth", type=int, help="override the high preset's max_depth in the sweep")
    args = ap.parse_args(argv)
    args.mode = "quick" if args.quick else "full"
    global SCENE
    SCENE = args.scene
    command = " ".join([".venv/bin/python", "bench/cycles_compare.py", *(argv if argv is not None else sys.argv[1:])])
    args.command = command
    CACHE.mkdir(parents=True, exist_ok=True)
    if args.section_only:
        lines, pngs = scene_report(SCENE)
        write_doc_section(DOCS / "benchmark.md", f"fig7_{SCENE}",
                          [f"Tables of `{command}` (a partial run, inserted into the page as it was; the full run "
                           "rewrites the page).", "", *lines, *[f"![{p.stem}]({p.name})\n" for p in pngs]])
        return
    if args.rescore:
        for n in (256, 1024):
            for light in args.lights:
                rescore(light, n)
    elif not args.report:
        res = args.res or ([256] if args.quick else [256, 1024])
        for n in res:
            for light in args.lights:
                run_block(light, n, args)
                write_report(command)
        if not args.skip_sweep and 256 in res:
            for light in args.lights:
                run_sweep(light, args)
    write_report(command)


if __name__ == "__main__":
    main()
