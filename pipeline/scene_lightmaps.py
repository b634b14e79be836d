"""The lightmapping around a lightmap bake: what is baked as one image (a
receiver or an atlas page), which receivers a changed-only bake skips,
the seams, and what is done to the scene afterwards (placements stored,
materials hooked up, the file saved as a copy).

The lightmap job calls these at its stages; each step's substance lives
in its own module: ``lightmap_uvs`` (unwrap), ``atlas`` and
``core/atlas_layout`` (pages), ``bake_digest`` (what changed),
``core/points/seams`` (seam blending), ``material_hookup`` (nodes).
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

import numpy as np

from ..core.points import seams
from . import atlas, bake_digest, lightmap_uvs, material_hookup, outputs

# Irradiance is a function of the normal: across a crease it jumps for real,
# so only seams whose two sides share their normals are blended. The
# shadow factor is a ratio of the light seen, continuous along an edge on
# both faces, so every seam is blended.
SMOOTH_SEAM_ANGLE = 1.0


@dataclass
class Target:
    """One image of the bake: a receiver, or an atlas page of several."""

    name: str  # the receiver's name, or the page's ("atlas0")
    base_name: str  # the name its outputs are called by ("atlas" for every page)
    mesh: object  # gather.ReceiverMesh (a page: its members' triangles in page UVs)
    resolution: int
    members: list  # object names in it
    owner: np.ndarray = None  # (T,) index into members per triangle
    bake_members: np.ndarray = None  # changed-only: the member indices to re-bake (None: all)
    filter_members: np.ndarray = None  # changed-only: members re-baked only where a changed occluder may shadow
    tile: int = 0
    page: int = -1


@dataclass
class Plan:
    targets: list
    objects: list = field(default_factory=list)  # per object: the stats record (name, digest, page, ...)
    skipped: list = field(default_factory=list)  # objects not re-baked (changed-only, digest unchanged)
    placements: dict = field(default_factory=dict)  # object name -> atlas.Placement
    previous_overwrite: bool = False  # a previous bake's files are replaced (changed-only)
    save_blend: str = ""


UV_CACHE_SUFFIX = "_lightmap_uvs.npz"  # the layouts a bake's unwrap made, next to its stats


def uv_cache_name(scene_name: str) -> str:
    return f"{outputs.sanitize_name(scene_name)}{UV_CACHE_SUFFIX}"


def read_uv_cache(path) -> dict:
    """{geometry key: (loops, 2) UVs} a previous bake recorded, or {}."""
    if not path or not os.path.isfile(path):
        return {}
    try:
        with np.load(path) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError):
        return {}


def write_uv_cache(path, layouts: dict) -> None:
    """Write the layouts next to the stats (a temporary file moved into place)."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **layouts)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def unwrap(view_layer, objs, request, cache=None) -> tuple[list, dict]:
    """Give the receivers without a ``Lightmap`` map one: the recorded
    layout of the same geometry from ``cache`` when there is one, else
    ``lightmap_uvs.unwrap_lightmaps`` with the margin for the texel size the
    maps will be baked at. Returns (names of the meshes given a map,
    {geometry key: UVs} of them, to record)."""
    from ..core import atlas_layout

    cache = cache or {}
    todo = lightmap_uvs.meshes_to_unwrap(objs)
    made, layouts = [], {}
    for mesh in list(todo):
        key = lightmap_uvs.geometry_key(mesh)
        uv = cache.get(key)
        if uv is not None and len(uv) == len(mesh.loops):
            lightmap_uvs.add_lightmap_uvs(mesh, uv)
            made.append(mesh.name)
            layouts[key] = uv
    areas = {o.name: lightmap_uvs.world_area(o) for o in objs if o.type == "MESH"}
    density = request.texel_density
    if request.atlas_size and density <= 0:
        # The automatic density, with Smart UV Project's typical coverage.
        fps = [atlas_layout.Footprint(n, max(a, 1e-12), 0.45, (0.0, 0.0), (1.0, 1.0)) for n, a in areas.items()]
        density = atlas_layout.auto_density(fps, request.atlas_size)

    def resolution_of(mesh, users):
        sides = []
        for o in users:
            if o.name in request.resolutions:
                sides.append(request.resolutions[o.name])
            elif density > 0:
                sides.append(density * (areas.get(o.name, 1.0) / 0.45) ** 0.5)
            else:
                sides.append(request.resolution)
        return max(8, int(min(sides)))

    try:
        fresh = lightmap_uvs.unwrap_lightmaps(view_layer, objs, resolution_of)
    except BaseException:
        lightmap_uvs.remove_lightmaps(made)
        raise
    import bpy

    for name in fresh:
        mesh = bpy.data.meshes[name]
        layouts[lightmap_uvs.geometry_key(mesh)] = lightmap_uvs.lightmap_uv_array(mesh)
    return made + fresh, layouts


def replace_overwrite(request):
    return dataclasses.replace(request, overwrite=True)


def stats_path(job, request) -> str | None:
    import bpy

    if request.stats_path:
        return os.path.abspath(bpy.path.abspath(request.stats_path))
    if job.output_dir:
        return os.path.join(job.output_dir, f"{outputs.sanitize_name(job.scene.name)}_stats.json")
    return None


def _check_apply(job, request) -> str:
    """Refuse, before any work, an apply or save that cannot be done; the
    absolute path of the copy to save, or ""."""
    import bpy

    if request.apply and request.atlas_size and not job.output_dir:
        raise ValueError("--apply with an atlas reads the pages from their files: choose an output folder")
    if request.apply and not request.atlas_size and not job.output_dir and not request.write_images:
        raise ValueError("--apply needs the lightmaps as files (an output folder) or as Blender images")
    if request.save_blend and not request.apply:
        raise ValueError("--save-blend saves the file with the lightmaps wired in: use it with --apply")
    if not request.save_blend:
        return ""
    path = os.path.abspath(bpy.path.abspath(request.save_blend))
    if not path.endswith(".blend"):
        raise ValueError(f"--save-blend {path!r}: the file name must end in .blend")
    if bpy.data.filepath and os.path.abspath(bpy.data.filepath) == path:
        raise ValueError(f"--save-blend {path!r} is the file being baked; it is never modified: choose another name")
    if os.path.exists(path) and not request.overwrite:
        raise ValueError(f"{path} already exists; turn on overwrite to replace it")
    from .validation import check_output_folder

    check_output_folder(os.path.dirname(path), create=True)
    return path


OCCLUDERS_SUFFIX = "_occluders.npz"  # the occluder triangles of a bake, for the next changed-only one


def occluders_name(scene_name: str) -> str:
    return f"{outputs.sanitize_name(scene_name)}{OCCLUDERS_SUFFIX}"


def records_occluders(request) -> bool:
    """Whether a bake records its occluder triangles (a lightmapping bake
    that writes files: the next changed-only bake re-bakes texels, not
    whole receivers, after an occluder moved)."""
    return bool(request.output_dir) and bool(request.changed_only or request.atlas_size or request.unwrap)


def _decide(old, own, occ, can_filter: bool) -> str:
    """"bake" (all its texels), "filter" (those whose frusta meet a changed
    occluder) or "skip", for one object against its previous record."""
    if not old or old.get("digest") != own:
        return "bake"
    if old.get("occluders_digest") == occ:
        return "skip"
    return "filter" if can_filter else "bake"


def plan_targets(job, request, objs, meshes, verts, tris, resolution_for) -> Plan:
    """The images to bake (see ``Target``), the digests and what changed-only
    skips; ``resolution_for(request, receiver mesh)``: a receiver's own size."""
    from .job import PENUMBRA_VERSION

    lights_hex = bake_digest.lights_digest(job.lights)
    prev = {}
    previous = None
    old_rows = None
    if request.changed_only:
        previous = bake_digest.previous_stats(stats_path(job, request))
        prev = bake_digest.previous_digests(previous)
        if previous is not None and job.output_dir:
            old_rows = bake_digest.read_triangles(os.path.join(job.output_dir, occluders_name(job.scene.name)))
    # A changed-only bake updates what a previous one wrote, its saved copy included.
    save_blend = _check_apply(job, replace_overwrite(request) if previous is not None else request)
    plan = Plan(targets=[], save_blend=save_blend, previous_overwrite=previous is not None)
    plan.occluder_rows = bake_digest.triangle_rows(verts, tris)
    plan.changed_occluders = None
    if old_rows is not None:
        plan.changed_occluders = bake_digest.changed_triangles(old_rows, plan.occluder_rows)
    # Texels are re-baked by their frusta to fixed light polygons; other lamps re-bake whole receivers.
    can_filter = plan.changed_occluders is not None and all(bake_digest.is_polygonal(l) for l in job.lights)
    # The points' offset off the surface follows the scene's size: in the digest.
    scale = {"scene_scale": float(job.scale)}

    def files_exist(names):
        return bool(names) and job.output_dir and all(os.path.exists(os.path.join(job.output_dir, f)) for f in names)

    if not request.atlas_size:
        for obj, rm in zip(objs, meshes):
            res = resolution_for(request, rm)
            own, occ = bake_digest.receiver_digest(rm, job.lights, verts, tris,
                                                   bake_digest.settings_digest(request, PENUMBRA_VERSION, res),
                                                   lights_hex, scale)
            old = prev.get(obj.name)
            record = {"name": obj.name, "digest": own, "occluders_digest": occ, "resolution": res}
            how = _decide(old, own, occ, can_filter) if old and files_exist(old.get("files")) else "bake"
            if how == "skip":
                plan.skipped.append(obj.name)
                plan.objects.append({**old, "baked": False})
                continue
            plan.objects.append({**record, "baked": True, "texels_filtered": how == "filter"})
            t = Target(obj.name, obj.name, rm, res, [obj.name], owner=np.zeros(rm.n_triangles, dtype=np.int64))
            if how == "filter":
                t.bake_members = np.zeros(0, dtype=np.int64)
                t.filter_members = np.zeros(1, dtype=np.int64)
            plan.targets.append(t)
        return plan

    placements = atlas.plan(meshes, request.atlas_size, request.texel_density, resolutions=request.resolutions)
    settings = bake_digest.settings_digest(request, PENUMBRA_VERSION, request.atlas_size)
    pages = {}
    for i, (obj, rm, pl) in enumerate(zip(objs, meshes, placements)):
        plan.placements[obj.name] = pl
        extra = {"page": pl.page, "scale": pl.scale, "offset": list(pl.offset), "atlas_size": request.atlas_size,
                 **scale}
        own, occ = bake_digest.receiver_digest(rm, job.lights, verts, tris, settings, lights_hex, extra)
        how = _decide(prev.get(obj.name), own, occ, can_filter)
        plan.objects.append({"name": obj.name, "digest": own, "occluders_digest": occ, "page": pl.page,
                             "tile": atlas.tile_of(pl.page), "scale": pl.scale, "offset": list(pl.offset),
                             "baked": how != "skip", "texels_filtered": how == "filter"})
        pages.setdefault(pl.page, []).append((i, how))
    prev_members = {}
    for o in prev.values():
        if "page" in o:
            prev_members.setdefault(o["page"], set()).add(o["name"])
    names = [o.name for o in objs]
    page_files_exist = previous is not None and files_exist(previous.get("atlas", {}).get("files", []))
    for page in sorted(pages):
        mesh, owner = atlas.page_mesh(meshes, placements, page)
        idx = [i for i, _ in pages[page]]
        members = [names[i] for i in idx]
        local = np.searchsorted(idx, owner)  # owner -> position in this page's members
        hows = [h for _, h in pages[page]]
        t = Target(atlas.page_name(page), "atlas", mesh, int(request.atlas_size), members, owner=local,
                   tile=atlas.tile_of(page), page=page)
        same_layout = prev_members.get(page) == set(members) and page_files_exist
        if same_layout and all(h == "skip" for h in hows):
            plan.skipped.extend(members)
            continue
        if same_layout:
            t.bake_members = np.array([k for k, h in enumerate(hows) if h == "bake"], dtype=np.int64)
            t.filter_members = np.array([k for k, h in enumerate(hows) if h == "filter"], dtype=np.int64)
            plan.skipped.extend(m for m, h in zip(members, hows) if h == "skip")
        else:
            for rec in plan.objects:
                if rec["name"] in members:
                    rec["baked"], rec["texels_filtered"] = True, False
        plan.targets.append(t)
    return plan


def changed_occluder_bounds(plan, segment_epsilon: float):
    """Boxes over the changed occluder triangles, for the texel filter (None
    when nothing changed)."""
    from ..core.visibility.occluder_bounds import OccluderBounds

    tri = plan.changed_occluders
    if tri is None or len(tri) == 0:
        return None
    return OccluderBounds(tri.reshape(-1, 3), np.arange(len(tri) * 3).reshape(-1, 3), segment_epsilon=segment_epsilon)


def frusta_meet(bounds, points, lights) -> np.ndarray:
    """(N,) bool: may a changed occluder meet the frustum from a point to a
    face of a light (exact: the separating-axis test on its triangles)?"""
    hit = np.zeros(len(points), dtype=bool)
    if bounds is None or not len(points):
        return hit
    for light in lights:
        verts = np.asarray(light.vertices, dtype=np.float64)
        for face in light.faces:
            todo = ~hit
            if not todo.any():
                return hit
            hit[todo] = bounds.frustum_maybe(points[todo], verts[np.asarray(face)])
    return hit


def channel_outputs(target: Target, outs, scene_name: str) -> list:
    """The job's (key, channels, file stem) for a target; an atlas page's
    are named ``<scene>_atlas_<kind>.<tile>`` (one UDIM tile per page) and
    keyed ``atlas<k>/<kind>``."""
    if target.page < 0:
        return outs
    prefix = outputs.sanitize_name(scene_name)
    return [(target.name + key[len("atlas"):], chans, f"{prefix}_{stem}.{target.tile}") for key, chans, stem in outs]


def previous_pixels(outs, resolution: int) -> dict:
    """The images a previous bake wrote for a page, ``outs`` [(key,
    channel names, path)] (the unchanged members' texels are kept from them)."""
    base = {}
    for key, chans, path in outs:
        pixels, names = outputs.read_image_file(path)
        if pixels.shape[:2] != (resolution, resolution):
            raise ValueError(f"{path} is {pixels.shape[1]} x {pixels.shape[0]}, not the atlas size {resolution}: "
                             "bake without changed-only")
        base[key] = _in_channel_order(pixels, names, chans, path)
    return base


def _in_channel_order(pixels, names, chans, path):
    """The file's channels in the order the bake writes them (a reader may
    list an EXR's channels alphabetically); a PNG's by position."""
    names = list(names)
    if all(c in names for c in chans):
        return np.stack([pixels[:, :, names.index(c)] for c in chans], axis=2)
    if pixels.shape[2] >= len(chans):
        return pixels[:, :, :len(chans)]
    raise ValueError(f"{path} has channels {names}, not the {chans} this bake writes: bake without changed-only")


def whole_runs(prev, keep) -> np.ndarray:
    """``keep`` widened to whole runs of texels linked by ``prev`` (a row of
    one island): the sweep carries what it found from texel to texel along
    a run (TDF's coherence, §2.2), so a texel bakes to its full-bake value
    only with its run baked from the start."""
    keep = np.asarray(keep, dtype=bool)
    if not keep.any():
        return keep
    run = np.cumsum(np.asarray(prev) < 0) - 1
    return np.isin(run, np.unique(run[keep]))


def select_texels(tex, keep):
    """The band's texels where ``keep`` (N,) is True (whole runs, see
    ``whole_runs``), ``prev`` links kept within them."""
    idx = np.flatnonzero(keep)
    remap = np.full(len(keep), -1, dtype=np.int64)
    remap[idx] = np.arange(len(idx))
    prev = tex.prev[idx]
    prev = np.where(prev >= 0, remap[np.maximum(prev, 0)], -1)
    return _Texels(tex.xy[idx], tex.points[idx], tex.normals[idx], tex.query_ids[idx], prev, tex.face[idx])


@dataclass
class _Texels:
    """The fields of ``raster.TexelSet`` a band's bake reads, for a subset."""

    xy: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    query_ids: np.ndarray
    prev: np.ndarray
    face: np.ndarray

    def __len__(self) -> int:
        return len(self.query_ids)


def blend_seams(image, mesh, mode: str):
    """``image`` with its UV seams blended (``core/points/seams.py``)."""
    angle = SMOOTH_SEAM_ANGLE if mode == "irradiance" else 180.0
    uva, uvb = seams.find_seams(mesh.positions, mesh.uv, mesh.normals, max_normal_angle=angle)
    samples = seams.sample_seams(uva, uvb, image.shape[:2])
    return seams.blend_seams(image, samples)


def after_bake(job, outcome) -> None:
    """Store the placements, hook up the materials and save the copy."""
    import bpy

    plan = job.plan
    request = job.request
    if request.atlas_size:
        for name, pl in plan.placements.items():
            atlas.store(bpy.data.objects[name], pl, request.atlas_size)
    if not request.apply:
        return
    objs = [bpy.data.objects[o["name"]] for o in plan.objects]
    lights = len(job.light_names)
    if request.atlas_size:
        kind = _first_kind(request)
        paths = {}
        for page in sorted({pl.page for pl in plan.placements.values()}):
            stem = f"{outputs.sanitize_name(job.scene.name)}_atlas_{kind}.{atlas.tile_of(page)}"
            paths[atlas.tile_of(page)] = os.path.join(job.output_dir, f"{stem}.{request.file_format}")
        image = material_hookup.lightmap_image(paths, f"Penumbra {job.scene.name} lightmaps")
        done = material_hookup.hook_up(objs, lambda obj: image, request.mode, lights)
    else:
        images = {}
        for obj in objs:
            atlas.store_whole(obj)
            images[obj.name] = _receiver_image(job, obj.name, outcome)
        done = material_hookup.hook_up(objs, lambda obj: images[obj.name], request.mode, lights)
    outcome.warnings.extend(done["warnings"])
    job.apply_report = done
    if plan.save_blend:
        os.makedirs(os.path.dirname(plan.save_blend), exist_ok=True)
        bpy.ops.wm.save_as_mainfile(filepath=plan.save_blend, copy=True, check_existing=False)
        outcome.files.append(plan.save_blend)


def _first_kind(request) -> str:
    return {"irradiance": "irradiance", "shadowmask": "shadowmask"}.get(request.mode, "shadow")


def _receiver_image(job, name, outcome):
    """The Image of receiver ``name``'s (first) lightmap: the datablock the
    bake made (the panel's way), else its file (this bake's or, for a
    receiver a changed-only bake kept, the last one's)."""
    import bpy

    for r in job.receivers:
        if r.name == name:
            key, _, _, image_name = r.outputs[0]
            if job.request.write_images and bpy.data.images.get(image_name) is not None:
                return bpy.data.images[image_name]
            path = job.paths.get(key)
            if path:
                return _load_data_image(path)
    for o in job.plan.objects:
        if o["name"] == name and o.get("files") and job.output_dir:
            return _load_data_image(os.path.join(job.output_dir, o["files"][0]))
    raise material_hookup.HookupError(f"no lightmap of {name!r} to wire in")


def _load_data_image(path):
    import bpy

    img = bpy.data.images.load(path, check_existing=True)
    img.colorspace_settings.name = "Non-Color"
    return img


def stats(job, channel_outputs_of) -> dict:
    """The stats' lightmapping part: per object its digest (read by the next
    changed-only bake), page and placement; what was skipped; the pages.
    ``channel_outputs_of(request, name, light names)``: the job's outputs."""
    plan = getattr(job, "plan", None)
    if plan is None:
        return {}
    by_name = {r.name: r for r in job.receivers}
    objects = []
    for rec in plan.objects:
        rec = dict(rec)
        r = by_name.get(rec["name"])
        if r is not None and not job.request.atlas_size:
            # File names in the output folder (the stats travel with the files).
            rec["files"] = [os.path.basename(job.paths[key]) for (key, _, _, _) in r.outputs if key in job.paths]
        objects.append(rec)
    out = {"objects": objects, "skipped_unchanged": list(plan.skipped),
           "rebaked": [o["name"] for o in objects if o.get("baked")]}
    if job.request.atlas_size:
        pages = sorted({pl.page for pl in plan.placements.values()})
        files = []
        if job.output_dir:
            for page in pages:
                for _key, _chans, stem in channel_outputs(
                        Target(atlas.page_name(page), "atlas", None, 0, [], tile=atlas.tile_of(page), page=page),
                        channel_outputs_of(job.request, "atlas", job.light_names), job.scene.name):
                    files.append(f"{stem}.{job.request.file_format}")
        out["atlas"] = {"size": job.request.atlas_size, "pages": len(pages), "files": files}
    return out

