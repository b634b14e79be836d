"""One lightmap bake, from the scene to the files, in steps.

The straight line of a bake: ``BakeJob.__init__`` validates the request,
gathers lights, occluders and receivers (``gather.py``), rasterises each
receiver's texels (``core/points/raster.py``) and plans every output path, so all
bad input is refused before any work and nothing is ever half written;
``step()`` bakes one chunk of texel rows (``core/parallel/point_baker.py`` → ``core/shade.py``,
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

from ..core.points import raster
from ..core.parallel.point_baker import PointBaker, PointSet
from ..core.visibility.occluder_bounds import OccluderBounds
from ..core.sources.configurations import CONFIG_NAMES
from ..core.settings import Settings
from ..core.visibility.backends import make_visibility
from . import blender_compat, gather, lamps, outputs
from .request import BACKENDS, FORMATS, MAX_RESOLUTION, MODES, BakeRequest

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
    """One receiver, baked band by band: a band of whole texel rows is
    rasterised, baked and written into the images, then dropped, so memory
    stays bounded at any resolution (TDF's coherence runs along rows, so
    bands never change an answer)."""

    name: str
    mesh: gather.ReceiverMesh
    resolution: int
    islands: np.ndarray  # (T,) UV island per triangle, computed once
    outputs: list  # [(array key, channel names, file path or None, image name)]
    bands: list  # [(r0, r1)] rows per band
    images: dict = field(default_factory=dict)  # key -> (h, w, C) float32, filled band by band
    mask: np.ndarray = None  # (h, w) texels covered
    next_band: int = 0
    baker: PointBaker = None  # the band being baked
    band_texels: raster.TexelSet = None
    texels: int = 0
    tests_sum: int = 0
    tests_hist: np.ndarray = None
    config_counts: dict = field(default_factory=dict)
    dominant: np.ndarray = None  # texels per dominant configuration (8 base codes)
    shade_seconds: float = 0.0

    @property
    def done(self) -> bool:
        return self.next_band >= len(self.bands) and self.baker is None


OVERLAP_GRID_MAX = 1024  # texels per side for the overlapping-UV estimate
TESTS_HISTOGRAM_EDGES = [0, 1, 4, 8, 12, 16, 20, 26, 32, 48, 64, 96, 128, 256, 1 << 30]


def settings_from_request(request: BakeRequest) -> Settings:
    overrides = {k: getattr(request, k) for k in ("epsilon", "nu", "mu") if getattr(request, k) is not None}
    try:
        return Settings.preset(request.quality, seed=int(request.seed),
                               light_threshold=float(request.light_threshold), **overrides)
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
    if not isinstance(request.workers, (int, np.integer)) or not 0 <= request.workers <= 64:
        raise BakeError(f"workers must be 0 (automatic) or a process count up to 64, got {request.workers!r}")
    if not (isinstance(request.light_threshold, (int, float)) and 0.0 <= request.light_threshold < 1.0):
        raise BakeError(f"light threshold must be a fraction in [0, 1), got {request.light_threshold!r}")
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


def worker_count(request: BakeRequest, visibility) -> int:
    """Worker processes for the bake (1: it runs in this process alone):
    ``request.workers``, or all cores (up to 8) for 0. Only with Embree: a
    worker is a plain Python without Blender, so it cannot build mathutils'
    BVHTree, which then bakes in Blender's process."""
    from ..core.visibility.embree import EmbreeVisibility

    if not isinstance(visibility, EmbreeVisibility):
        return 1
    if request.workers:
        return int(request.workers)
    return max(1, min(8, os.cpu_count() or 1))


def _nearest_existing(path: str) -> str:
    """``path`` or its nearest ancestor that exists (where a missing folder
    would be created)."""
    probe = path
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    return probe


def check_output_folder(path: str, create: bool = False) -> None:
    """An existing writable folder or, with ``create``, one that can be made
    in its nearest existing parent (as Blender's render output does); it is
    made only when the bake finishes, so a refused or cancelled bake leaves
    nothing behind."""
    if not create and not os.path.exists(path):
        raise BakeError(f"output folder {path!r} does not exist; create it or choose another folder")
    probe = _nearest_existing(path)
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
        uv_area = 0.5 * np.abs(_cross2(uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0])).sum()
        side = math.sqrt(area / max(uv_area, 1e-12)) * request.texel_density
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


class SteppedJob:
    """What the lightmap and camera jobs share: progress, ETA, a status line
    and ``run``. Subclasses set ``total_steps``, ``done_steps``, ``_t_start``
    and ``message_prefix``, and implement ``step``, ``finish`` and
    ``current_object``."""

    message_prefix = ""
    _pool = None  # the job's worker processes, started by the first band that needs them
    # Fewer points than this in a whole job bake in Blender's process:
    # starting a worker (an interpreter, numpy, the scene) costs about as
    # much as baking this many points.
    PROCESS_MIN_POINTS = 16384

    def _plan_workers(self, request: BakeRequest, points: int, vertices, triangles) -> None:
        """Decide, once per job, how many worker processes bake it
        (``self.workers``; 1 = none, in this process). Subclasses call it
        after making ``visibility``; ``points`` is the job's estimated total."""
        self.workers = worker_count(request, self.visibility)
        self._occluders = (vertices, triangles)
        self._use_pool = self.workers > 1 and points >= self.PROCESS_MIN_POINTS
        if not self._use_pool:
            self.workers = 1  # what the stats report: the processes that bake
        # Points per band: a chunk each in this process; with workers, several
        # tasks each, so a band's last task idles the others only briefly
        # and the band changes (rasterised here, workers waiting) are few.
        self.band_points = request.chunk_points * self.workers * (PointBaker.TASKS_PER_WORKER if self._use_pool else 1)

    def _band_baker(self, pointset):
        """The baker of one band: a PointBaker on the job's worker processes
        (started by the first band, shared by every band and receiver, so each
        worker builds the scene once), or in this process; an EmptyBaker for a
        band with nothing in it (it still takes one step). Subclasses set
        ``lights``, ``visibility``, ``settings``, ``request`` and
        ``occluder_bounds`` and call ``_plan_workers``."""
        if not len(pointset):
            return EmptyBaker()
        if self._use_pool and self._pool is None:
            self._pool = self._start_pool()
        return PointBaker(pointset, self.lights, self.visibility, self.settings, self.request.chunk_points,
                          occluder_bounds=self.occluder_bounds, pool=self._pool)

    def _start_pool(self):
        from ..core.parallel import tasks
        from ..core.parallel.process_pool import ProcessPool

        verts, tris = self._occluders
        bounds = None if self.occluder_bounds is None else self.occluder_bounds.params
        payload = tasks.scene_payload(verts, tris, self.lights, self.settings, "embree",
                                      self.visibility.segment_epsilon, bounds)
        try:
            return ProcessPool(self.workers, payload)
        except OSError as exc:  # no usable interpreter to start: bake here, slower but the same
            self.warnings.append(f"cannot start worker processes ({exc}); baking on one core")
            self._use_pool = False
            self.workers = 1
            return None

    def _baker_step(self, baker) -> bool:
        """``baker.step()``, a failed worker process as a BakeError."""
        from ..core.parallel.process_pool import WorkerError

        try:
            return baker.step()
        except WorkerError as exc:
            raise BakeError(str(exc)) from None

    def _stop_pool(self) -> None:
        """Kill the worker processes (finish, cancel or error): none is left running."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    @property
    def progress(self) -> float:
        return 1.0 if self.total_steps == 0 else self.done_steps / self.total_steps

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
        return f"{self.message_prefix}{self.current_object} {self.progress:.0%}{tail}"

    def run(self, report=None) -> "BakeOutcome":
        """Step to the end (calling ``report(job)`` after each step), then
        finish; on any error the job is cancelled (no worker left running)."""
        try:
            while not self.step():
                if report:
                    report(self)
            return self.finish()
        except BaseException:
            if not self.finished:
                self.cancel()
            raise


class BakeJob(SteppedJob):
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
            skipped = [w for w in self.warnings if w.startswith("light ")]
            why = f" ({'; '.join(skipped)})" if skipped else ""
            raise BakeError("no lights found: add an Area light or a mesh with an emissive material"
                            f" (zero-strength and zero-area lights are skipped){why}")
        if request.mode == "shadowmask" and len(self.lights) > 4:
            raise BakeError(f"a shadowmask holds at most 4 lights (one per RGBA channel); {len(self.lights)} found — choose up to 4 with the light list")
        self.seconds["gather_lights"] = time.perf_counter() - t0

        # Receivers are read before the occluders, so a bad receiver (no UV
        # map, NaN or zero-area faces) is named as such.
        receiver_meshes = []
        for obj in objs:
            try:
                receiver_meshes.append(gather.gather_receiver(depsgraph, obj, uv_map=request.uv_map or None))
            except ValueError as exc:
                raise BakeError(str(exc)) from None

        t1 = time.perf_counter()
        verts, tris = gather.gather_occluders(depsgraph)
        if not np.all(np.isfinite(verts)):
            raise BakeError("a shadow-casting object has NaN or infinite vertex coordinates; fix or hide it")
        self.scale = gather.scene_scale(verts) if len(verts) else 1.0
        self.visibility, notice = make_visibility(verts, tris, backend=request.backend, segment_epsilon=self.settings.segment_epsilon)
        if notice:
            self.warnings.append(notice)
        self.backend_name = type(self.visibility).__name__
        # Boxes around the occluders: points whose light frusta miss them all
        # are fully lit without a single ray (exact), and C000 blind spots show.
        self.occluder_bounds = OccluderBounds(verts, tris, segment_epsilon=self.settings.segment_epsilon) if len(tris) else None
        self.seconds["gather_occluders"] = time.perf_counter() - t1

        t2 = time.perf_counter()
        self.output_dir = resolve_output_dir(request.output_dir) if request.output_dir else None
        if self.output_dir:
            check_output_folder(self.output_dir, create=request.create_output_dir)
        self.receivers: list = []
        self.light_names = [l.name for l in self.lights]
        self._plan_workers(request, sum(_resolution_for(request, rm) ** 2 for rm in receiver_meshes), verts, tris)
        for obj, rm in zip(objs, receiver_meshes):
            bad_uv = raster.uv_out_of_range(rm.uv)
            if np.any(bad_uv):
                raise BakeError(
                    f"receiver {obj.name!r}: {int(np.count_nonzero(bad_uv))} triangles of UV map {rm.uv_map!r} lie outside [0, 1]; "
                    "pack the UVs into the unit square"
                )
            uv_area = 0.5 * np.abs(_cross2(rm.uv[:, 1] - rm.uv[:, 0], rm.uv[:, 2] - rm.uv[:, 0])).sum()
            if not uv_area > 0:
                raise BakeError(f"receiver {obj.name!r}: every triangle of UV map {rm.uv_map!r} has zero UV area; unwrap it")
            res = _resolution_for(request, rm)
            # An estimate is enough for the warning; capped so a 16k bake does
            # not rasterise its whole map just to count overlaps.
            grid = min(res, OVERLAP_GRID_MAX)
            overlap = raster.uv_overlap_fraction(rm.uv, (grid, grid))
            if overlap > 0.001:
                self.warnings.append(f"receiver {obj.name!r}: {overlap:.1%} of its texels are claimed by overlapping UVs in {rm.uv_map!r}")
            rows = max(1, self.band_points // res)
            bands = [(r0, min(res, r0 + rows)) for r0 in range(0, res, rows)]
            outs = []
            for key, chans, stem in _channel_outputs(request, obj.name, self.light_names):
                path = os.path.join(self.output_dir, f"{stem}.{request.file_format}") if self.output_dir else None
                image_name = f"Penumbra {key.replace('/', ' ')}"
                outs.append((key, chans, path, image_name))
            self.receivers.append(_Receiver(obj.name, rm, res, raster.triangle_islands(rm.uv, rm.positions), outs, bands))
        self.seconds["rasterize"] = time.perf_counter() - t2
        self._plan_writes()
        self.total_steps = sum(len(r.bands) for r in self.receivers)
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
            folder = os.path.dirname(self.stats_path)
            if folder != self.output_dir:
                check_output_folder(folder, create=self.request.create_output_dir)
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
    def current_object(self) -> str:
        return self.receivers[min(self._current, len(self.receivers) - 1)].name

    @property
    def progress(self) -> float:
        if self.total_steps == 0:
            return 1.0
        r = self.receivers[min(self._current, len(self.receivers) - 1)]
        part = r.baker.progress if r.baker is not None else 0.0
        return min(1.0, (self.done_steps + part) / self.total_steps)

    def step(self) -> bool:
        """Bake the next chunk(s) of the current band; True once every band
        of every receiver is done."""
        if self.cancelled:
            raise BakeError("the bake was cancelled")
        while self._current < len(self.receivers) and self.receivers[self._current].done:
            self._current += 1
        if self._current >= len(self.receivers):
            return True
        r = self.receivers[self._current]
        if r.baker is None:
            self._start_band(r)
        if self._baker_step(r.baker):
            self._finish_band(r)
            self.done_steps += 1
        return self.done_steps >= self.total_steps

    def _start_band(self, r: _Receiver) -> None:
        rm = r.mesh
        t0 = time.perf_counter()
        tex = raster.rasterize(rm.uv, rm.positions, rm.normals, (r.resolution, r.resolution),
                               margin=self.request.margin, islands=r.islands, rows=r.bands[r.next_band])
        self.seconds["rasterize"] = self.seconds.get("rasterize", 0.0) + time.perf_counter() - t0
        r.next_band += 1
        if r.mask is None:
            r.mask = np.zeros((r.resolution, r.resolution), dtype=bool)
            r.tests_hist = np.zeros(len(TESTS_HISTOGRAM_EDGES) - 1, dtype=np.int64)
            r.dominant = np.zeros(8, dtype=np.int64)
            for key, chans, _, _ in r.outputs:
                fill = 0.0 if self.request.mode == "irradiance" else 1.0
                r.images[key] = np.full((r.resolution, r.resolution, len(chans)), fill, dtype=np.float32)
        r.band_texels = tex
        pts = raster.offset_points(tex.points, tex.normals, self.scale)
        ps = PointSet(pts, tex.normals, tex.query_ids, tex.prev)
        r.baker = self._band_baker(ps)

    def _finish_band(self, r: _Receiver) -> None:
        tex, baker = r.band_texels, r.baker
        r.baker, r.band_texels = None, None
        if not len(tex):
            return
        res = baker.result()
        x, y = tex.xy[:, 0], tex.xy[:, 1]
        r.mask[y, x] = True
        for key, values in self._values(r, res).items():
            r.images[key][y, x] = values
        r.texels += len(tex)
        r.tests_sum += int(res.tests.sum())
        r.tests_hist += np.histogram(res.tests, bins=TESTS_HISTOGRAM_EDGES)[0]
        r.dominant += np.bincount(res.config & 7, minlength=8)[:8]
        for k, v in res.config_counts.items():
            r.config_counts[k] = r.config_counts.get(k, 0) + v
        r.shade_seconds += res.seconds.get("shade", 0.0)

    def _values(self, r: _Receiver, res) -> dict:
        """Per-texel values (N, C) of each output of ``r`` from a band's result."""
        out = {}
        for key, chans, _, _ in r.outputs:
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

    def cancel(self) -> None:
        """Drop the work: nothing has been written and no image was touched."""
        self.cancelled = True
        self._stop_pool()
        for r in self.receivers:
            r.baker = None

    # -- results ----------------------------------------------------------
    def finish(self) -> BakeOutcome:
        self._stop_pool()
        if self.cancelled:
            raise BakeError("the bake was cancelled")
        if self.done_steps < self.total_steps:
            raise BakeError("the bake is not done yet")
        t0 = time.perf_counter()
        outcome = BakeOutcome(warnings=list(self.warnings))
        for r in self.receivers:
            for key, _, _, _ in r.outputs:
                # Dilate the margin so mip-maps and bilinear filtering do not bleed.
                outcome.arrays[key] = np.ascontiguousarray(raster.dilate(r.images[key], r.mask, self.request.margin))
            r.images = {}
            self.seconds["shade"] = self.seconds.get("shade", 0.0) + r.shade_seconds
        self.seconds["assemble"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        if self.output_dir and not os.path.isdir(self.output_dir):
            os.makedirs(self.output_dir, exist_ok=True)  # checked creatable in __init__
        if self.request.write_images:
            for r in self.receivers:
                for key, chans, _, name in r.outputs:
                    img = outputs.store_image_datablock(name, outcome.arrays[key], non_color=self.request.mode != "irradiance")
                    img[IMAGE_TAG] = True
                    img.use_fake_user = True  # kept in the .blend even before a material uses it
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
        outcome.stats = self._stats()
        if self.stats_path:
            os.makedirs(os.path.dirname(self.stats_path), exist_ok=True)  # checked in _plan_writes
            outputs.write_json(self.stats_path, outcome.stats, overwrite=self.request.overwrite)
            outcome.files.append(self.stats_path)
        self.finished = True
        return outcome

    def _stats(self) -> dict:
        import bpy

        texels = sum(r.texels for r in self.receivers)
        tests = sum(r.tests_sum for r in self.receivers)
        hist = sum(r.tests_hist for r in self.receivers)
        dominant = sum(r.dominant for r in self.receivers)
        counts = {}
        for r in self.receivers:
            for k, v in r.config_counts.items():
                counts[k] = counts.get(k, 0) + v
        total = time.perf_counter() - self._t_start + self._t_init
        s = self.settings
        return {
            "penumbra_version": PENUMBRA_VERSION,
            "blender_version": bpy.app.version_string,
            "scene": self.scene.name,
            "mode": self.request.mode,
            "texels": int(texels),
            "tests_per_texel_mean": tests / texels if texels else 0.0,
            "tests_per_texel_histogram": {"bin_edges": TESTS_HISTOGRAM_EDGES[:-1], "counts": hist.tolist()},
            "configuration_counts": counts,
            "dominant_configuration_texels": {name: int(dominant[code]) for code, name in CONFIG_NAMES.items()},
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
            "seconds_total": round(total, 4),
            "settings": {
                "quality": self.request.quality, "epsilon": s.epsilon, "nu": s.nu, "mu": s.mu,
                "chord_refinement": s.chord_refinement, "max_depth": s.max_depth,
                "subdivision_tolerance": s.subdivision_tolerance, "margin": self.request.margin,
                "backend": self.backend_name, "workers": self.workers,
            },
            "seed": s.seed,
            "lights": list(self.light_names),
            # How each light is integrated (an emitter whose radiance varies is named "cubature").
            "light_kinds": {l.name: lamps.light_kind(l) for l in self.lights},
            "receivers": [
                {
                    "name": r.name,
                    "resolution": [r.resolution, r.resolution],
                    "texels": r.texels,
                    "tests_per_texel_mean": r.tests_sum / r.texels if r.texels else 0.0,
                    "files": [p for (_, _, p, _) in r.outputs if p],
                }
                for r in self.receivers
            ],
            "warnings": list(self.warnings),
        }


class EmptyBaker:
    """Stands in for a band with nothing to bake (no texel, no camera hit):
    done after one step."""

    progress = 1.0

    def step(self) -> bool:
        return True


# -- pre-bake checks for the panel ----------------------------------------

_PRECHECK_OVERLAP_RES = 96  # coarse texel grid for the UV-overlap estimate
_PRECHECK_OVERLAP_MIN = 0.001  # as BakeJob: warn above 0.1 % of texels
_precheck_cache: dict = {}  # (object, UV map, grid, digest of triangles and UVs) -> overlap fraction
_PRECHECK_CACHE_SIZE = 64


def _precheck_output_folder(path: str, create: bool):
    """The output-folder problem BakeJob would raise, or None, without
    writing anything (``os.access``; BakeJob probes with a real file)."""
    import bpy

    path = os.path.abspath(bpy.path.abspath(path))
    if os.path.isdir(path):
        if not os.access(path, os.W_OK | os.X_OK):
            return f"output folder {path!r} is not writable; choose another folder"
        return None
    if os.path.exists(path):
        return f"output path {path!r} is not a folder"
    if not create:
        return f"output folder {path!r} does not exist; create it or choose another folder"
    probe = _nearest_existing(path)
    if not os.path.isdir(probe):
        return f"output path {probe!r} is not a folder (needed to create {path!r})"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"cannot create output folder {path!r}: {probe!r} is not writable"
    return None


def _has_active_modifiers(obj) -> bool:
    return any(m.show_viewport for m in getattr(obj, "modifiers", ()))


def _mesh_world_triangles(obj, polygons: bool = True):
    """World-space vertex positions (V,3), loop triangles' vertex (T,3) and
    corner (T,3) indices and polygon index (T,) of ``obj``'s own mesh data
    (read in Blender's native float32/int32, the fast ``foreach_get``)."""
    mesh = obj.data
    nv = len(mesh.vertices)
    co = np.empty(nv * 3, dtype=np.float32)
    position = mesh.attributes.get("position")
    (position.data if position is not None else mesh.vertices).foreach_get("vector" if position is not None else "co", co)
    tris = mesh.loop_triangles
    if len(tris) == 0 and len(mesh.polygons):
        mesh.calc_loop_triangles()
        tris = mesh.loop_triangles
    nt = len(tris)
    tl = np.empty(nt * 3, dtype=np.int32)
    tris.foreach_get("loops", tl)
    corner_vert = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vert)
    tv = corner_vert[tl]  # faster than loop_triangles' derived "vertices"
    tp = np.empty(nt if polygons else 0, dtype=np.int32)
    if polygons:
        mesh.loop_triangle_polygons.foreach_get("value", tp)  # every supported Blender has it
    m = np.array(obj.matrix_world, dtype=np.float64).reshape(4, 4)
    with np.errstate(invalid="ignore", over="ignore"):
        co_w = co.reshape(nv, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    return co_w, tv.reshape(nt, 3), tl.reshape(nt, 3), tp


def _cross2(a, b) -> np.ndarray:
    """z of the cross product of 2-D vectors (numpy 2 refuses 2-D np.cross)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _triangle_area2(p) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):
        return np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def _light_problems(obj, label, memo):
    """(usable, [(severity, message)]) for one light candidate, the way
    ``gather.gather_lights`` decides (zero area or emission: skipped)."""
    import math as _m

    if obj.type == "LIGHT":
        light = obj.data
        if light.type in lamps.LAMP_TYPES:  # point, spot, sun: soft lights (pipeline/lamps.py)
            if not np.all(np.isfinite(np.array(obj.matrix_world, dtype=np.float64))):
                return False, [("ERROR", f"light {label!r}: its transform has NaN or infinite values")]
            if not np.any(blender_compat.light_colour(light) * float(light.energy) > 0.0):
                return False, [("WARNING", f"light {label!r} has zero emission (power or colour is 0); it is skipped")]
            return True, []
        if light.type != "AREA":
            return False, [("WARNING", f"light {label!r}: {light.type.lower()} lights are not supported; ignored")]
        a = float(light.size)
        b = float(light.size_y) if light.shape in ("RECTANGLE", "ELLIPSE") else a
        m = np.array(obj.matrix_world, dtype=np.float64).reshape(4, 4)
        area = a * b * float(np.linalg.norm(np.cross(m[:3, 0], m[:3, 1])))
        if not (area > 0.0 and _m.isfinite(area)):
            return False, [("WARNING", f"light {label!r} has zero area (size {a:g} x {b:g} with its scale); it is skipped")]
        colour = blender_compat.light_colour(light)
        if not np.any(colour * float(light.energy) > 0.0):
            return False, [("WARNING", f"light {label!r} has zero emission (power or colour is 0); it is skipped")]
        return True, []
    if obj.type not in gather.MESH_LIKE or not obj.material_slots:
        return False, []
    def emission_of(mat):  # (RGB emission, has an emitter node), once per material and call
        key = mat.name_full if mat is not None else None
        if key not in memo:
            memo[key] = (gather.material_emission(mat), gather._has_emitter(mat))
        return memo[key]

    slots = [emission_of(s.material) for s in obj.material_slots]
    emission = [e for e, _ in slots]
    if not any(np.any(e > 0.0) for e in emission):
        if any(h for _, h in slots):
            return False, [("WARNING", f"light {label!r}: emissive material with zero strength; it is skipped")]
        return False, []
    if obj.type != "MESH" or _has_active_modifiers(obj):
        return True, []  # geometry known only after evaluation: trust it
    co_w, tv, _tl, tp = _mesh_world_triangles(obj)
    if len(tv) == 0:
        return False, [("WARNING", f"light {label!r}: emissive mesh has no faces; it is skipped")]
    mat_idx = np.empty(len(obj.data.polygons), dtype=np.int64)
    obj.data.polygons.foreach_get("material_index", mat_idx)
    emits = np.any(np.array(emission)[np.clip(mat_idx, 0, len(emission) - 1)] > 0.0, axis=1)[tp]
    area2 = _triangle_area2(co_w[tv[emits]])
    s = gather.scene_scale(co_w)
    if not np.any(area2 > 1e-12 * s * s):
        return False, [("WARNING", f"light {label!r}: its emissive faces have zero area; it is skipped")]
    return True, []


def _light_candidates(scene, view_layer):
    """(object, instancer name or None) for what the depsgraph would offer
    as lights: visible, render-enabled scene objects and the contents of
    visible collection instances (one level)."""
    for obj in scene.objects:
        if obj.hide_render or not obj.visible_get(view_layer=view_layer):
            continue
        yield obj, None
        coll = obj.instance_collection if obj.instance_type == "COLLECTION" else None
        if coll is not None:
            for sub in coll.all_objects:
                if not sub.hide_render:
                    yield sub, obj.name


_PRECHECK_OVERLAP_MAX_TRIANGLES = 200_000  # above: no estimate while drawing (BakeJob still warns)


def _receiver_geometry_problems(obj, layer, request: BakeRequest) -> list:
    """NaN, zero-area, out-of-range and overlapping-UV checks on ``obj``'s
    own mesh. The overlap estimate (the one rasterising step) is cached by a
    digest of the UVs and triangles, so moving an object does not redo it."""
    co_w, tv, tl, _tp = _mesh_world_triangles(obj, polygons=False)
    nl = len(layer.uv)
    uv = np.empty(nl * 2, dtype=np.float32)
    layer.uv.foreach_get("vector", uv)
    uv = uv.reshape(nl, 2).astype(np.float64)
    name = obj.name
    if len(tv) == 0:
        return [("ERROR", f"receiver {name!r} has no faces")]
    finite_v = np.all(np.isfinite(co_w), axis=1)
    finite_uv = np.all(np.isfinite(uv), axis=1)
    if not (finite_v.all() and finite_uv.all()):
        bad = ~(finite_v[tv].all(axis=1) & finite_uv[tl].all(axis=1))
        return [("ERROR", f"receiver {name!r}: {int(bad.sum())} of {len(bad)} triangles have NaN or infinite "
                          "positions or UVs")]
    out = []
    mask = np.zeros(len(co_w), dtype=bool)
    mask[tv] = True
    used = co_w[mask]
    s = max(float(np.linalg.norm(used.max(axis=0) - used.min(axis=0))), 1e-6)  # as gather.scene_scale
    area2 = _triangle_area2(co_w[tv])
    degenerate = ~(area2 > 1e-12 * s * s)
    if np.any(degenerate):
        out.append(("ERROR", f"receiver {name!r}: {int(degenerate.sum())} of {len(degenerate)} triangles have "
                             "zero area (merge by distance or dissolve degenerate faces)"))
    tuv = uv[tl]
    bad_uv = raster.uv_out_of_range(tuv)
    if np.any(bad_uv):
        out.append(("ERROR", f"receiver {name!r}: {int(np.count_nonzero(bad_uv))} triangles of UV map "
                             f"{layer.name!r} lie outside [0, 1]; pack the UVs into the unit square"))
        return out
    if len(tl) > _PRECHECK_OVERLAP_MAX_TRIANGLES:
        return out
    res = _PRECHECK_OVERLAP_RES
    if not request.texel_density and isinstance(request.resolution, (int, np.integer)) and request.resolution >= 1:
        res = min(res, int(request.resolution))
    key = (obj.name, layer.name, res, hash(tl.tobytes()), hash(uv.tobytes()))
    overlap = _precheck_cache.get(key)
    if overlap is None:
        overlap = raster.uv_overlap_fraction(tuv, (res, res))
        if len(_precheck_cache) >= _PRECHECK_CACHE_SIZE:
            _precheck_cache.clear()
        _precheck_cache[key] = overlap
    if overlap > _PRECHECK_OVERLAP_MIN:
        out.append(("WARNING", f"receiver {name!r}: about {overlap:.1%} of its texels are claimed by "
                               f"overlapping UVs in {layer.name!r}"))
    return out


def precheck(scene, request: BakeRequest) -> list:
    """Cheap checks for the panel, before the user clicks Bake.

    Returns [(severity, message)] with severity "ERROR" (the bake cannot run)
    or "WARNING". It reads only object and mesh data (no rasterising beyond a
    coarse UV-overlap estimate, cached), writes nothing, and so panels can
    call it while drawing. It covers every bad input ``BakeJob`` refuses:
    bad request values, an unsaved file with a relative output folder, a
    missing, non-folder or non-writable output folder, no usable light
    (zero-area and zero-emission lights are reported and skipped), non-mesh
    or missing receivers, no UV map, UVs outside [0, 1], NaN and zero-area
    triangles; warnings for hidden receivers and overlapping UVs. Receivers
    and mesh lights with active modifiers get only the checks that need no
    evaluated geometry.
    """
    import bpy

    problems = []
    try:
        validate_request(request)
    except BakeError as exc:
        problems.append(("ERROR", str(exc)))
    if request.output_dir:
        if request.output_dir.startswith("//") and not bpy.data.filepath:
            problems.append(("ERROR", f"save the .blend first: the output folder {request.output_dir!r} is relative to it"))
        else:
            msg = _precheck_output_folder(request.output_dir, request.create_output_dir)
            if msg:
                problems.append(("ERROR", msg))

    view_layer = bpy.context.view_layer if bpy.context.scene == scene and bpy.context.view_layer else scene.view_layers[0]
    include = set(request.lights) if request.lights else None
    usable, matched, light_notes, memo = 0, set(), [], {}
    for obj, parent in _light_candidates(scene, view_layer):
        if include is not None and obj.name not in include and parent not in include:
            continue
        ok, notes = _light_problems(obj, obj.name, memo)
        light_notes.extend(notes)
        if ok:
            usable += 1
            matched.update(n for n in (obj.name, parent) if n)
    problems.extend(n for n in light_notes if "not supported" not in n[1] or not usable)
    if include is not None:
        missing = [n for n in request.lights if n not in matched]
        if missing and usable:
            problems.append(("ERROR", f"no usable light named {', '.join(map(repr, missing))}"))
    if not usable:
        which = f" among {', '.join(map(repr, request.lights))}" if include is not None else ""
        problems.append(("ERROR", f"no lights{which}: add an Area light or a mesh with an emissive material "
                                  "(zero-area and zero-emission lights are skipped)"))
    elif request.mode == "shadowmask" and usable > 4:
        problems.append(("ERROR", f"a shadowmask holds at most 4 lights; {usable} found — choose up to 4"))

    if request.camera:  # the camera pass shades what the camera sees: no receivers or UVs
        if scene.camera is None:
            problems.append(("ERROR", "no active camera: set the scene's camera for the camera pass"))
        return problems
    if not request.objects:
        problems.append(("ERROR", "no receivers: select the mesh objects to bake"))
    for name in request.objects:
        obj = bpy.data.objects.get(name) if isinstance(name, str) else name
        if obj is None:
            problems.append(("ERROR", f"no object named {name!r}"))
            continue
        if obj.type != "MESH":
            problems.append(("ERROR", f"receiver {obj.name!r} is a {obj.type.lower()}, not a mesh"))
            continue
        if scene.objects.get(obj.name) is None:
            problems.append(("ERROR", f"receiver {obj.name!r} is not in scene {scene.name!r}"))
            continue
        uv_layers = obj.data.uv_layers
        if len(uv_layers) == 0:
            problems.append(("ERROR", f"receiver {obj.name!r} has no UV map; add one and unwrap it"))
            continue
        if request.uv_map and request.uv_map not in uv_layers:
            problems.append(("ERROR", f"receiver {obj.name!r} has no UV map {request.uv_map!r}"))
            continue
        if not obj.visible_get(view_layer=view_layer):
            problems.append(("WARNING", f"receiver {obj.name!r} is hidden; it will be baked anyway"))
        if _has_active_modifiers(obj):
            continue  # its triangles are known only after evaluation; BakeJob checks them
        layer = uv_layers[request.uv_map] if request.uv_map else uv_layers.get(gather.default_uv_map(obj.data))
        problems.extend(_receiver_geometry_problems(obj, layer, request))
    return problems


def create_job(context_or_scene, request: BakeRequest):
    """The job for ``request``: the camera pass (``camera_pass.CameraJob``)
    when ``request.camera`` is set, else lightmaps (``BakeJob``). Both have
    the same interface, so every way in steps either the same way."""
    if request.camera:
        from .camera_job import CameraJob

        return CameraJob(context_or_scene, request)
    return BakeJob(context_or_scene, request)
