"""The lightmap job: every receiver's texels, baked band by band into its
lightmaps (``job.Job`` owns the stages; this file says what is baked).

The points are the texel centres of each receiver's UV map, rasterised a
band of whole texel rows at a time (``core/points/raster.py``) and lifted
off the surface; a band's results scatter into the receiver's images by
texel; at the end the margin is dilated (so mip-maps and bilinear filtering
do not bleed) and each image is written as a file and, on request, a
Blender Image. Memory stays bounded at any resolution (TDF's coherence runs
along rows, so bands never change an answer).
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..core.parallel.point_baker import PointSet
from ..core.points import raster
from . import bake_digest, gather, lightmap_uvs, outputs, scene_lightmaps, validation
from .job import BakeOutcome, Job, row_bands, scene_and_depsgraph
from .request import MAX_RESOLUTION, BakeRequest
from .validation import BakeError  # noqa: F401  (what a lightmap bake raises)

# Texels per side for the overlapping-UV estimate. It rasterises the whole
# map at once, before any texel is baked, so it is time no worker can share:
# at 512² as long as rasterising a 512² bake (0.18 s measured), at 256² a
# quarter, with candidate arrays of about 17 MiB (280 MiB at 1024²). A
# fraction of 0.1 % (the warning's threshold) is 65 texels at 256²
# (precheck's uses 96²).
OVERLAP_GRID_MAX = 256


@dataclass
class _Receiver:
    """One receiver and the images its bands fill."""

    name: str
    mesh: gather.ReceiverMesh
    resolution: int
    islands: np.ndarray  # (T,) UV island per triangle, computed once
    outputs: list  # [(array key, channel names, file name, image name)]
    images: dict = field(default_factory=dict)  # key -> (h, w, C) float32, filled band by band
    mask: np.ndarray = None  # (h, w) texels covered
    members: list = field(default_factory=list)  # object names baked into this image (an atlas page: several)
    owner: np.ndarray = None  # (T,) index into members of each triangle
    bake_members: np.ndarray = None  # changed-only: the members to bake; the others' texels come from the last bake
    filter_members: np.ndarray = None  # changed-only: members baked only where a changed occluder may shadow them
    tile: int = 0  # UDIM tile of an atlas page


def _resolution_for(request: BakeRequest, rm: gather.ReceiverMesh) -> int:
    if rm.name in request.resolutions:
        return int(request.resolutions[rm.name])
    if request.texel_density > 0:
        # The UV square covers the surface: side ≈ sqrt(area / UV area used).
        p = rm.positions
        area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
        side = math.sqrt(area / max(validation.uv_area(rm.uv), 1e-12)) * request.texel_density
        return int(min(MAX_RESOLUTION, max(8, round(side))))
    return int(request.resolution)


def _channel_outputs(request: BakeRequest, obj_name: str, light_names: list):
    """[(key, channel names, file stem)] for one receiver in the request's mode."""
    stem = outputs.sanitize_name(obj_name)
    if request.mode == "irradiance":
        return [(f"{obj_name}/irradiance", ["R", "G", "B"], f"{stem}_irradiance")]
    if request.mode == "shadowmask":
        # RGBA, one light per channel as engines read it; unused channels stay 1.
        chans = [outputs.sanitize_name(n) for n in light_names[:4]]
        chans += [f"unused{i}" for i in range(len(chans), 4)]
        return [(f"{obj_name}/shadowmask", chans, f"{stem}_shadowmask")]
    if request.per_light:
        return [
            (f"{obj_name}/shadow/{ln}", ["Y"], f"{stem}_shadow_{outputs.sanitize_name(ln)}") for ln in light_names
        ]
    return [(f"{obj_name}/shadow", ["Y"], f"{stem}_shadow")]


class LightmapJob(Job):
    """Lightmaps of the request's receivers."""

    _unwrapped: list = []  # meshes given a Lightmap UV map by this job (taken back if it is refused)
    _uv_layouts: dict = {}  # geometry key -> the UVs of the meshes it unwrapped (written for changed-only)
    _changed_bounds = None  # changed-only: boxes over the occluder triangles that changed since the last bake
    plan = None  # scene_lightmaps.Plan: the images to bake (receivers or atlas pages) and what changed-only skips

    def __init__(self, context_or_scene, request: BakeRequest):
        try:
            super().__init__(context_or_scene, request)
        except BaseException:
            lightmap_uvs.remove_lightmaps(self._unwrapped)  # a refused bake leaves the file as it was
            raise

    def _check_targets(self) -> None:
        self._objects, problems = validation.receiver_problems(self.scene, self.request, self.view_layer)
        validation.raise_errors(problems, self.warnings)

    def _gather_targets(self, depsgraph) -> None:
        self._uv_layouts = {}
        if self.request.unwrap:
            cache = {}
            folder = validation.resolve_output_dir(self.request.output_dir)
            if self.request.changed_only and folder and not folder.startswith("//"):
                cache = scene_lightmaps.read_uv_cache(
                    os.path.join(folder, scene_lightmaps.uv_cache_name(self.scene.name)))
            try:
                self._unwrapped, self._uv_layouts = scene_lightmaps.unwrap(self.view_layer, self._objects,
                                                                           self.request, cache)
            except lightmap_uvs.UnwrapError as exc:
                raise BakeError(str(exc)) from None
            if self._unwrapped:  # the evaluated meshes must have the new map
                depsgraph = scene_and_depsgraph(self.scene)[2]
        self._meshes = []
        for obj in self._objects:
            try:
                self._meshes.append(gather.gather_receiver(depsgraph, obj, uv_map=self.request.uv_map or None))
            except ValueError as exc:
                raise BakeError(str(exc)) from None

    def _check_scene(self, vertices, triangles) -> None:
        self._occluders_for_digest = (vertices, triangles)

    def _targets(self) -> list:
        """The images to bake (each receiver, or each atlas page), planned
        once: the receivers' UVs checked, the atlas laid out, the digests
        compared for changed-only (``scene_lightmaps.plan_targets``)."""
        if self.plan is None:
            for obj, rm in zip(self._objects, self._meshes):
                validation.raise_errors(validation.uv_problems(obj.name, rm.uv_map, rm.uv))
            try:
                self.plan = scene_lightmaps.plan_targets(self, self.request, self._objects, self._meshes,
                                                         *self._occluders_for_digest, _resolution_for)
            except (ValueError, OSError) as exc:
                raise BakeError(str(exc)) from None
            if self.plan.previous_overwrite:  # changed-only replaces the files it re-bakes
                self.request = scene_lightmaps.replace_overwrite(self.request)
        return self.plan.targets

    def _point_count(self) -> int:
        return sum(t.resolution ** 2 for t in self._targets())

    def _plan_bands(self) -> list:
        request = self.request
        self.receivers: list = []
        bands = []
        for t in self._targets():
            rm, res = t.mesh, t.resolution
            if t.page < 0:
                # An estimate is enough for the warning; capped so a 16k bake does
                # not rasterise its whole map just to count overlaps.
                grid = min(res, OVERLAP_GRID_MAX)
                validation.raise_errors(validation.uv_problems(t.name, rm.uv_map, rm.uv,
                                                               raster.uv_overlap_fraction(rm.uv, (grid, grid))),
                                        self.warnings)
            bands += [(t.name, b) for b in row_bands(res, res, self.band_points,
                                                     None if bands else self.first_band_points)]
            outs = [(key, chans, f"{stem}.{request.file_format}", f"Penumbra {key.replace('/', ' ')}")
                    for key, chans, stem in scene_lightmaps.channel_outputs(
                        t, _channel_outputs(request, t.base_name, self.light_names), self.scene.name)]
            self.receivers.append(_Receiver(t.name, rm, res, raster.triangle_islands(rm.uv, rm.positions), outs,
                                            members=t.members, owner=t.owner, bake_members=t.bake_members,
                                            filter_members=t.filter_members, tile=t.tile))
        self._by_name = {r.name: r for r in self.receivers}
        self._meshes = None
        return bands

    def _outputs(self):
        files = {key: name for r in self.receivers for (key, _, name, _) in r.outputs}
        if self._uv_layouts:  # the unwrap's layouts, reused by a changed-only bake
            files["lightmap_uvs"] = scene_lightmaps.uv_cache_name(self.scene.name)
        if scene_lightmaps.records_occluders(self.request):  # what moved, for the next changed-only bake
            files["occluders"] = scene_lightmaps.occluders_name(self.scene.name)
        images = [image for r in self.receivers for (_, _, _, image) in r.outputs]
        return files, images

    def _start_band(self, target, band):
        r = self._by_name[target]
        rm = r.mesh
        t0 = time.perf_counter()
        tex = raster.rasterize(rm.uv, rm.positions, rm.normals, (r.resolution, r.resolution),
                               margin=self.request.margin, islands=r.islands, rows=band)
        self.seconds["rasterize"] = self.seconds.get("rasterize", 0.0) + time.perf_counter() - t0
        if r.mask is None:
            self._allocate(r)
        if r.bake_members is not None:
            # Every covered texel counts for the margin; only the changed members' are baked,
            # and of the members only shadowed by what changed, the texels it may shadow.
            r.mask[tex.xy[:, 1], tex.xy[:, 0]] = True
            keep = np.isin(r.owner[tex.face], r.bake_members)
            if r.filter_members is not None and len(r.filter_members):
                cand = np.flatnonzero(np.isin(r.owner[tex.face], r.filter_members) & ~keep)
                if len(cand):
                    if self._changed_bounds is None:
                        self._changed_bounds = scene_lightmaps.changed_occluder_bounds(
                            self.plan, self.settings.segment_epsilon)
                    pts = raster.offset_points(tex.points[cand], tex.normals[cand], self.scale)
                    keep[cand[scene_lightmaps.frusta_meet(self._changed_bounds, pts, self.lights)]] = True
            tex = scene_lightmaps.select_texels(tex, scene_lightmaps.whole_runs(tex.prev, keep))
        pts = raster.offset_points(tex.points, tex.normals, self.scale)
        return PointSet(pts, tex.normals, tex.query_ids, tex.prev), tex

    def _allocate(self, r: _Receiver) -> None:
        """The receiver's empty images and coverage mask (texels no band
        covers keep the fill value until the margin is dilated)."""
        r.mask = np.zeros((r.resolution, r.resolution), dtype=bool)
        fill = 0.0 if self.request.mode == "irradiance" else 1.0
        base = None
        if r.bake_members is not None:  # changed-only: the unchanged members' texels from the last bake
            base = scene_lightmaps.previous_pixels(
                [(key, chans, self.paths[key]) for key, chans, _, _ in r.outputs], r.resolution)
        for key, chans, _, _ in r.outputs:
            r.images[key] = (base[key].astype(np.float32) if base is not None else
                             np.full((r.resolution, r.resolution, len(chans)), fill, dtype=np.float32))

    def _scatter(self, target, band, tex, res) -> None:
        r = self._by_name[target]
        x, y = tex.xy[:, 0], tex.xy[:, 1]
        r.mask[y, x] = True
        for key, values in self._values(r, res).items():
            r.images[key][y, x] = values

    def _values(self, r: _Receiver, res) -> dict:
        """Per-texel values (N, C) of each output of ``r`` from a band's result."""
        out = {}
        for key, _chans, _, _ in r.outputs:
            if self.request.mode == "irradiance":
                values = res.irradiance()
            elif self.request.mode == "shadowmask":
                values = np.ones((len(res.tests), 4))  # unused channels stay unshadowed
                for i in range(min(4, len(res.light_names))):
                    values[:, i] = res.shadow_factor(i)
            elif key.startswith(f"{r.name}/shadow/"):
                values = res.shadow_factor(res.light_names.index(key.rsplit("/", 1)[1]))[:, None]
            else:
                values = res.shadow_factor()[:, None]
            out[key] = values.astype(np.float32)
        return out

    def _assemble(self) -> dict:
        arrays = {}
        for r in self.receivers:
            for key, _, _, _ in r.outputs:
                # Dilate the margin so mip-maps and bilinear filtering do not bleed.
                mask = r.mask if r.mask is not None else np.zeros((r.resolution, r.resolution), dtype=bool)
                dilated = raster.dilate(r.images[key], mask, self.request.margin)
                if self.request.fix_seams:
                    dilated = scene_lightmaps.blend_seams(dilated, r.mesh, self.request.mode)
                arrays[key] = np.ascontiguousarray(dilated)
            r.images = {}
        return arrays

    def _write(self, outcome: BakeOutcome) -> None:
        req = self.request
        if req.write_images:
            for r in self.receivers:
                for key, _, _, name in r.outputs:
                    img = self._store_image(name, outcome.arrays[key], non_color=req.mode != "irradiance")
                    img.use_fake_user = True  # kept in the .blend even before a material uses it
                    outcome.images.append(img.name)
        for r in self.receivers:
            for key, chans, _, _ in r.outputs:
                path = self.paths.get(key)
                if path is None:
                    continue
                outputs.write_image_file(path, outcome.arrays[key], req.file_format, channel_names=chans,
                                         half=req.half_float, bit_depth=req.png_bit_depth, overwrite=req.overwrite)
                outcome.files.append(path)
        if "occluders" in self.paths:
            bake_digest.write_triangles(self.paths["occluders"], self.plan.occluder_rows)
            outcome.files.append(self.paths["occluders"])
        if "lightmap_uvs" in self.paths:
            scene_lightmaps.write_uv_cache(self.paths["lightmap_uvs"], self._uv_layouts)
            outcome.files.append(self.paths["lightmap_uvs"])
        scene_lightmaps.after_bake(self, outcome)  # atlas placements, material hookup, --save-blend

    def _stats_extra(self) -> dict:
        receivers = []
        for r in self.receivers:
            t = self.tallies.get(r.name)
            texels = t.points if t else 0
            receivers.append({
                "name": r.name,
                "resolution": [r.resolution, r.resolution],
                "texels": texels,
                "tests_per_texel_mean": t.tests_sum / texels if texels else 0.0,
                "files": [self.paths[key] for (key, _, _, _) in r.outputs if key in self.paths],
            })
        return {"receivers": receivers, **scene_lightmaps.stats(self, _channel_outputs)}


BakeJob = LightmapJob  # the name scripts and benchmarks know it by
