"""The room benchmark: Penumbra's irradiance bake against Cycles on a user-built room.

    .venv/bin/python bench/room.py                    # 128² per receiver, Cycles 256/1024 + 8192 reference
    .venv/bin/python bench/room.py --res 32 --ref-samples 256 --samples 16 64   # quick development run
    .venv/bin/python bench/room.py --res 1024 --memory-only   # peak memory of the bake at 3 x 1024²
    .venv/bin/python bench/room.py --report           # rewrite the room section of docs/benchmark.md

Scene: ``bench/room_scene.build_room`` (floor, wall and table top as
receivers with a ``Lightmap`` UV map; a rectangle and a disk area light and
an emissive screen; table, torus, subdivided Suzanne, 24 linked-duplicate
stools, objects in contact), built as a user would.

Measured: Penumbra through ``api.bake_lightmaps`` (mode irradiance, the
default preset, the bake's own workers), in a subprocess whose
peak RSS is the bake's memory (``os.wait4``; with worker processes, the
summed RSS of the process tree, sampled every 0.1 s); Cycles' DIFFUSE bake with
pass_filter {DIRECT}, colour off (CPU, no denoising, adaptive sampling off,
max bounces 0, margin 0) of all receivers in one call, at the requested
sample counts, each with its own seed. The reference is Cycles at
``--ref-samples`` (8192), cached under ``out/bench/cache/`` keyed by a hash
of ``room_scene.py``, the resolution, the samples, the seed and the Cycles
settings.

Scored texels: texel centres inside a UV triangle (not margin texels), not
on a UV island's border (4-neighbour outside the island's coverage), and not
within ``--contact`` (2) texel sizes of another object's surface
(``mathutils.bvhtree.BVHTree.find_nearest`` over every other shadow-casting
object; texel size = sqrt(world area / texel area) of the texel's triangle):
at hard contact edges a texel-centre value and Cycles' half-texel average
differ by design. Errors are relative to each receiver's mean reference
irradiance. Reference noise: mean (Cycles_s - reference)² = σ²(1/s + 1/S) for
independent seeds, so σ² per texel comes from the s-sample runs; Penumbra's
corrected squared error is its raw one minus σ²/S, and Cycles needs σ²/e²
samples to reach error e (seconds scaled from its largest measured run).
"""
from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import subprocess
import sys
import time

import numpy as np
import room_scene
from _common import ROOT, commit_of_code, write_doc_section

OUT = ROOT / "out" / "bench"
CACHE = OUT / "cache"
RESULTS = OUT / "results"
DOCS = ROOT / "docs"
CYCLES_SETTINGS = dict(device="CPU", use_denoising=False, use_adaptive_sampling=False, max_bounces=0)
BAKE = dict(type="DIFFUSE", pass_filter={"DIRECT"}, margin=0, uv_layer=room_scene.UV_MAP)


def log(*a):
    print(time.strftime("%H:%M:%S"), *a, flush=True)


# ----------------------------------------------------------------- Penumbra (in a subprocess)


def penumbra_child(res, out_path, workers=None):
    """Build the room, bake it with the API, save arrays and stats (the child's side).
    ``workers``: None for the bake's own choice (all cores)."""
    import resource

    import bpy  # noqa: F401

    from penumbra import api

    names = room_scene.build_room()
    rss_scene = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    extra = {} if workers is None else {"workers": workers}
    out = api.bake_lightmaps(names, settings=api.BakeSettings(mode="irradiance", resolution=res, **extra))
    sec = time.perf_counter() - t0
    np.savez(out_path, **{n: out.arrays[f"{n}/irradiance"] for n in names})
    stats = dict(out.stats, wall_seconds=sec, rss_before_bake_kib=rss_scene, warnings=list(out.warnings))
    with open(str(out_path) + ".json", "w") as f:
        json.dump(stats, f, indent=1, default=str)


def _tree_memory_kib(root):
    """(summed VmRSS, {pid: VmHWM}) in KiB of process ``root`` and all its
    descendants (Linux /proc)."""
    kids, rss, hwm = {}, {}, {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{d}/status") as f:
                fields = {k: int(v.split()[0]) for k, _, v in (ln.partition(":") for ln in f)
                          if k in ("VmRSS", "VmHWM")}
            rss[int(d)], hwm[int(d)] = fields.get("VmRSS", 0), fields.get("VmHWM", 0)
            kids.setdefault(ppid, []).append(int(d))
        except (OSError, ValueError, IndexError):
            continue
    total, peaks, todo = 0, {}, [root]
    while todo:
        p = todo.pop()
        total += rss.get(p, 0)
        if p in hwm:
            peaks[p] = hwm[p]
        todo += kids.get(p, [])
    return total, peaks


def run_penumbra(res, workers=None):
    """(arrays {receiver: (res, res, 3)}, stats with peak_rss_mib) from a child process
    (``workers``: None for the bake's own choice, all cores).

    The bake may start worker processes: ``peak_tree_rss_mib`` is the peak of the
    summed RSS of the child and its workers (sampled every 0.1 s), ``peak_rss_mib``
    the largest single process's peak (``os.wait4``), ``peak_main_rss_mib`` and
    ``peak_worker_rss_mib`` the bake's own process's and each worker's peak
    (VmHWM, the last sample before each ended: a worker is killed at the end)."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    tag = "" if workers is None else f"_w{workers}"
    path = OUT / f"room_penumbra_{res}{tag}.npz"
    cmd = [sys.executable, str(ROOT / "bench" / "room.py"), "--child", "--res", str(res), "--child-out", str(path)]
    if workers is not None:
        cmd += ["--child-workers", str(workers)]
    err_path = OUT / f"room_penumbra_{res}{tag}.stderr"
    with open(err_path, "w") as err_file:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err_file)
        tree, hwm = 0, {}
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            total, peaks = _tree_memory_kib(proc.pid)
            tree = max(tree, total)
            for p, v in peaks.items():
                hwm[p] = max(hwm.get(p, 0), v)
            time.sleep(0.1)
    err = err_path.read_text()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"Penumbra child failed ({proc.returncode}):\n{err[-3000:]}")
    stats = json.loads(open(str(path) + ".json").read())
    stats["peak_rss_mib"] = usage.ru_maxrss / 1024.0  # Linux: KiB
    stats["peak_tree_rss_mib"] = max(tree, usage.ru_maxrss) / 1024.0
    stats["peak_main_rss_mib"] = hwm.pop(proc.pid, 0) / 1024.0
    stats["peak_worker_rss_mib"] = [v / 1024.0 for _, v in sorted(hwm.items())]
    stats["rss_before_bake_mib"] = stats.pop("rss_before_bake_kib") / 1024.0
    arrays = dict(np.load(path))
    return arrays, stats


# ----------------------------------------------------------------- Cycles


class CyclesRoom:
    """The room in this process, with one float image per receiver for Cycles' bake."""

    def __init__(self, res):
        import bpy

        self.bpy, self.res = bpy, res
        self.names = room_scene.build_room()
        sc = bpy.context.scene
        sc.render.engine = "CYCLES"
        for k, v in CYCLES_SETTINGS.items():
            setattr(sc.cycles, k, v)
        sc.render.bake.margin = 0
        self.scene = sc
        self.images = {}
        for name in self.names:
            ob = bpy.data.objects[name]
            img = bpy.data.images.new(f"Bake_{name}", res, res, float_buffer=True)
            mat = ob.data.materials[0]
            tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
            tex.image = img
            mat.node_tree.nodes.active = tex
            self.images[name] = img

    def bake(self, samples, seed):
        """({receiver: (res, res) mean RGB, bottom-up}, wall seconds)."""
        bpy = self.bpy
        self.scene.cycles.samples = samples
        self.scene.cycles.seed = seed
        bpy.ops.object.select_all(action="DESELECT")
        for name in self.names:
            bpy.data.objects[name].select_set(True)
        bpy.context.view_layer.objects.active = bpy.data.objects[self.names[0]]
        t0 = time.perf_counter()
        bpy.ops.object.bake(**BAKE)
        sec = time.perf_counter() - t0
        out = {}
        for name, img in self.images.items():
            px = np.array(img.pixels[:], dtype=np.float64).reshape(self.res, self.res, 4)
            out[name] = px[..., :3].mean(axis=2)
        return out, sec


def cache_key(res, samples, seed):
    import bpy

    h = hashlib.sha256((ROOT / "bench" / "room_scene.py").read_bytes())
    h.update(json.dumps(dict(res=res, samples=samples, seed=seed, cycles=CYCLES_SETTINGS,
                             bake={k: sorted(v) if isinstance(v, set) else v for k, v in BAKE.items()},
                             bpy=bpy.app.version_string), sort_keys=True).encode())
    return h.hexdigest()[:16]


def reference(cyc, samples, seed=1):
    path = CACHE / f"room_ref_{cyc.res}_{samples}_{cache_key(cyc.res, samples, seed)}.npz"
    if path.exists():
        d = dict(np.load(path))
        sec = float(d.pop("_seconds"))
        log(f"reference: cached {path.name} ({sec:.0f} s when baked)")
        return d, sec, path
    log(f"reference: Cycles {samples} samples at {cyc.res}² (not cached) ...")
    ref, sec = cyc.bake(samples, seed)
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez(path, _seconds=np.array(sec), **ref)
    log(f"   {sec:.0f} s, cached as {path}")
    return ref, sec, path


# ----------------------------------------------------------------- which texels are scored


def scored_masks(res, contact_texels):
    """{receiver: dict(mask (res, res) bool, inside, contact, border counts)} for the room
    built in this process."""
    import bpy

    from mathutils.bvhtree import BVHTree

    from penumbra.core.points import raster
    from penumbra.pipeline import gather

    dg = bpy.context.evaluated_depsgraph_get()
    out = {}
    for name in room_scene.RECEIVERS:
        rec = gather.gather_receiver(dg, bpy.data.objects[name], room_scene.UV_MAP)
        ts = raster.rasterize(rec.uv, rec.positions, rec.normals, (res, res), margin=0)
        inside = np.zeros((res, res), bool)
        xy = ts.xy[ts.inside]
        inside[xy[:, 1], xy[:, 0]] = True
        island = np.full((res, res), -1)
        island[ts.xy[:, 1], ts.xy[:, 0]] = ts.island
        border = np.zeros_like(inside)
        for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nb = np.full_like(island, -2)
            ys = slice(max(0, dy), res + min(0, dy))
            yd = slice(max(0, -dy), res + min(0, -dy))
            xs = slice(max(0, dx), res + min(0, dx))
            xd = slice(max(0, -dx), res + min(0, -dx))
            nb[yd, xd] = island[ys, xs]
            nin = np.zeros_like(inside)
            nin[yd, xd] = inside[ys, xs]
            border |= (nb != island) | ~nin
        P = rec.positions
        a_world = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
        U = rec.uv
        a_uv = 0.5 * np.abs((U[:, 1, 0] - U[:, 0, 0]) * (U[:, 2, 1] - U[:, 0, 1])
                            - (U[:, 2, 0] - U[:, 0, 0]) * (U[:, 1, 1] - U[:, 0, 1]))
        texel = np.sqrt(a_world / np.maximum(a_uv * res * res, 1e-300))[ts.face]
        verts, tris = gather.gather_occluders(dg, exclude=(name,))
        tree = BVHTree.FromPolygons(verts.tolist(), tris.tolist())
        contact = np.zeros_like(inside)
        for i in np.flatnonzero(ts.inside):
            hit = tree.find_nearest(ts.points[i], contact_texels * texel[i])
            if hit[0] is not None:
                contact[ts.xy[i, 1], ts.xy[i, 0]] = True
        mask = inside & ~border & ~contact
        out[name] = dict(mask=mask, inside=int(inside.sum()), border=int((inside & border).sum()),
                         contact=int((inside & ~border & contact).sum()), scored=int(mask.sum()),
                         texel_size_mm=float(np.median(texel) * 1000))
    return out


# ----------------------------------------------------------------- scoring


def score(est, ref, mask):
    e, r = est[mask], ref[mask]
    m = float(r.mean())
    d = e - r
    return dict(mean_ref=m, mean_ratio=float(e.mean() / m), mse=float(np.mean(d ** 2)),
                rel_rmse=float(np.sqrt(np.mean(d ** 2)) / m), rel_max=float(np.abs(d).max() / m))


def noise_model(runs, ref, masks, ref_samples):
    """σ² per receiver (one sample, mean over scored texels) from Cycles' own runs:
    mean (C_s - ref)² = σ² (1/s + 1/S) for independent seeds; the mean over runs."""
    sig = {}
    for name, mk in masks.items():
        est = [np.mean((img[name][mk["mask"]] - ref[name][mk["mask"]]) ** 2) / (1 / s + 1 / ref_samples)
               for s, (img, _) in runs.items()]
        sig[name] = float(np.mean(est))
    return sig


def pooled(masks, weight_key="scored"):
    """Texel-weighted mean of per-receiver values."""
    w = {n: masks[n][weight_key] for n in masks}
    tot = sum(w.values())
    return lambda f: sum(w[n] * f(n) for n in masks) / tot


# ----------------------------------------------------------------- main run


def run(args):
    res = args.res
    log(f"Penumbra: irradiance bake at {res}² x {len(room_scene.RECEIVERS)} (subprocess) ...")
    pen, pstats = run_penumbra(res)
    log(f"   {pstats['wall_seconds']:.1f} s, {pstats['tests_per_texel_mean']:.1f} tests/texel, "
        f"peak RSS {pstats['peak_rss_mib']:.0f} MiB (process tree {pstats['peak_tree_rss_mib']:.0f} MiB; "
        f"bake process {pstats['peak_main_rss_mib']:.0f} MiB, workers "
        f"{', '.join(f'{w:.0f}' for w in pstats['peak_worker_rss_mib']) or 'none'} MiB)")
    data = dict(meta=dict(res=res, command=args.command, commit=commit_of_code(),
                          date=datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
                          contact_texels=args.contact, ref_samples=args.ref_samples),
                penumbra=dict(seconds=pstats["wall_seconds"], tests_per_texel=pstats["tests_per_texel_mean"],
                              peak_rss_mib=pstats["peak_rss_mib"], peak_tree_rss_mib=pstats["peak_tree_rss_mib"],
                              peak_main_rss_mib=pstats["peak_main_rss_mib"],
                              peak_worker_rss_mib=pstats["peak_worker_rss_mib"],
                              rss_before_bake_mib=pstats["rss_before_bake_mib"],
                              workers=pstats["settings"]["workers"], backend=pstats["settings"]["backend"],
                              quality=pstats["settings"]["quality"], seconds_stages=pstats.get("seconds"),
                              configuration_counts=pstats.get("configuration_counts"),
                              dominant_configuration_texels=pstats.get("dominant_configuration_texels"),
                              receivers={r["name"]: dict(tests_per_texel=r["tests_per_texel_mean"])
                                         for r in pstats["receivers"]},
                              lights=pstats["lights"], warnings=pstats["warnings"]))
    if args.memory_only:
        save(data, res, suffix="_memory")
        return data
    cyc = CyclesRoom(res)
    masks = scored_masks(res, args.contact)
    ref, ref_sec, ref_path = reference(cyc, args.ref_samples)
    data["meta"].update(reference_seconds=ref_sec, reference_cache=str(ref_path.relative_to(ROOT)),
                        masks={n: {k: v for k, v in m.items() if k != "mask"} for n, m in masks.items()})
    runs = {}
    for s in args.samples:
        log(f"Cycles {s} samples ...")
        runs[s] = cyc.bake(s, seed=1000 + s)
        log(f"   {runs[s][1]:.1f} s")
    sig = noise_model(runs, ref, masks, args.ref_samples)
    P = {n: pen[n][..., :3].mean(axis=2) for n in masks}
    rows = {"penumbra": {n: score(P[n], ref[n], masks[n]["mask"]) for n in masks}}
    for s, (img, _) in runs.items():
        rows[f"cycles_{s}"] = {n: score(img[n], ref[n], masks[n]["mask"]) for n in masks}
    avg = pooled(masks)
    S = args.ref_samples
    out = {}
    for key, per in rows.items():
        for n, e in per.items():
            var_ref = sig[n] / S
            e["ref_var_rel"] = var_ref / e["mean_ref"] ** 2
            e["rel_rmse_corrected"] = float(np.sqrt(max(e["mse"] - var_ref, 0.0)) / e["mean_ref"])
        rel2 = avg(lambda n, per=per: per[n]["mse"] / per[n]["mean_ref"] ** 2)
        rv = avg(lambda n, per=per: per[n]["ref_var_rel"])
        out[key] = dict(receivers=per, rel_rmse=float(np.sqrt(rel2)),
                        rel_rmse_corrected=float(np.sqrt(max(rel2 - rv, 0.0))),
                        rel_max=max(per[n]["rel_max"] for n in per))
    sigma_rel = avg(lambda n: sig[n] / rows["penumbra"][n]["mean_ref"] ** 2)  # one-sample relative variance
    e_p = out["penumbra"]["rel_rmse_corrected"]
    s_big = max(runs)
    t_big = runs[s_big][1]
    need = sigma_rel / e_p ** 2 if e_p > 0 else float("inf")
    data.update(cycles={str(s): dict(seconds=runs[s][1], **out[f"cycles_{s}"]) for s in runs},
                penumbra_scores=out["penumbra"], sigma2_rel_one_sample=sigma_rel,
                reference_noise_rel_rmse=float(np.sqrt(sigma_rel / S)),
                equal_error=dict(samples=need, seconds=t_big * need / s_big, from_samples=s_big,
                                 time_ratio=data["penumbra"]["seconds"] / (t_big * need / s_big)))
    for s in runs:  # the model's prediction for the measured runs, as a check
        data["cycles"][str(s)]["predicted_rel_rmse"] = float(np.sqrt(sigma_rel / s))
    save(data, res)
    log(f"Penumbra rel RMSE {out['penumbra']['rel_rmse']:.4f} (corrected {e_p:.4f}); Cycles needs ~{need:.0f} "
        f"samples = {t_big * need / s_big:.1f} s; ratio {data['equal_error']['time_ratio']:.3f}")
    return data


def save(data, res, suffix=""):
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"room_{res}{suffix}.json").write_text(json.dumps(data, indent=1))


# ----------------------------------------------------------------- report


def _reportable(path) -> dict | None:
    """A saved result, unless it was measured on uncommitted code (``-dirty``)
    or at no known commit: the report names the commit each figure was
    measured at, and such a figure has none."""
    d = json.loads(path.read_text())
    if d["meta"].get("commit", "unknown").endswith(("-dirty", "unknown")):
        log(f"left out of the report: {path.name}, measured at {d['meta'].get('commit')}")
        return None
    return d


def report_lines():
    saved = {p.name: _reportable(p) for p in sorted(RESULTS.glob("room_*.json"))}
    runs = sorted((d for n, d in saved.items() if d and "memory" not in n), key=lambda d: d["meta"]["res"])
    mem = sorted((d for n, d in saved.items() if d and "memory" in n), key=lambda d: d["meta"]["res"])
    L = ["## A room as users build it (`bench/room.py`)", "",
         "Generated by `bench/room.py` (`--report` rewrites only this section). Scene: "
         "`bench/room_scene.build_room`: floor (6 × 6 m), wall (6 × 3 m) and table top as receivers, each with a "
         "`Lightmap` UV map unwrapped with Smart UV Project / Lightmap Pack; a 2 × 1 m rectangle area light, a "
         "0.8 m disk area light and an emissive screen (Emission shader, default visibility: it casts shadows); a "
         "table on four legs, a torus and a Suzanne (Subdivision Surface level 2, as a modifier) on it, 24 "
         "linked-duplicate stools on the floor. Penumbra: `api.bake_lightmaps` in irradiance mode, the default "
         "preset, the bake's own workers, in a subprocess (peak RSS: the largest process's, from `os.wait4`, "
         "and, with worker processes, the summed RSS of the process tree, sampled every 0.1 s). Cycles: "
         "DIFFUSE bake, pass_filter {DIRECT}, colour off, CPU, all cores, no denoising, adaptive sampling off, "
         "max bounces 0, all receivers in one bake call, a seed per run.", "",
         "- Reference: Cycles at the reference sample count (cached under `out/bench/cache/room_ref_*`, keyed by "
         "a hash of `room_scene.py` and the settings). Its own noise is taken out: for independent seeds, "
         "mean (Cycles_s − reference)² = σ²(1/s + 1/S), so σ² comes from the measured Cycles runs; "
         "\"corrected\" RMSE = sqrt(raw² − σ²/S).",
         "- Scored texels: texel centres inside a UV triangle, not on a UV island border, and farther than "
         "2 texel sizes from any other object's surface (BVHTree `find_nearest`; hard contact edges, where a "
         "texel-centre value and Cycles' half-texel average differ by design). Errors are relative to each "
         "receiver's mean reference irradiance; pooled figures are texel-weighted over the receivers.",
         "- Cycles at equal error: σ²/e² samples for Penumbra's corrected error e, seconds scaled from the "
         "largest measured Cycles run. Timings on a shared machine are noisy.", ""]
    for d in runs:
        m, p = d["meta"], d["penumbra"]
        L += [f"### {m['res']}² per receiver", "",
              f"Run by `{m['command']}` on {m['date']} at commit `{m['commit']}`; reference {m['ref_samples']} "
              f"samples ({m['reference_seconds']:.0f} s when baked). Penumbra: backend {p['backend']}, "
              f"workers {p['workers']}, quality {p['quality']}"
              + (f"; peak RSS of the bake's process tree (child and worker processes, summed, sampled every "
                 f"0.1 s): {p['peak_tree_rss_mib']:.0f} MiB" if "peak_tree_rss_mib" in p else "") + ".", "",
              "| method | wall s | tests / texel | rel. RMSE | corrected | rel. max | peak RSS MiB |",
              "|---|---:|---:|---:|---:|---:|---:|",
              f"| Penumbra ({p['quality']}) | {p['seconds']:.1f} | {p['tests_per_texel']:.1f} | "
              f"{d['penumbra_scores']['rel_rmse']:.4f} | {d['penumbra_scores']['rel_rmse_corrected']:.4f} | "
              f"{d['penumbra_scores']['rel_max']:.3f} | {p['peak_rss_mib']:.0f} |"]
        for s, c in sorted(d["cycles"].items(), key=lambda kv: int(kv[0])):
            L.append(f"| Cycles {s} samples | {c['seconds']:.1f} | {s} | {c['rel_rmse']:.4f} | "
                     f"{c['rel_rmse_corrected']:.4f} (σ model {c['predicted_rel_rmse']:.4f}) | {c['rel_max']:.3f} | |")
        eq = d["equal_error"]
        L += ["", f"Reference noise: relative RMSE {d['reference_noise_rel_rmse']:.4f}. Cycles reaches Penumbra's "
              f"corrected error at about {eq['samples']:,.0f} samples, {eq['seconds']:,.1f} s (scaled from its "
              f"{eq['from_samples']}-sample run): Penumbra / Cycles-at-equal-error time = {eq['time_ratio']:.3f}.",
              "", "| receiver | scored / inside texels | contact | border | texel mm | Penumbra tests / texel | "
              "mean ratio Penumbra / Cycles | rel. RMSE (corrected) | rel. max |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for n, e in d["penumbra_scores"]["receivers"].items():
            mk = m["masks"][n]
            L.append(f"| {n} | {mk['scored']} / {mk['inside']} | {mk['contact']} | {mk['border']} | "
                     f"{mk['texel_size_mm']:.0f} | {p['receivers'][n]['tests_per_texel']:.1f} | "
                     f"{e['mean_ratio']:.4f} | {e['rel_rmse']:.4f} ({e['rel_rmse_corrected']:.4f}) | "
                     f"{e['rel_max']:.3f} |")
        worst = max(abs(e["mean_ratio"] - 1) for e in d["penumbra_scores"]["receivers"].values())
        L += ["", f"Mean irradiance ratio Penumbra / Cycles within 1 % on every receiver: "
              f"{'yes' if worst <= 0.01 else 'NO'} (largest deviation {100 * worst:.2f} %)."]
        cc = p.get("dominant_configuration_texels") or {}
        if cc:
            L += ["", "Texels by dominant configuration: " + ", ".join(f"{k} {v}" for k, v in cc.items() if v) + "."]
        L.append("")
    for d in mem:
        m, p = d["meta"], d["penumbra"]
        tree = (f", process tree with its workers {p['peak_tree_rss_mib']:.0f} MiB" if "peak_tree_rss_mib" in p
                else " (one process: measured before the bake used worker processes)")
        if "peak_main_rss_mib" in p:
            tree += (f" (the bake's process {p['peak_main_rss_mib']:.0f} MiB, each worker "
                     f"{', '.join(f'{w:.0f}' for w in p['peak_worker_rss_mib']) or 'none'} MiB)")
        L += [f"Memory at {m['res']}² × 3 receivers (`{m['command']}`, commit `{m['commit']}`, {m['date']}): peak RSS "
              f"{p['peak_rss_mib']:.0f} MiB{tree} ({p['rss_before_bake_mib']:.0f} MiB before the bake: bpy and the "
              f"scene), {p['seconds']:.0f} s, {p['tests_per_texel']:.1f} tests per texel.", ""]
    return L


def write_plot():
    """docs/bench_room_error_vs_time.png: relative RMSE (noise-corrected) against
    wall seconds, Penumbra and Cycles' runs with the 1/sqrt(samples) line."""
    import plots

    panels = []
    for p in sorted(RESULTS.glob("room_*.json")):
        d = _reportable(p)
        if d is None or "memory" in p.name or "cycles" not in d:
            continue
        cyc = sorted((c["seconds"], c["rel_rmse_corrected"]) for c in d["cycles"].values())
        eq = d["equal_error"]
        e_p = d["penumbra_scores"]["rel_rmse_corrected"]
        ser = [([c[0] for c in cyc], [c[1] for c in cyc], plots.PALETTE[3], "d", False),
               ([cyc[-1][0], eq["seconds"]], [cyc[-1][1], e_p], plots.PALETTE[3], "d", True),
               ([d["penumbra"]["seconds"]], [e_p], plots.PALETTE[0], "o", False)]
        if e_p > 0:
            panels.append((f"ROOM {d['meta']['res']}X{d['meta']['res']} X 3", ser))
    if not panels:
        return []
    img = plots.loglog_figure(panels, "WALL SECONDS", "RELATIVE RMSE (NOISE-CORRECTED)", "ROOM: ERROR VS WALL TIME",
                              [("PENUMBRA (DEFAULT PRESET)", plots.PALETTE[0], "o"),
                               ("CYCLES, LINE: 1/SQRT(N) EXTRAPOLATION", plots.PALETTE[3], "d")])
    path = DOCS / "bench_room_error_vs_time.png"
    plots.save_png(path, img)
    return [path]


def write_report():
    lines = report_lines()
    try:
        lines += [f"![{p.stem}]({p.name})" for p in write_plot()] + [""]
    except Exception as exc:  # a plot is optional: report, go on
        log(f"room plot failed: {type(exc).__name__}: {exc}")
    write_doc_section(DOCS / "benchmark.md", "room", lines)
    log(f"wrote the room section of {DOCS / 'benchmark.md'}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--samples", type=int, nargs="+", default=[256, 1024], help="measured Cycles runs")
    ap.add_argument("--ref-samples", type=int, default=8192)
    ap.add_argument("--contact", type=float, default=2.0, help="contact mask distance in texel sizes")
    ap.add_argument("--memory-only", action="store_true", help="only Penumbra's bake and its peak RSS")
    ap.add_argument("--report", action="store_true", help="only rewrite the report from saved results")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--child-out", help=argparse.SUPPRESS)
    ap.add_argument("--child-workers", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        penumbra_child(args.res, args.child_out, args.child_workers)
        return
    args.command = " ".join([".venv/bin/python", "bench/room.py", *(argv if argv is not None else sys.argv[1:])])
    if not args.report:
        run(args)
    write_report()


if __name__ == "__main__":
    main()
