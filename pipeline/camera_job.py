"""The camera render pass: penumbrae of every pixel's first visible surface.

``CameraJob`` is a ``job.Job`` like the lightmaps: ``__init__`` validates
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

import re
import time
from dataclasses import dataclass

import numpy as np

from ..core.parallel.point_baker import PointSet
from ..core.points import raster
from ..core.points.camera_rays import MAX_RESOLUTION, CameraModel, primary_rays, ray_limits, scanline_prev
from ..core.sources.configurations import CONFIG_MASK, CONFIG_NAMES, FULLY_OCCLUDED, MF_USED
from . import blender_compat, outputs
from .job import TESTS_HISTOGRAM_EDGES, BakeOutcome, Job, row_bands
from .validation import BakeError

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
        raise BakeError(f"camera {cam.name!r} is {data.type.lower()}: "
                        "only perspective and orthographic cameras are supported")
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


HISTOGRAM_EDGES = TESTS_HISTOGRAM_EDGES  # the lightmaps' bins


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


class CameraJob(Job):
    """The camera pass: one point per pixel whose primary ray hits."""

    message_prefix = "camera "
    mode_name = "camera"
    stats_suffix = "_camera_stats"

    def _check_targets(self) -> None:
        self.camera = gather_camera(self.scene)
        self.camera_name = self.scene.camera.name
        if self.request.file_format != "exr":
            self.warnings.append("the camera pass is always written as a multilayer EXR "
                                 "(plus a PNG of the configurations)")

    def _check_scene(self, vertices, triangles) -> None:
        self.light_channels = [channel_safe(name) for name in self.light_names]
        seen = {}
        for i, c in enumerate(self.light_channels):  # unique channel names
            k = seen.get(c, 0)
            seen[c] = k + 1
            if k:
                self.light_channels[i] = f"{c}_{k}"
        _, eye = self.camera.rotation_and_origin()
        if camera_inside(self.visibility, vertices, triangles, eye):
            raise BakeError(
                f"camera {self.camera_name!r} is inside a closed mesh: "
                "every direction from it first meets a back face; "
                "move the camera out of the object"
            )

    def _point_count(self) -> int:
        w, h = self.camera.resolution
        return w * h

    def _plan_bands(self) -> list:
        # Bands of whole scanlines, each one PointBaker: memory stays bounded
        # at any render size (the passes themselves are the only whole-frame
        # arrays); pixel-index random keys make the bands invisible.
        w, h = self.camera.resolution
        nl = len(self.lights)
        miss = 65504.0 if self.request.half_float else MISS_DEPTH  # half floats top out at 65504
        self._frame = {  # (H*W, C) float32 passes, filled band by band
            "Shadow": np.ones((h * w, 1 + nl), np.float32),  # combined, then one per light
            "Irradiance": np.zeros((h * w, 3), np.float32),
            "Config": np.full((h * w, 1), -1.0, np.float32),
            "Tests": np.zeros((h * w, 1), np.float32),
            "Depth": np.full((h * w, 1), miss, np.float32),
            "Normal": np.zeros((h * w, 3), np.float32),
            "Alpha": np.zeros((h * w, 1), np.float32),
        }
        self.seconds["primary_rays"] = 0.0
        self.seconds["shade"] = 0.0
        return [(self.camera_name, b) for b in row_bands(h, w, self.band_points, self.first_band_points)]

    def _outputs(self):
        stem = outputs.sanitize_name(self.scene.name)
        files = {"exr": f"{stem}_camera.exr", "png": f"{stem}_camera_config.png"}
        return files, [f"Penumbra camera {p}" for p in self.pass_names()]

    def channel_names(self) -> list:
        """The EXR's channels, in the order the passes are stacked."""
        return ["Shadow.Y", *(f"Shadow.{c}.Y" for c in self.light_channels), "Irradiance.R", "Irradiance.G",
                "Irradiance.B", "Config.Y", "Tests.Y", "Depth.Z", "Normal.X", "Normal.Y", "Normal.Z", "A"]

    def pass_names(self) -> list:
        return ["Shadow", *(f"Shadow {c}" for c in self.light_channels),
                "Irradiance", "Config", "Tests", "Depth", "Normal", "Alpha"]

    @property
    def exr_path(self):
        return self.paths.get("exr")

    @property
    def png_path(self):
        return self.paths.get("png")

    # -- stepping ---------------------------------------------------------
    def _start_band(self, target, band):
        t0 = time.perf_counter()
        hits = camera_hits(self.camera, self.visibility, self.scale, band)
        self.seconds["primary_rays"] += time.perf_counter() - t0
        return hits.pointset, hits

    def _scatter(self, target, band, hits, res) -> None:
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

    def _hit_count(self) -> int:
        t = self.tallies.get(self.camera_name)
        return t.points if t else 0

    def _assemble(self) -> dict:
        if self._hit_count() == 0:
            self.warnings.append(f"camera {self.camera_name!r} sees no surface: every pixel is empty")
        self._pass_channels = self._passes()
        self._frame = {}
        arrays = {name: arr for name, (arr, _) in self._pass_channels.items()}
        config_img = arrays["Config"][..., 0].astype(np.int64)
        arrays["Config colour"] = np.concatenate([config_colours(config_img), arrays["Alpha"]], axis=2)
        return arrays

    def _write(self, outcome: BakeOutcome) -> None:
        req = self.request
        passes, self._pass_channels = self._pass_channels, None
        if req.write_images:
            for name, image in zip(passes, self.image_names):
                img = self._store_image(image, passes[name][0], non_color=name != "Irradiance")
                outcome.images.append(img.name)
        if self.exr_path:
            stack = np.concatenate([arr for arr, _ in passes.values()], axis=2)
            chans = [c for _, names in passes.values() for c in names]
            assert chans == self.channel_names()
            outputs.write_image_file(self.exr_path, stack, "exr", channel_names=chans, half=req.half_float,
                                     overwrite=req.overwrite)
            outcome.files.append(self.exr_path)
            outputs.write_image_file(self.png_path, outcome.arrays["Config colour"], "png",
                                     channel_names=["R", "G", "B", "A"], bit_depth=8, overwrite=req.overwrite)
            outcome.files.append(self.png_path)

    def _margin(self) -> int:
        return 0

    def _stats_extra(self) -> dict:
        t = self.tallies.get(self.camera_name)
        hits = t.points if t else 0
        w, h = self.camera.resolution
        c = self.camera
        return {
            "pixels": int(w * h),
            "hit_pixels": int(hits),
            "tests_per_pixel_mean": t.tests_sum / hits if hits else 0.0,
            "tests_per_pixel_histogram": {
                "bin_edges": HISTOGRAM_EDGES[:-1],
                "counts": (t.tests_hist if t else np.zeros(len(HISTOGRAM_EDGES) - 1, np.int64)).tolist()},
            "dominant_configuration_pixels": {name: int(t.dominant[code]) if t else 0
                                              for code, name in CONFIG_NAMES.items()},
            "config_palette": {k: list(v) for k, v in CONFIG_PALETTE.items()},
            "config_palette_mf_mix_to_white": MF_MIX,
            "camera": {
                "name": self.camera_name, "type": c.type, "resolution": [w, h], "lens_mm": c.lens_mm,
                "sensor_fit": c.sensor_fit, "shift": [c.shift_x, c.shift_y], "ortho_scale": c.ortho_scale,
                "clip": [c.clip_start, c.clip_end],
            },
            "channels": self.channel_names(),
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
