"""One lightmap bake, from the scene to the files, in steps.

The straight line of a bake: ``BakeJob.__init__`` validates the request,
gathers lights, occluders and receivers (``gather.py``), rasterises each
receiver's texels (``core/raster.py``) and plans every output path, so all
bad input is refused before any work and nothing is ever half written;
``step()`` bakes one chunk of texel rows (``core/bake.py`` → ``core/shade.py``,
the paper's algorithm); ``finish()`` turns texels into images, dilates the
margin and writes Image datablocks, files and the stats JSON (``outputs.py``).
The modal operator calls ``step()`` on a timer, the headless command and the
Python API call it in a loop: the same code, the same pixels.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..core import raster
from ..core.bake import PointBaker, PointSet
from ..core.occluder_bounds import OccluderBounds
from ..core.configurations import CONFIG_NAMES
from ..core.settings import Settings
from ..core.visibility_backends import make_visibility
from . import gather, outputs
from .bake_request import BACKENDS, FORMATS, MAX_RESOLUTION, MODES, BakeRequest

PENUMBRA_VERSION = "0.1.0"
IMAGE_TAG = "penumbra_bake"  # custom property marking Image datablocks Penumbra made


class BakeError(Exception):
    """A bake that cannot run, with a one-line message for the user."""


@dataclass
class BakeOutcome:
    arrays: dict = field(default_factory=dict)  # name -> (h, w, C) float32, bottom-up
    stats: dict = field(default_factory=dict)
    files: list = field(default_factory=list)
    images: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


@dataclass
class _Receiver:
    name: str
    texels: raster.TexelSet
    baker: PointBaker
    outputs: list  # [(array key, channel names, file path or None, image name)]


def settings_from_request(request: BakeRequest) -> Settings:
    overrides = {k: getattr(request, k) for k in ("epsilon", "nu", "mu") if getattr(request, k) is not None}
    try:
        return Settings.preset(request.quality, seed=int(request.seed), **overrides)
    except (ValueError, TypeError) as exc:
        raise BakeError(str(exc)) from None


def validate_request(request: BakeRequest) -> None:
    """Checks that need no scene: a clear BakeError for each bad value."""
    if request.mode not in MODES:
        raise BakeError(f"unknown mode {request.mode!r}; choose one of {', '.join(MODES)}")
    if request.file_format not in FORMATS:
        raise BakeError(f"unknown file format {request.file_format!r}; choose exr or png")
    if request.backend not in BACKENDS:
        raise BakeError(f"unknown visibility backend {request.backend!r}; choose one of {', '.join(BACKENDS)}")
    for name, res in [("resolution", request.resolution), *request.resolutions.items()]:
        if not isinstance(res, (int, np.integer)) or not 1 <= res <= MAX_RESOLUTION:
            raise BakeError(f"resolution of {name!r} must be between 1 and {MAX_RESOLUTION} texels, got {res!r}")
    if request.texel_density < 0 or not math.isfinite(request.texel_density):
        raise BakeError(f"texel density must be positive, got {request.texel_density!r}")
    if not 0 <= request.margin <= 256:
        raise BakeError(f"margin must be between 0 and 256 texels, got {request.margin!r}")
    if request.png_bit_depth not in (8, 16):
        raise BakeError(f"PNG bit depth must be 8 or 16, got {request.png_bit_depth!r}")
    if request.chunk_points < 1:
        raise BakeError("chunk_points must be at least 1")
    settings_from_request(request)


def _scene_and_depsgraph(context_or_scene):
    import bpy

    scene = getattr(context_or_scene, "scene", None) or context_or_scene
    if scene is None or not isinstance(scene, bpy.types.Scene):
        scene = bpy.context.scene
    view_layer = getattr(context_or_scene, "view_layer", None) or scene.view_layers[0]
    depsgraph = scene.evaluated_depsgraph_get() if hasattr(scene, "evaluated_depsgraph_get") else None
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    return scene, view_layer, depsgraph


def resolve_output_dir(path: str) -> str:
    """Absolute output folder; '//' paths need a saved .blend."""
    import bpy

    if path.startswith("//") and not bpy.data.filepath:
        raise BakeError(
            f"output folder {path!r} is relative to the .blend file, but the file is not saved; "
            "save it first or choose an absolute folder"
        )
    return os.path.abspath(bpy.path.abspath(path))


def check_output_folder(path: str, create: bool = False) -> None:
    """An existing writable folder or, with ``create``, one that can be made
    in its nearest existing parent (as Blender's render output does); it is
    made only when the bake finishes, so a refused or cancelled bake leaves
    nothing behind."""
    if not create and not os.path.exists(path):
        raise BakeError(f"output folder {path!r} does not exist; create it or choose another folder")
    probe = path
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    try:
        outputs.check_output_dir(probe)
    except (OSError, ValueError) as exc:
        where = "" if probe == path else f" (needed to create {path!r})"
        raise BakeError(f"{exc}{where}") from None


def _receiver_objects(scene, request: BakeRequest):
    import bpy

    if not request.objects:
        raise BakeError("no receivers chosen: select the mesh objects to bake lightmaps for")
    objs = []
    for name in request.objects:
        obj = bpy.data.objects.get(name) if isinstance(name, str) else name
        if obj is None:
            raise BakeError(f"no object named {name!r} in this file")
        if obj.type != "MESH":
            raise BakeError(f"receiver {obj.name!r} is a {obj.type.lower()}, not a mesh; lightmaps need a mesh with a UV map")
        if scene.objects.get(obj.name) is None:
            raise BakeError(f"receiver {obj.name!r} is not in scene {scene.name!r}")
        objs.append(obj)
    return objs


def _resolution_for(request: BakeRequest, rm: gather.ReceiverMesh) -> int:
    if rm.name in request.resolutions:
        return int(request.resolutions[rm.name])
    if request.texel_density > 0:
        # The UV square covers the surface: side ≈ sqrt(area / UV area used).
        p = rm.positions
        area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
        uv = rm.uv
        uv_area = 0.5 * np.abs(np.cross(uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0])).sum()
        side = math.sqrt(area / max(uv_area, 1e-12)) * request.texel_density
        return int(min(MAX_RESOLUTION, max(8, round(side))))
    return int(request.resolution)


def _channel_outputs(request: BakeRequest, obj_name: str, light_names: list):
    """[(key, channel names, file stem)] for one receiver in the request's mode."""
    stem = outputs.sanitize_name(obj_name)
    if request.mode == "irradiance":
        return [(f"{obj_name}/irradiance", ["R", "G", "B"], f"{stem}_irradiance")]
    if request.mode == "shadowmask":
        chans = [outputs.sanitize_name(n) for n in light_names[:4]]
        return [(f"{obj_name}/shadowmask", chans, f"{stem}_shadowmask")]
    if request.per_light:
        return [
            (f"{obj_name}/shadow/{ln}", ["Y"], f"{stem}_shadow_{outputs.sanitize_name(ln)}") for ln in light_names
        ]
    return [(f"{obj_name}/shadow", ["Y"], f"{stem}_shadow")]


class BakeJob:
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

        objs = _receiver_objects(self.scene, request)
        hidden = [o.name for o in objs if not o.visible_get(view_layer=self.view_layer)]
        if hidden:
            self.warnings.append(f"receivers hidden in the viewport are baked anyway: {', '.join(hidden)}")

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
        if request.mode == "shadowmask" and len(self.lights) > 4:
            raise BakeError(f"a shadowmask holds at most 4 lights (one per RGBA channel); {len(self.lights)} found — choose up to 4 with the light list")
        self.seconds["gather_lights"] = time.perf_counter() - t0

        t1 = time.perf_counter()
        verts, tris = gather.gather_occluders(depsgraph)
        self.scale = gather.scene_scale(verts) if len(verts) else 1.0
        self.visibility, notice = make_visibility(verts, tris, backend=request.backend, segment_epsilon=self.settings.segment_epsilon)
        if notice:
            self.warnings.append(notice)
        self.backend_name = type(self.visibility).__name__
        # Boxes around the occluders: points whose light frusta miss them all
        # are fully lit without a single ray (exact), and C000 blind spots show.
        self.occluder_bounds = OccluderBounds(verts, tris) if len(tris) else None
        self.seconds["gather_occluders"] = time.perf_counter() - t1

        t2 = time.perf_counter()
        self.output_dir = resolve_output_dir(request.output_dir) if request.output_dir else None
        if self.output_dir:
            check_output_folder(self.output_dir, create=request.create_output_dir)
        self.receivers: list = []
        light_names = [l.name for l in self.lights]
        for obj in objs:
            try:
                rm = gather.gather_receiver(depsgraph, obj, uv_map=request.uv_map or None)
            except ValueError as exc:
                raise BakeError(str(exc)) from None
            bad_uv = raster.uv_out_of_range(rm.uv)
            if np.any(bad_uv):
                raise BakeError(
                    f"receiver {obj.name!r}: {int(np.count_nonzero(bad_uv))} triangles of UV map {rm.uv_map!r} lie outside [0, 1]; "
                    "pack the UVs into the unit square"
                )
            res = _resolution_for(request, rm)
            overlap = raster.uv_overlap_fraction(rm.uv, (res, res))
            if overlap > 0.001:
                self.warnings.append(f"receiver {obj.name!r}: {overlap:.1%} of its texels are claimed by overlapping UVs in {rm.uv_map!r}")
            texels = raster.rasterize(rm.uv, rm.positions, rm.normals, (res, res), margin=request.margin)
            if len(texels) == 0:
                raise BakeError(f"receiver {obj.name!r} covers no texel at {res}x{res}; raise the resolution or check its UVs")
            pts = raster.offset_points(texels.points, texels.normals, self.scale)
            ps = PointSet(pts, texels.normals, texels.query_ids, texels.prev)
            baker = PointBaker(ps, self.lights, self.visibility, self.settings, request.chunk_points,
                               occluder_bounds=self.occluder_bounds)
            outs = []
            for key, chans, stem in _channel_outputs(request, obj.name, light_names):
                path = os.path.join(self.output_dir, f"{stem}.{request.file_format}") if self.output_dir else None
                image_name = f"Penumbra {key.replace('/', ' ')}"
                outs.append((key, chans, path, image_name))
            self.receivers.append(_Receiver(obj.name, texels, baker, outs))
        self.seconds["rasterize"] = time.perf_counter() - t2
        self._plan_writes()
        self.total_steps = sum(len(r.baker.chunks) for r in self.receivers)
        self.done_steps = 0
        self._current = 0
        self._t_start = time.perf_counter()
        self._t_init = self._t_start - t0

    # -- planning ---------------------------------------------------------
    def _plan_writes(self):
        """Refuse, before any work, every write that would lose something."""
        import bpy

        paths = [p for r in self.receivers for (_, _, p, _) in r.outputs if p]
        self.stats_path = None
        if self.request.stats_path:
            self.stats_path = os.path.abspath(bpy.path.abspath(self.request.stats_path))
        elif self.output_dir:
            self.stats_path = os.path.join(self.output_dir, f"{outputs.sanitize_name(self.scene.name)}_stats.json")
        if self.stats_path:
            paths.append(self.stats_path)
        if len(set(paths)) != len(paths):
            raise BakeError("two outputs would be written to the same file; rename the objects or lights")
        if not self.request.overwrite:
            existing = [p for p in paths if os.path.exists(p)]
            if existing:
                more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
                raise BakeError(f"{existing[0]} already exists{more}; turn on overwrite to replace it")
        if self.request.write_images:
            for r in self.receivers:
                for _, _, _, name in r.outputs:
                    img = bpy.data.images.get(name)
                    if img is not None and not img.get(IMAGE_TAG) and not self.request.overwrite:
                        raise BakeError(f"an image named {name!r} exists and was not made by Penumbra; rename it or turn on overwrite")

    # -- stepping ---------------------------------------------------------
    @property
    def progress(self) -> float:
        return 1.0 if self.total_steps == 0 else self.done_steps / self.total_steps

    @property
    def current_object(self) -> str:
        return self.receivers[min(self._current, len(self.receivers) - 1)].name

    @property
    def eta_seconds(self):
        if self.done_steps == 0:
            return None
        elapsed = time.perf_counter() - self._t_start
        return elapsed / self.done_steps * (self.total_steps - self.done_steps)

    @property
    def message(self) -> str:
        eta = self.eta_seconds
        tail = f" ETA {eta:.1f}s" if eta is not None else ""
        return f"{self.current_object} {self.progress:.0%}{tail}"

    def step(self) -> bool:
        """Bake one chunk; True once every chunk of every receiver is done."""
        if self.cancelled:
            raise BakeError("the bake was cancelled")
        while self._current < len(self.receivers) and self.receivers[self._current].baker.done:
            self._current += 1
        if self._current >= len(self.receivers):
            return True
        self.receivers[self._current].baker.step()
        self.done_steps += 1
        return self.done_steps >= self.total_steps

    def run(self, report=None) -> "BakeOutcome":
        """Step to the end (calling ``report(job)`` after each chunk), then finish."""
        while not self.step():
            if report:
                report(self)
        return self.finish()

    def cancel(self) -> None:
        """Drop the work: nothing has been written and no image was touched."""
        self.cancelled = True
        for r in self.receivers:
            r.baker = None

    # -- results ----------------------------------------------------------
    def _arrays(self, r: _Receiver):
        res = r.baker.result()
        tex = r.texels
        out = {}
        for key, chans, _, _ in r.outputs:
            if self.request.mode == "irradiance":
                values = res.irradiance()
            elif self.request.mode == "shadowmask":
                values = np.stack([res.shadow_factor(i) for i in range(len(chans))], axis=1)
                if values.shape[1] < 4:  # unused channels stay unshadowed
                    values = np.concatenate([values, np.ones((len(values), 4 - values.shape[1]))], axis=1)
            elif key.startswith(f"{r.name}/shadow/"):
                values = res.shadow_factor(res.light_names.index(key.rsplit("/", 1)[1]))[:, None]
            else:
                values = res.shadow_factor()[:, None]
            fill = 0.0 if self.request.mode == "irradiance" else 1.0
            img = tex.dilate(tex.scatter(values.astype(np.float32), fill=fill))
            out[key] = np.ascontiguousarray(img, dtype=np.float32)
        return res, out

    def finish(self) -> BakeOutcome:
        if self.cancelled:
            raise BakeError("the bake was cancelled")
        if self.done_steps < self.total_steps:
            raise BakeError("the bake is not done yet")
        t0 = time.perf_counter()
        outcome = BakeOutcome(warnings=list(self.warnings))
        per_receiver = []
        tests_all, configs_all, counts = [], [], {}
        for r in self.receivers:
            res, arrays = self._arrays(r)
            outcome.arrays.update(arrays)
            tests_all.append(res.tests)
            configs_all.append(res.config)
            for k, v in res.config_counts.items():
                counts[k] = counts.get(k, 0) + v
            per_receiver.append(
                {
                    "name": r.name,
                    "resolution": list(r.texels.resolution),
                    "texels": len(r.texels),
                    "tests_per_texel_mean": float(res.tests.mean()),
                    "files": [p for (_, _, p, _) in r.outputs if p],
                }
            )
            self.seconds["shade"] = self.seconds.get("shade", 0.0) + res.seconds.get("shade", 0.0)
            self.result_by_receiver = getattr(self, "result_by_receiver", {})
            self.result_by_receiver[r.name] = res
        self.seconds["assemble"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        if self.output_dir and not os.path.isdir(self.output_dir):
            os.makedirs(self.output_dir, exist_ok=True)  # checked creatable in __init__
        if self.request.write_images:
            for r in self.receivers:
                for key, chans, _, name in r.outputs:
                    img = outputs.store_image_datablock(name, outcome.arrays[key], non_color=self.request.mode != "irradiance")
                    img[IMAGE_TAG] = True
                    outcome.images.append(img.name)
        if self.output_dir:
            for r in self.receivers:
                for key, chans, path, _ in r.outputs:
                    outputs.write_image_file(
                        path, outcome.arrays[key], self.request.file_format, channel_names=chans,
                        half=self.request.half_float, bit_depth=self.request.png_bit_depth,
                        overwrite=self.request.overwrite,
                    )
                    outcome.files.append(path)
        self.seconds["write"] = time.perf_counter() - t1
        tests = np.concatenate(tests_all)
        outcome.stats = self._stats(tests, np.concatenate(configs_all), counts, per_receiver)
        if self.stats_path:
            outputs.write_json(self.stats_path, outcome.stats, overwrite=self.request.overwrite)
            outcome.files.append(self.stats_path)
        self.finished = True
        return outcome

    def _stats(self, tests, configs, counts, per_receiver) -> dict:
        import bpy

        hist_edges = [0, 1, 4, 8, 12, 16, 20, 26, 32, 48, 64, 96, 128, 256, 1 << 30]
        hist, _ = np.histogram(tests, bins=hist_edges)
        dominant = {name: int(np.count_nonzero((configs & 7) == code)) for code, name in enumerate(CONFIG_NAMES)}
        total = time.perf_counter() - self._t_start + self._t_init
        s = self.settings
        return {
            "penumbra_version": PENUMBRA_VERSION,
            "blender_version": bpy.app.version_string,
            "scene": self.scene.name,
            "mode": self.request.mode,
            "texels": int(len(tests)),
            "tests_per_texel_mean": float(tests.mean()) if len(tests) else 0.0,
            "tests_per_texel_histogram": {"bin_edges": hist_edges[:-1], "counts": hist.tolist()},
            "configuration_counts": counts,
            "dominant_configuration_texels": dominant,
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
            "seconds_total": round(total, 4),
            "settings": {
                "quality": self.request.quality, "epsilon": s.epsilon, "nu": s.nu, "mu": s.mu,
                "max_depth": s.max_depth, "subdivision_tolerance": s.subdivision_tolerance,
                "margin": self.request.margin, "backend": self.backend_name,
            },
            "seed": s.seed,
            "lights": [l.name for l in self.lights],
            "receivers": per_receiver,
            "warnings": list(self.warnings),
        }


def precheck(scene, request: BakeRequest) -> list:
    """Cheap checks for the panel, before the user clicks Bake.

    Returns [(severity, message)] with severity "ERROR" (the bake cannot run)
    or "WARNING". It reads only object and mesh data (no rasterising beyond a
    coarse UV-overlap estimate), so panels can call it while drawing.
    """
    import bpy

    problems = []
    try:
        validate_request(request)
    except BakeError as exc:
        problems.append(("ERROR", str(exc)))
    if request.output_dir and request.output_dir.startswith("//") and not bpy.data.filepath:
        problems.append(("ERROR", "save the .blend first: the output folder is relative to it"))
    has_light = False
    for obj in scene.objects:
        if request.lights and obj.name not in request.lights:
            continue
        if obj.type == "LIGHT" and obj.data.type == "AREA":
            has_light = True
            break
        if obj.type == "MESH" and any(
            slot.material is not None and gather.material_emission(slot.material).max() > 0 for slot in obj.material_slots
        ):
            has_light = True
            break
    if not has_light:
        problems.append(("ERROR", "no lights: add an Area light or a mesh with an emissive material"))
    if not request.objects:
        problems.append(("ERROR", "no receivers: select the mesh objects to bake"))
    for name in request.objects:
        obj = bpy.data.objects.get(name)
        if obj is None:
            problems.append(("ERROR", f"no object named {name!r}"))
            continue
        if obj.type != "MESH":
            problems.append(("ERROR", f"{obj.name!r} is not a mesh"))
            continue
        uv_layers = obj.data.uv_layers
        if len(uv_layers) == 0:
            problems.append(("ERROR", f"{obj.name!r} has no UV map"))
            continue
        if request.uv_map and request.uv_map not in uv_layers:
            problems.append(("ERROR", f"{obj.name!r} has no UV map {request.uv_map!r}"))
            continue
        if not obj.visible_get():
            problems.append(("WARNING", f"{obj.name!r} is hidden; it will be baked anyway"))
        layer = uv_layers[request.uv_map] if request.uv_map else uv_layers.get(gather.default_uv_map(obj.data))
        n = len(layer.uv)
        uv = np.empty(n * 2)
        layer.uv.foreach_get("vector", uv)
        uv = uv.reshape(-1, 2)
        if n and (uv.min() < -1e-6 or uv.max() > 1 + 1e-6):
            problems.append(("ERROR", f"{obj.name!r}: UVs of {layer.name!r} lie outside [0, 1]"))
    return problems


def create_job(context_or_scene, request: BakeRequest):
    """The job for ``request``: the camera pass (``camera_pass.CameraJob``)
    when ``request.camera`` is set, else lightmaps (``BakeJob``). Both have
    the same interface, so every way in steps either the same way."""
    if request.camera:
        from .camera_pass import CameraJob

        return CameraJob(context_or_scene, request)
    return BakeJob(context_or_scene, request)
