"""The camera render pass (issue 5): penumbrae of every pixel's first visible surface.

``CameraJob`` mirrors ``BakeJob`` (``bake_job.py``): ``__init__`` validates
everything and plans every write before any work (no active camera, a
panoramic camera, a camera inside a closed mesh, a render size of 0 or over
16384 pixels per side, no lights: a ``BakeError``, nothing written), traces
one primary ray per pixel centre through the scene's visibility backend
band by band of whole scanlines (``camera_hits``: ``core/points/camera_rays.py``
matches Blender's projection: perspective and orthographic, shift, sensor
fit, pixel aspect, clipping), and lifts each hit point off its surface along
the normal facing the camera (``core/points/raster.offset_points``, the lightmap
rule). ``step()`` bakes the next chunk of the current band with
``core/parallel/point_baker.PointBaker`` -- the same computation as a lightmap, the paper's
algorithm, with TDF coherence (paper Section 2.2) running along each
scanline (``scanline_prev``) -- and scatters a finished band into the
passes, so only the passes themselves are whole-frame arrays (memory
bounded at any render size, like the lightmaps' bands). Random draws are
keyed by the pixel index ``y * W + x``, so the result is bit-identical
whatever the band or chunk size. ``finish()`` assembles the passes as
(H, W, C) bottom-up arrays and writes:

- ``<scene>_camera.exr``: one multi-channel EXR with named channels
  ``Shadow.Y``, ``Shadow.<light>.Y`` (one per light), ``Irradiance.R/G/B``
  (Cycles' diffuse direct units, radiance x F), ``Config.Y`` (the dominant
  configuration code with flags, ``core/sources/configurations``; -1 where the ray
  missed), ``Tests.Y`` (visibility tests), ``Depth.Z`` (camera-space depth
  along the view axis, 1e10 on a miss like Blender, 65504 in a half EXR), ``Normal.X/Y/Z``
  (world-space, facing the camera) and ``A`` (1 hit, 0 miss);
- ``<scene>_camera_config.png``: the configuration pass in a fixed palette
  (``CONFIG_PALETTE``; the legend is in the stats JSON), like the paper's
  figures, transparent where the ray missed;
- ``<scene>_camera_stats.json`` (or ``request.stats_path``): the lightmap
  stats keys plus per-pixel ones;
- Blender Images "Penumbra camera <pass>" (when ``request.write_images``).

``add_compositor_shadow_multiply`` wires the render layer times the shadow
image into the scene's compositor (Blender 5.0's node-group compositor, or
the 4.x ``scene.node_tree``).
"""
from __future__ import annotations

from dataclasses import dataclass
import os
import re
import time

import numpy as np

from ..core.points import raster
from ..core.parallel.point_baker import PointSet
from ..core.points.camera_rays import MAX_RESOLUTION, CameraModel, primary_rays, ray_limits, scanline_prev
from ..core.sources.configurations import CONFIG_MASK, CONFIG_NAMES, FULLY_OCCLUDED, MF_USED
from ..core.visibility.occluder_bounds import OccluderBounds
from ..core.visibility.backends import make_visibility
from . import blender_compat, gather, outputs
from .lightmap_job import IMAGE_TAG, PENUMBRA_VERSION, BakeError, BakeOutcome, SteppedJob, _scene_and_depsgraph
from .lightmap_job import check_output_folder, resolve_output_dir, settings_from_request, validate_request
from .request import BakeRequest

MISS_DEPTH = 1.0e10  # Blender's depth pass value where nothing is hit

# Debug colouring of the configuration pass (linear RGB, stored as-is in the
# PNG). Base configuration -> colour; fully occluded C000 is dark grey; a
# pixel where Minimum Finding inserted a point is mixed halfway to white.
CONFIG_PALETTE = {
    "miss": (0.0, 0.0, 0.0),
    "C000": (0.80, 0.80, 0.80),
    "C000 occluded": (0.25, 0.25, 0.25),
    "C002": (0.20, 0.40, 1.00),
    "C022": (0.10, 0.75, 0.20),
    "C222": (0.90, 0.10, 0.10),
    "C011": (0.10, 0.85, 0.90),
    "C112": (1.00, 0.55, 0.00),
}
MF_MIX = 0.5  # MF used: colour -> (1 - MF_MIX) * colour + MF_MIX * white

# Directions probed from the camera for "inside a closed mesh": the 6 axes and 8 diagonals.
_INSIDE_DIRS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    + [[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)],
    dtype=np.float64,
)
_INSIDE_DIRS /= np.linalg.norm(_INSIDE_DIRS, axis=1)[:, None]


def channel_safe(name: str) -> str:
    """A light name as one component of an EXR channel name (no dots)."""
    s = re.sub(r"[^A-Za-z0-9_\-]+", "_", str(name)).strip("_")
    return s or "light"


def config_colours(config) -> np.ndarray:
    """(..., 3) float32 palette colours of configuration codes (-1: miss)."""
    c = np.asarray(config, dtype=np.int64)
    out = np.zeros(c.shape + (3,), dtype=np.float32)
    base = np.where(c >= 0, c & CONFIG_MASK, -1)
    for code, name in CONFIG_NAMES.items():
        out[base == code] = CONFIG_PALETTE[name]
    occ = (base == 0) & ((c & FULLY_OCCLUDED) != 0)
    out[occ] = CONFIG_PALETTE["C000 occluded"]
    mf = (c >= 0) & ((c & MF_USED) != 0)
    out[mf] = (1.0 - MF_MIX) * out[mf] + MF_MIX
    return out


def gather_camera(scene) -> CameraModel:
    """The scene's active camera at the render resolution and percentage."""
    cam = scene.camera
    if cam is None:
        raise BakeError(f"scene {scene.name!r} has no active camera: add a camera and make it active (Ctrl Numpad 0)")
    if cam.type != "CAMERA":
        raise BakeError(f"the active camera {cam.name!r} is a {cam.type.lower()}, not a camera")
    data = cam.data
    if data.type not in ("PERSP", "ORTHO"):
        raise BakeError(f"camera {cam.name!r} is {data.type.lower()}: only perspective and orthographic cameras are supported")
    r = scene.render
    w = int(r.resolution_x) * int(r.resolution_percentage) // 100
    h = int(r.resolution_y) * int(r.resolution_percentage) // 100
    if not (1 <= w <= MAX_RESOLUTION and 1 <= h <= MAX_RESOLUTION):
        raise BakeError(
            f"render size {w}x{h} pixels ({r.resolution_x}x{r.resolution_y} at {r.resolution_percentage}%) "
            f"must be between 1 and {MAX_RESOLUTION} pixels per side"
        )
    try:
        return CameraModel(
            type=data.type, matrix_world=np.array(cam.matrix_world, dtype=np.float64), lens_mm=data.lens,
            sensor_width=data.sensor_width, sensor_height=data.sensor_height, sensor_fit=data.sensor_fit,
            ortho_scale=data.ortho_scale, shift_x=data.shift_x, shift_y=data.shift_y,
            clip_start=data.clip_start, clip_end=data.clip_end, resolution=(w, h),
            pixel_aspect_x=r.pixel_aspect_x, pixel_aspect_y=r.pixel_aspect_y,
        )
    except ValueError as exc:
        raise BakeError(f"camera {cam.name!r}: {exc}") from None


def camera_inside(visibility, vertices, triangles, eye) -> bool:
    """True when the camera origin is inside a closed mesh: all of 14
    directions (axes and diagonals) hit something, and along at least 3/4 of
    them the first surface hit is a back face (its winding normal points away
    from the camera). The 3/4 rather than all tolerates a face coplanar with
    the enclosing mesh's (a box standing on a floor: straight down, the floor
    may win the tie). Outside, most directions miss or meet front faces."""
    if len(triangles) == 0:
        return False
    o = np.tile(np.asarray(eye, dtype=np.float64), (len(_INSIDE_DIRS), 1))
    hit, _dist, _n, face = visibility.first_hit(o, _INSIDE_DIRS)
    if not np.all(hit):
        return False
    t = np.asarray(triangles)[face]
    p = np.asarray(vertices)
    raw = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    back = np.einsum("ij,ij->i", raw, _INSIDE_DIRS) > 0.0
    return bool(np.mean(back) >= 0.75)


HISTOGRAM_EDGES = [0, 1, 4, 8, 12, 16, 20, 26, 32, 48, 64, 96, 128, 256, 1 << 30]


@dataclass
class CameraHits:
    """The first surface seen through each pixel centre of a band of
    scanlines (``camera_hits``), in row-major bottom-up order."""

    pixel_index: np.ndarray  # (M,) y * W + x of the pixels whose ray hit
    points: np.ndarray  # (M, 3) hit points on the surface
    normals: np.ndarray  # (M, 3) unit normals facing the camera
    depth: np.ndarray  # (M,) camera-space depth along the view axis
    pointset: PointSet  # shading points: lifted off the surface, ids = pixel index, scanline prev


def camera_hits(camera: CameraModel, visibility, scale: float, rows=None) -> CameraHits:
    """Primary rays through the pixel centres of scanlines ``rows`` = (r0, r1)
    (all when None), traced through ``visibility``; each hit point is lifted
    off its surface along the normal facing the camera
    (``core/points/raster.offset_points``, the lightmap rule). TDF's coherence runs
    along each scanline (``scanline_prev``), never across one, so a band of
    whole scanlines bakes exactly as it would inside the whole frame."""
    w, h = camera.resolution
    r0, r1 = (0, h) if rows is None else rows
    origins, dirs, _xy = primary_rays(camera, (r0, r1))
    limit = ray_limits(camera, dirs)  # a band holds at least one scanline
    hit, dist, normal, _face = visibility.first_hit(origins, dirs, float(limit.max()))
    hit &= dist <= limit  # the far clip plane, per ray
    sel = np.flatnonzero(hit)
    points = origins[sel] + dist[sel, None] * dirs[sel]
    normals = normal[sel]  # first_hit faces them towards the ray origin
    axes, eye = camera.rotation_and_origin()
    depth = (points - eye) @ -axes[:, 2]
    pts = raster.offset_points(points, normals, scale) if len(sel) else points
    index = (sel + r0 * w).astype(np.int64)
    prev = scanline_prev(hit.reshape(r1 - r0, w))
    return CameraHits(index, points, normals, depth, PointSet(pts, normals, index, prev))


class CameraJob(SteppedJob):
    """The camera pass in steps; the same interface as ``BakeJob``."""

    message_prefix = "camera "

    def __init__(self, context_or_scene, request: BakeRequest):
        t0 = time.perf_counter()
        validate_request(request)
        self.request = request
        self.settings = settings_from_request(request)
        self.scene, self.view_layer, depsgraph = _scene_and_depsgraph(context_or_scene)
        self.warnings: list = []
        self.cancelled = False
        self.finished = False
        self.seconds = {}
        self.camera = gather_camera(self.scene)
        self.camera_name = self.scene.camera.name
        if request.file_format != "exr":
            self.warnings.append("the camera pass is always written as a multilayer EXR (plus a PNG of the configurations)")

        include = list(request.lights) if request.lights else None
        try:
            self.lights = gather.gather_lights(depsgraph, include=include, disk_sides=request.disk_sides, warnings=self.warnings)
        except ValueError as exc:
            raise BakeError(str(exc)) from None
        if include:
            found = {l.name for l in self.lights}
            missing = [n for n in include if n not in found]
            if missing:
                raise BakeError(f"no usable light named {', '.join(map(repr, missing))} (an Area light or an emissive mesh with non-zero area and emission)")
        if not self.lights:
            raise BakeError("no lights found: add an Area light or a mesh with an emissive material (zero-strength and zero-area lights are skipped)")
        self.light_channels = [channel_safe(l.name) for l in self.lights]
        seen = {}
        for i, c in enumerate(self.light_channels):  # unique channel names
            k = seen.get(c, 0)
            seen[c] = k + 1
            if k:
                self.light_channels[i] = f"{c}_{k}"
        self.seconds["gather_lights"] = time.perf_counter() - t0

        t1 = time.perf_counter()
        verts, tris = gather.gather_occluders(depsgraph)
        self.scale = gather.scene_scale(verts) if len(verts) else 1.0
        try:
            self.visibility, notice = make_visibility(verts, tris, backend=request.backend, segment_epsilon=self.settings.segment_epsilon)
        except RuntimeError as exc:
            raise BakeError(str(exc)) from None
        if notice:
            self.warnings.append(notice)
        self.backend_name = type(self.visibility).__name__
        _, eye = self.camera.rotation_and_origin()
        if camera_inside(self.visibility, verts, tris, eye):
            raise BakeError(
                f"camera {self.camera_name!r} is inside a closed mesh: every direction from it first meets a back face; "
                "move the camera out of the object"
            )
        self.seconds["gather_occluders"] = time.perf_counter() - t1

        self._plan_writes()

        # Bands of whole scanlines, each one PointBaker: memory stays bounded
        # at any render size (the passes themselves are the only whole-frame
        # arrays); pixel-index random keys make the bands invisible.
        w, h = self.camera.resolution
        self.occluder_bounds = OccluderBounds(verts, tris, segment_epsilon=self.settings.segment_epsilon) if len(tris) else None
        self._plan_workers(request, w * h, verts, tris)
        rows = max(1, self.band_points // w)
        self.bands = [(r0, min(h, r0 + rows)) for r0 in range(0, h, rows)]
        self._band = 0
        self._baker = None
        self._hits = None
        nl = len(self.lights)
        miss = 65504.0 if request.half_float else MISS_DEPTH  # half floats top out at 65504
        self._frame = {  # (H*W, C) float32 passes, filled band by band
            "Shadow": np.ones((h * w, 1 + nl), np.float32),  # combined, then one per light
            "Irradiance": np.zeros((h * w, 3), np.float32),
            "Config": np.full((h * w, 1), -1.0, np.float32),
            "Tests": np.zeros((h * w, 1), np.float32),
            "Depth": np.full((h * w, 1), miss, np.float32),
            "Normal": np.zeros((h * w, 3), np.float32),
            "Alpha": np.zeros((h * w, 1), np.float32),
        }
        self._tests_sum = 0
        self._hit_count = 0
        self._tests_hist = np.zeros(len(HISTOGRAM_EDGES) - 1, np.int64)
        self._dominant = {name: 0 for name in CONFIG_NAMES.values()}
        self._config_counts = {}
        self.seconds["primary_rays"] = 0.0
        self.seconds["shade"] = 0.0
        self.total_steps = len(self.bands)
        self.done_steps = 0
        self._t_start = time.perf_counter()
        self._t_init = self._t_start - t0

    # -- planning ---------------------------------------------------------
    def _plan_writes(self):
        import bpy

        req = self.request
        self.output_dir = resolve_output_dir(req.output_dir) if req.output_dir else None
        stem = outputs.sanitize_name(self.scene.name)
        self.exr_path = self.png_path = self.stats_path = None
        if self.output_dir:
            # Like the lightmaps: a missing folder is made when the bake ends
            # (with ``create_output_dir``), so a refused bake leaves nothing.
            check_output_folder(self.output_dir, create=req.create_output_dir)
            self.exr_path = os.path.join(self.output_dir, f"{stem}_camera.exr")
            self.png_path = os.path.join(self.output_dir, f"{stem}_camera_config.png")
            self.stats_path = os.path.join(self.output_dir, f"{stem}_camera_stats.json")
        if req.stats_path:
            self.stats_path = os.path.abspath(bpy.path.abspath(req.stats_path))
            check_output_folder(os.path.dirname(self.stats_path), create=req.create_output_dir)
        paths = [p for p in (self.exr_path, self.png_path, self.stats_path) if p]
        if len(set(paths)) != len(paths):
            raise BakeError("two outputs would be written to the same file; choose another stats path")
        if not req.overwrite:
            existing = [p for p in paths if os.path.exists(p)]
            if existing:
                more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
                raise BakeError(f"{existing[0]} already exists{more}; turn on overwrite to replace it")
        self.image_names = {p: f"Penumbra camera {p}" for p in self.pass_names()}
        if req.write_images and not req.overwrite:
            for name in self.image_names.values():
                img = bpy.data.images.get(name)
                if img is not None and not img.get(IMAGE_TAG):
                    raise BakeError(f"an image named {name!r} exists and was not made by Penumbra; rename it or turn on overwrite")

    def channel_names(self) -> list:
        """The EXR's channels, in the order the passes are stacked."""
        return ["Shadow.Y", *(f"Shadow.{c}.Y" for c in self.light_channels), "Irradiance.R", "Irradiance.G",
                "Irradiance.B", "Config.Y", "Tests.Y", "Depth.Z", "Normal.X", "Normal.Y", "Normal.Z", "A"]

    def pass_names(self) -> list:
        return ["Shadow", *(f"Shadow {c}" for c in self.light_channels), "Irradiance", "Config", "Tests", "Depth", "Normal", "Alpha"]

    # -- stepping ---------------------------------------------------------
    @property
    def current_object(self) -> str:
        return self.camera_name

    @property
    def progress(self) -> float:
        if self.total_steps == 0:
            return 1.0
        part = self._baker.progress if self._baker is not None else 0.0
        return min(1.0, (self.done_steps + part) / self.total_steps)

    def step(self) -> bool:
        """Bake the next chunk(s) of the current band of scanlines; True once
        every band is done."""
        if self.cancelled:
            raise BakeError("the bake was cancelled")
        if self.done_steps >= self.total_steps:
            return True
        if self._baker is None:
            self._start_band()
        if self._baker_step(self._baker):
            self._finish_band()
        return self.done_steps >= self.total_steps

    def _start_band(self) -> None:
        t0 = time.perf_counter()
        self._hits = camera_hits(self.camera, self.visibility, self.scale, self.bands[self._band])
        self.seconds["primary_rays"] += time.perf_counter() - t0
        self._baker = self._band_baker(self._hits.pointset)

    def _finish_band(self) -> None:
        hits, baker = self._hits, self._baker
        self._hits = self._baker = None
        self._band += 1
        self.done_steps += 1
        if not len(hits.pixel_index):
            return
        res = baker.result()
        i, f = hits.pixel_index, self._frame
        f["Shadow"][i, 0] = res.shadow_factor()
        for li in range(len(self.lights)):
            f["Shadow"][i, 1 + li] = res.shadow_factor(li)
        f["Irradiance"][i] = res.irradiance()
        f["Config"][i, 0] = res.config
        f["Tests"][i, 0] = res.tests
        f["Depth"][i, 0] = hits.depth
        f["Normal"][i] = hits.normals
        f["Alpha"][i, 0] = 1.0
        self._hit_count += len(i)
        self._tests_sum += int(res.tests.sum())
        self._tests_hist += np.histogram(res.tests, bins=HISTOGRAM_EDGES)[0]
        base = res.config & CONFIG_MASK
        for code, name in CONFIG_NAMES.items():
            self._dominant[name] += int(np.count_nonzero(base == code))
        for k, v in res.config_counts.items():
            self._config_counts[k] = self._config_counts.get(k, 0) + v
        self.seconds["shade"] += res.seconds.get("shade", 0.0)

    def cancel(self) -> None:
        """Drop the work: nothing has been written and no image was touched."""
        self.cancelled = True
        self._baker = None
        self._stop_pool()

    # -- results ----------------------------------------------------------
    def _passes(self):
        """{pass name: ((H, W, C) float32, channel names)} in file order."""
        w, h = self.camera.resolution
        f = self._frame
        p = {"Shadow": (f["Shadow"][:, :1], ["Shadow.Y"])}
        for li, c in enumerate(self.light_channels):
            p[f"Shadow {c}"] = (f["Shadow"][:, 1 + li:2 + li], [f"Shadow.{c}.Y"])
        p["Irradiance"] = (f["Irradiance"], ["Irradiance.R", "Irradiance.G", "Irradiance.B"])
        p["Config"] = (f["Config"], ["Config.Y"])
        p["Tests"] = (f["Tests"], ["Tests.Y"])
        p["Depth"] = (f["Depth"], ["Depth.Z"])
        p["Normal"] = (f["Normal"], ["Normal.X", "Normal.Y", "Normal.Z"])
        p["Alpha"] = (f["Alpha"], ["A"])
        return {k: (np.ascontiguousarray(a.reshape(h, w, a.shape[1])), names) for k, (a, names) in p.items()}

    def finish(self) -> BakeOutcome:
        self._stop_pool()
        if self.cancelled:
            raise BakeError("the bake was cancelled")
        if self.done_steps < self.total_steps:
            raise BakeError("the bake is not done yet")
        t0 = time.perf_counter()
        if self._hit_count == 0:
            self.warnings.append(f"camera {self.camera_name!r} sees no surface: every pixel is empty")
        outcome = BakeOutcome(warnings=list(self.warnings))
        passes = self._passes()
        self._frame = {}
        for name, (arr, _) in passes.items():
            outcome.arrays[name] = arr
        config_img = passes["Config"][0][..., 0].astype(np.int64)
        colours = np.concatenate([config_colours(config_img), passes["Alpha"][0]], axis=2)
        outcome.arrays["Config colour"] = colours
        self.seconds["assemble"] = time.perf_counter() - t0

        t1 = time.perf_counter()
        if self.output_dir and not os.path.isdir(self.output_dir):
            os.makedirs(self.output_dir, exist_ok=True)  # checked creatable in __init__
        if self.request.write_images:
            for name, (arr, _) in passes.items():
                img = outputs.store_image_datablock(self.image_names[name], arr, non_color=name != "Irradiance")
                img[IMAGE_TAG] = True
                outcome.images.append(img.name)
        if self.exr_path:
            stack = np.concatenate([arr for arr, _ in passes.values()], axis=2)
            chans = [c for _, names in passes.values() for c in names]
            assert chans == self.channel_names()
            outputs.write_image_file(self.exr_path, stack, "exr", channel_names=chans, half=self.request.half_float,
                                     overwrite=self.request.overwrite)
            outcome.files.append(self.exr_path)
            outputs.write_image_file(self.png_path, colours, "png", channel_names=["R", "G", "B", "A"], bit_depth=8,
                                     overwrite=self.request.overwrite)
            outcome.files.append(self.png_path)
        self.seconds["write"] = time.perf_counter() - t1
        outcome.stats = self._stats()
        if self.stats_path:
            os.makedirs(os.path.dirname(self.stats_path), exist_ok=True)  # checked in _plan_writes
            outputs.write_json(self.stats_path, outcome.stats, overwrite=self.request.overwrite)
            outcome.files.append(self.stats_path)
        self.finished = True
        return outcome

    def _stats(self) -> dict:
        import bpy

        dominant = dict(self._dominant)
        hist = {"bin_edges": HISTOGRAM_EDGES[:-1], "counts": self._tests_hist.tolist()}
        total = time.perf_counter() - self._t_start + self._t_init
        s = self.settings
        w, h = self.camera.resolution
        mean = self._tests_sum / self._hit_count if self._hit_count else 0.0
        c = self.camera
        return {
            "penumbra_version": PENUMBRA_VERSION,
            "blender_version": bpy.app.version_string,
            "scene": self.scene.name,
            "mode": "camera",
            "texels": int(self._hit_count),
            "tests_per_texel_mean": mean,
            "tests_per_texel_histogram": hist,
            "pixels": int(w * h),
            "hit_pixels": int(self._hit_count),
            "tests_per_pixel_mean": mean,
            "tests_per_pixel_histogram": hist,
            "configuration_counts": dict(self._config_counts),
            "dominant_configuration_texels": dominant,
            "dominant_configuration_pixels": dominant,
            "config_palette": {k: list(v) for k, v in CONFIG_PALETTE.items()},
            "config_palette_mf_mix_to_white": MF_MIX,
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
            "seconds_total": round(total, 4),
            "settings": {
                "quality": self.request.quality, "epsilon": s.epsilon, "nu": s.nu, "mu": s.mu,
                "max_depth": s.max_depth, "subdivision_tolerance": s.subdivision_tolerance,
                "margin": 0, "backend": self.backend_name,
            },
            "seed": s.seed,
            "lights": [l.name for l in self.lights],
            "receivers": [],
            "camera": {
                "name": self.camera_name, "type": c.type, "resolution": [w, h], "lens_mm": c.lens_mm,
                "sensor_fit": c.sensor_fit, "shift": [c.shift_x, c.shift_y], "ortho_scale": c.ortho_scale,
                "clip": [c.clip_start, c.clip_end],
            },
            "channels": self.channel_names(),
            "warnings": list(self.warnings),
        }


# ---------------------------------------------------------------------------
# Compositor


def add_compositor_shadow_multiply(scene, image, name: str = "Penumbra shadow multiply"):
    """Make the scene's compositor output the render layer times ``image``
    (the camera pass's shadow image; same size as the render). Blender 5.0+:
    a new compositor node group set as the scene's compositor (5.3: its
    active compositor effect; ``blender_compat.new_compositor``), its
    Group Output fed by a Mix (Multiply) node; Blender 4.x: the scene's own
    node tree with a MixRGB (Multiply) into a Composite node. Returns the
    node tree."""
    import bpy

    if isinstance(image, str):
        img = bpy.data.images.get(image)
        if img is None:
            raise BakeError(f"no image named {image!r}")
        image = img
    tree, result_socket = blender_compat.new_compositor(scene, name)
    nodes, links = tree.nodes, tree.links
    rl = nodes.new("CompositorNodeRLayers")
    rl.scene = scene
    im = nodes.new("CompositorNodeImage")
    im.image = image
    mix, a, b, result = blender_compat.new_multiply_node(tree)
    links.new(rl.outputs["Image"], a)
    links.new(im.outputs["Image"], b)
    links.new(result, result_socket)
    if blender_compat.uses_compositor_node_group():
        try:  # a Viewer shows the result in the compositor's backdrop
            viewer = nodes.new("CompositorNodeViewer")
            links.new(result, viewer.inputs[0])
        except RuntimeError:
            pass
    rl.location, im.location, mix.location = (-400, 200), (-400, -200), (0, 0)
    return tree
