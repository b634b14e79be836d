"""The room with all six kinds of light, each against Cycles: rectangle, disk, emissive screen, point, spot, sun.

    .venv/bin/python bench/room_six_lights.py [--res 64] [--ref-samples 4096] [--samples 256] [--supersample 8]

Scene: ``bench/room_scene.build_room`` plus three lamps as a user adds them
(``add_lamps``): ``PointLamp`` (radius 0.2 m, Soft Falloff on, Blender's
default), ``SpotLamp`` (radius 0.15 m, 70 degree cone, blend 0.3) and
``Sun`` (4 degrees, 2 W/m^2). Each light is baked alone: Penumbra through
``api.bake_lightmaps`` (irradiance, the default preset, ``lights=[name]``);
Cycles' DIFFUSE direct bake (colour off, no denoising, adaptive sampling
off) with every other light switched off (lamps' power 0, the screen's
emission 0: it still casts its shadow), at ``--samples`` and at
``--ref-samples`` for the reference (cached under out/bench/cache/, keyed
by a hash of this file and room_scene.py). Scored texels as in
``bench/room.py`` (``scored_masks``). Per light: Penumbra's mean / the
reference's, and the relative RMSE of Penumbra and of Cycles at
``--samples`` against the reference, both corrected for the reference's own
noise (sigma^2 / S, sigma^2 from the ``--samples`` run).

Like for like (``--supersample``, 8 for the figures in the notes): Cycles'
bake value is not the texel centre's. It jitters every sample uniformly
over a square about the texel centre (the central half up to Blender 5.1,
the whole texel from 5.2: ``dev/cycles_bake``) and rejects a jittered point that
leaves the triangle the texel centre lies on (``footprint_weights``), so
across a sharp shadow edge, and at every texel whose footprint straddles a
triangle edge (the diagonal of a quad), a texel-centre value and Cycles'
average differ by design, and Cycles at any sample count shares that
difference (a high-sample reference favours Cycles-256 there). With
``--supersample SS`` Penumbra bakes at SS x the resolution and each texel
scores the mean of the sub-texels of that same footprint (that square, on
the centre's triangle), the same way for every light; texels whose centre
lies exactly on a triangle edge (whose triangle is the rasteriser's choice)
are left out. The alternative, masking texels near shadow edges as
``bench/room.py`` masks contact edges, would drop exactly the penumbrae.
"""
from __future__ import annotations

import argparse
import hashlib
import inspect
import json
import math
import time

import numpy as np
import room
import room_scene
from _common import ROOT

LAMPS = ("PointLamp", "SpotLamp", "Sun")
ALL_LIGHTS = room_scene.LIGHTS + LAMPS


def add_lamps():
    import bpy

    scene = bpy.context.scene
    point = bpy.data.lights.new("PointLamp", "POINT")
    point.energy = 150.0
    point.shadow_soft_size = 0.2
    ob = bpy.data.objects.new("PointLamp", point)
    ob.location = (1.6, -0.8, 1.9)
    scene.collection.objects.link(ob)

    spot = bpy.data.lights.new("SpotLamp", "SPOT")
    spot.energy = 300.0
    spot.shadow_soft_size = 0.15
    spot.spot_size = math.radians(70.0)
    spot.spot_blend = 0.3
    ob = bpy.data.objects.new("SpotLamp", spot)
    ob.location = (0.3, 0.2, 2.4)
    ob.rotation_euler = (math.radians(-20.0), math.radians(10.0), 0.0)
    scene.collection.objects.link(ob)

    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy = 2.0
    sun.angle = math.radians(4.0)
    ob = bpy.data.objects.new("Sun", sun)
    ob.rotation_euler = (math.radians(35.0), math.radians(-15.0), 0.0)
    scene.collection.objects.link(ob)
    bpy.context.view_layer.update()


def only(name):
    """Switch every light but ``name`` off for Cycles (the screen keeps casting shadows)."""
    import bpy

    for n in ALL_LIGHTS:
        ob = bpy.data.objects[n]
        on = n == name
        if ob.type == "LIGHT":
            ob.data.energy = ob.data["penumbra_energy"] if on else 0.0
        else:
            node = ob.data.materials[0].node_tree.nodes["Emission"]
            node.inputs["Strength"].default_value = ob.data["penumbra_strength"] if on else 0.0


def cycles_setup(res):
    import bpy

    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    for k, v in room.CYCLES_SETTINGS.items():
        setattr(sc.cycles, k, v)
    sc.render.bake.margin = 0
    images = {}
    for name in room_scene.RECEIVERS:
        ob = bpy.data.objects[name]
        img = bpy.data.images.new(f"Bake_{name}", res, res, float_buffer=True)
        mat = ob.data.materials[0]
        tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
        tex.image = img
        mat.node_tree.nodes.active = tex
        images[name] = img
    for n in ALL_LIGHTS:
        ob = bpy.data.objects[n]
        if ob.type == "LIGHT":
            ob.data["penumbra_energy"] = ob.data.energy
        else:
            strength = ob.data.materials[0].node_tree.nodes["Emission"].inputs["Strength"]
            ob.data["penumbra_strength"] = strength.default_value
    return images


def cycles_bake(images, res, samples, seed):
    import bpy

    sc = bpy.context.scene
    sc.cycles.samples = samples
    sc.cycles.seed = seed
    bpy.ops.object.select_all(action="DESELECT")
    for name in room_scene.RECEIVERS:
        bpy.data.objects[name].select_set(True)
    bpy.context.view_layer.objects.active = bpy.data.objects[room_scene.RECEIVERS[0]]
    t0 = time.perf_counter()
    bpy.ops.object.bake(**room.BAKE)
    sec = time.perf_counter() - t0
    return {n: np.array(img.pixels[:], dtype=np.float64).reshape(res, res, 4)[..., :3].mean(axis=2)
            for n, img in images.items()}, sec


def footprint_weights(res, ss):
    """{receiver: (weights (res, ss, res, ss), edge_centre (res, res) bool)}: the sub-texels of a
    res * ss raster that Cycles' bake averages for each texel of the res raster. Cycles jitters each
    sample uniformly over a square about the texel centre (``dev/cycles_bake``: the central half
    up to Blender 5.1, the whole texel from 5.2) and, when the jittered point leaves the triangle
    the texel centre lies on, draws again (``bake_jitter_barycentric`` in
    ``kernel/integrator/init_from_bake.h``): the average is over (that square) x (that triangle).
    So: sub-texels whose centre is in the square, covered, and on the same triangle as the
    texel's centre. ``edge_centre``: texels whose centre lies on a
    triangle edge (within 1e-9 in barycentrics), whose triangle, hence footprint, is ambiguous."""
    import bpy

    from penumbra.core.points import raster
    from penumbra.dev import cycles_bake
    from penumbra.pipeline import gather

    dg = bpy.context.evaluated_depsgraph_get()
    c = (np.arange(ss) + 0.5) / ss
    central = np.abs(c - 0.5) < 0.5 * cycles_bake.footprint_width(bpy.app.version)
    out = {}
    for name in room_scene.RECEIVERS:
        rec = gather.gather_receiver(dg, bpy.data.objects[name], room_scene.UV_MAP)
        top = raster.rasterize(rec.uv, rec.positions, rec.normals, (res, res), margin=0)
        face = np.full((res, res), -1)
        inside = top.inside
        face[top.xy[inside, 1], top.xy[inside, 0]] = top.face[inside]
        edge = np.zeros((res, res), bool)
        edge[top.xy[inside, 1], top.xy[inside, 0]] = top.barycentric[inside].min(axis=1) < 1e-9
        sub = raster.rasterize(rec.uv, rec.positions, rec.normals, (res * ss, res * ss), margin=0)
        sface = np.full((res * ss, res * ss), -2)
        si = sub.inside
        sface[sub.xy[si, 1], sub.xy[si, 0]] = sub.face[si]
        w = (sface.reshape(res, ss, res, ss) == face[:, None, :, None])
        w &= central[None, :, None, None] & central[None, None, None, :]
        out[name] = (w.astype(np.float64), edge)
    return out


def cache_path(light, res, samples, seed):
    import bpy

    h = hashlib.sha256((ROOT / "bench" / "room_scene.py").read_bytes())
    h.update(inspect.getsource(add_lamps).encode())  # the scene, not how it is scored
    h.update(json.dumps(dict(light=light, res=res, samples=samples, seed=seed, bpy=bpy.app.version_string),
                        sort_keys=True).encode())
    return room.CACHE / f"room6_{light}_{res}_{samples}_{h.hexdigest()[:12]}.npz"


def reference(images, light, res, samples, seed=1):
    path = cache_path(light, res, samples, seed)
    if path.exists():
        return dict(np.load(path)), path
    room.log(f"   reference: Cycles {samples} samples for {light} (not cached) ...")
    only(light)
    ref, sec = cycles_bake(images, res, samples, seed)
    room.CACHE.mkdir(parents=True, exist_ok=True)
    np.savez(path, **ref)
    room.log(f"   {sec:.0f} s, cached as {path.name}")
    return ref, path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, default=64)
    ap.add_argument("--ref-samples", type=int, default=4096)
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--contact", type=float, default=2.0)
    ap.add_argument("--lights", nargs="*", default=list(ALL_LIGHTS))
    ap.add_argument("--supersample", type=int, default=1,
                    help="bake Penumbra at this many times the resolution and score, per texel, the mean of "
                         "the sub-texels Cycles' jittered bake averages (footprint_weights), so sharp shadow "
                         "edges are compared like for like (multiples of 4: 8 gives 4 x 4 per texel)")
    args = ap.parse_args()
    import bpy  # noqa: F401

    from penumbra import api

    names = room_scene.build_room()
    add_lamps()
    res = args.res
    pen = {}
    ss = args.supersample
    footprint = None
    for light in args.lights:
        t0 = time.perf_counter()
        out = api.bake_lightmaps(names, lights=[light], settings=api.BakeSettings(mode="irradiance",
                                                                                  resolution=res * ss))
        arrays = {n: out.arrays[f"{n}/irradiance"][..., :3].mean(axis=2) for n in names}
        if ss > 1:
            if footprint is None:
                footprint = footprint_weights(res, ss)
            arrays = {n: (a.reshape(res, ss, res, ss) * footprint[n][0]).sum(axis=(1, 3))
                      / np.maximum(footprint[n][0].sum(axis=(1, 3)), 1e-300) for n, a in arrays.items()}
        pen[light] = (arrays, time.perf_counter() - t0, out.stats["tests_per_texel_mean"])
        room.log(f"Penumbra {light}: {pen[light][1]:.1f} s, {pen[light][2]:.1f} tests/texel")
    images = cycles_setup(res)
    masks = room.scored_masks(res, args.contact)
    if ss > 1:
        for n in names:
            # Texels whose centre lies on a triangle edge: which triangle Cycles bakes them from, and so
            # which part of the footprint it samples, is its rasteriser's choice.
            masks[n]["mask"] = masks[n]["mask"] & ~footprint[n][1] & (footprint[n][0].sum(axis=(1, 3)) > 0)
            masks[n]["edge_centre"] = int(footprint[n][1].sum())
    rows = {}
    arrays_out = {}
    for light in args.lights:
        ref, _ = reference(images, light, res, args.ref_samples)
        only(light)
        cyc, sec = cycles_bake(images, res, args.samples, seed=7)
        S, s = args.ref_samples, args.samples
        row = {}
        # Texels where the reference is smooth (its 3 x 3 neighbourhood within 10 % of the receiver's
        # mean): there a texel's centre and Cycles' central-half average agree, so this score sees the
        # shading, not how a sharp shadow edge is sampled inside a texel.
        smooth = {}
        for n in names:
            r = ref[n]
            pad = np.pad(r, 1, mode="edge")
            win = np.stack([pad[1 + dy:1 + dy + res, 1 + dx:1 + dx + res] for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
            m = masks[n]["mask"]
            smooth[n] = m & (win.max(axis=0) - win.min(axis=0) < 0.1 * max(r[m].mean(), 1e-30))
        for who, est in (("penumbra", pen[light][0]), (f"cycles_{s}", cyc)):
            num = den = d2 = var = 0.0
            for n in names:
                m = masks[n]["mask"]
                num += est[n][m].sum()
                den += ref[n][m].sum()
                d2 += ((est[n][m] - ref[n][m]) ** 2).sum()
                sig2 = ((cyc[n][m] - ref[n][m]) ** 2).sum() / (1 / s + 1 / S)  # one-sample variance, summed
                var += sig2 / S
            count = sum(int(masks[n]["mask"].sum()) for n in names)
            mean = den / count
            row[who] = dict(mean_ratio=num / den, rel_rmse=math.sqrt(d2 / count) / mean,
                            rel_rmse_corrected=math.sqrt(max(d2 - var, 0.0) / count) / mean)
            sd2 = sum(((est[n][smooth[n]] - ref[n][smooth[n]]) ** 2).sum() for n in names)
            sc = sum(int(smooth[n].sum()) for n in names)
            svar = sum((((cyc[n][smooth[n]] - ref[n][smooth[n]]) ** 2).sum() / (1 / s + 1 / S)) / S for n in names)
            row[who].update(smooth_texels=sc,
                            smooth_rel_rmse_corrected=math.sqrt(max(sd2 - svar, 0.0) / max(sc, 1)) / mean)
        row["penumbra"].update(seconds=pen[light][1], tests_per_texel=pen[light][2], scored_texels=count,
                               edge_centre_texels=sum(masks[n].get("edge_centre", 0) for n in names))
        row[f"cycles_{s}"]["seconds"] = sec
        rows[light] = row
        arrays_out.update({f"{light}/{who}/{n}": a[n] for who, a in (("penumbra", pen[light][0]), ("cycles", cyc),
                                                                      ("reference", ref)) for n in names})
        p, c = row["penumbra"], row[f"cycles_{s}"]
        print(f"{light:10s} mean ratio {p['mean_ratio']:.4f}  rel RMSE Penumbra {p['rel_rmse_corrected']:.4f} "
              f"Cycles {s} {c['rel_rmse_corrected']:.4f}; smooth texels ({p['smooth_texels']}) Penumbra "
              f"{p['smooth_rel_rmse_corrected']:.4f} Cycles {c['smooth_rel_rmse_corrected']:.4f}  "
              f"({p['tests_per_texel']:.1f} tests/texel, {p['seconds']:.0f} s; Cycles {s}: {sec:.0f} s; "
              f"{count} texels scored, {p['edge_centre_texels']} left out on triangle edges)", flush=True)
    room.RESULTS.mkdir(parents=True, exist_ok=True)
    path = room.RESULTS / f"room_six_lights_{res}{f'_ss{ss}' if ss > 1 else ''}.json"
    path.write_text(json.dumps(dict(res=res, supersample=ss, ref_samples=args.ref_samples, samples=args.samples,
                                    lights=rows),
                               indent=1))
    np.savez_compressed(path.with_suffix(".npz"), **arrays_out)
    print(f"saved {path.relative_to(ROOT)} (and the images: .npz)")


if __name__ == "__main__":
    main()
