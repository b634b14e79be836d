"""The skeleton every bake follows, from the request to the files.

In the shape of pbrt-v4's ``ImageTileIntegrator`` or Mitsuba 3's integrator
``render``: ``Job`` owns what every bake does the same way, and a subclass
(``lightmap_job.LightmapJob``, ``camera_job.CameraJob``) supplies only its
points, how a band's results scatter into its images, and its outputs.

The stages, in order:

1. ``__init__`` validates the request (``validation.py``), gathers the
   lights, the subclass's targets and the occluders (``gather.py``), sets up
   visibility (``core/visibility/backends.make_visibility``), plans the
   worker processes, the bands and every write (``outputs.plan_outputs``), so
   all bad input is refused before any work and nothing is half written;
2. ``step()`` bakes one chunk of the current band of points
   (``core/parallel/point_baker.PointBaker`` → ``core/shade.py``, the paper's
   algorithm) and, at a band's end, scatters its results into the images;
3. ``finish()`` assembles the images, writes Image datablocks, files and
   the stats JSON.

The modal operator calls ``step()`` on a timer (``modal_driver.py``), the
headless command and the Python API in a loop: the same code, the same
pixels. ``cancel()`` at any point drops the work with nothing written.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..core.parallel.batches import BatchRouter
from ..core.parallel.point_baker import PointBaker, WorkSeen
from ..core.sources.configurations import CONFIG_MASK, CONFIG_NAMES
from ..core.visibility.backends import make_visibility
from ..core.visibility.occluder_bounds import OccluderBounds
from . import gather, lamps, outputs, validation
from .request import BakeRequest, complete
from .validation import BakeError

PENUMBRA_VERSION = "0.1.0"
IMAGE_TAG = "penumbra_bake"  # custom property marking Image datablocks Penumbra made
TESTS_HISTOGRAM_EDGES = [0, 1, 4, 8, 12, 16, 20, 26, 32, 48, 64, 96, 128, 256, 1 << 30]


@dataclass
class BakeOutcome:
    arrays: dict = field(default_factory=dict)  # name -> (h, w, C) float32, bottom-up
    stats: dict = field(default_factory=dict)
    files: list = field(default_factory=list)
    images: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


@dataclass
class Tally:
    """What the stats count over the points of one target (a receiver, the
    camera frame), band by band."""

    points: int = 0
    tests_sum: int = 0
    tests_hist: np.ndarray = field(default_factory=lambda: np.zeros(len(TESTS_HISTOGRAM_EDGES) - 1, np.int64))
    dominant: np.ndarray = field(default_factory=lambda: np.zeros(CONFIG_MASK + 1, np.int64))
    config_counts: dict = field(default_factory=dict)

    def add(self, result) -> None:
        self.points += len(result.tests)
        self.tests_sum += int(result.tests.sum())
        self.tests_hist += np.histogram(result.tests, bins=TESTS_HISTOGRAM_EDGES)[0]
        self.dominant += np.bincount(result.config & CONFIG_MASK, minlength=CONFIG_MASK + 1)[:CONFIG_MASK + 1]
        for k, v in result.config_counts.items():
            self.config_counts[k] = self.config_counts.get(k, 0) + v


class EmptyBaker:
    """Stands in for a band with nothing to bake (no texel, no camera hit):
    done after one step."""

    progress = 1.0
    all_sent = True  # nothing to send: the next band may go out

    def step(self) -> bool:
        return True


def scene_and_depsgraph(context_or_scene):
    import bpy

    scene = getattr(context_or_scene, "scene", None) or context_or_scene
    if scene is None or not isinstance(scene, bpy.types.Scene):
        scene = bpy.context.scene
    view_layer = getattr(context_or_scene, "view_layer", None) or scene.view_layers[0]
    depsgraph = scene.evaluated_depsgraph_get() if hasattr(scene, "evaluated_depsgraph_get") else None
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    return scene, view_layer, depsgraph


def row_bands(rows: int, width: int, band_points: int, first_points: int | None = None) -> list:
    """[(r0, r1)] covering ``rows`` rows of ``width`` points in bands of
    about ``band_points`` points (at least a row each); the first of about
    ``first_points`` when given."""
    step = max(1, band_points // width)
    first = step if first_points is None else max(1, min(step, first_points // width))
    cuts = [0, *range(min(first, rows), rows, step)] if rows else [0]
    return [(a, b) for a, b in zip(cuts, [*cuts[1:], rows]) if b > a]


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


class Job:
    """One bake in steps. A subclass sets ``mode_name`` and
    ``message_prefix`` and implements the hooks marked "subclass" below."""

    message_prefix = ""
    mode_name = ""  # the stats' "mode"; "" = the request's
    stats_suffix = "_stats"  # the stats file: <scene><suffix>.json in the output folder
    # Fewer points than this in a whole job bake in Blender's process:
    # starting a worker (an interpreter, numpy, the scene) costs about as
    # much as baking this many points.
    PROCESS_MIN_POINTS = 16384
    _pool = None  # the job's worker processes, started while the job is planned
    _router = None  # the bands' channels over _pool (core/parallel/batches.py)

    def __init__(self, context_or_scene, request: BakeRequest):
        t0 = time.perf_counter()
        request = complete(request)
        validation.validate_request(request)
        self.request = request
        self.settings = validation.settings_from_request(request)
        self.scene, self.view_layer, depsgraph = scene_and_depsgraph(context_or_scene)
        self.warnings: list = []
        self.cancelled = False
        self.finished = False
        self.seconds = {}
        self._check_targets()

        include = list(request.lights) if request.lights else None
        skipped: list = []
        self.emission_baked = set()
        try:
            self.lights = gather.gather_lights(depsgraph, include=include, disk_sides=request.disk_sides,
                                               warnings=skipped, emission_baked=self.emission_baked)
        except ValueError as exc:
            raise BakeError(str(exc)) from None
        self.warnings.extend(skipped)
        self.light_names = [light.name for light in self.lights]
        validation.raise_errors(validation.light_problems(
            self.light_names, include, [w for w in skipped if w.startswith("light ")], request.mode))
        self.seconds["gather_lights"] = time.perf_counter() - t0

        # Targets are read before the occluders, so a bad receiver (no UV
        # map, NaN or zero-area faces) is named as such.
        self._gather_targets(depsgraph)
        t1 = time.perf_counter()
        verts, tris = gather.gather_occluders(depsgraph)
        problem = validation.occluder_problem(verts)
        if problem:
            raise BakeError(problem)
        self.scale = gather.scene_scale(verts) if len(verts) else 1.0
        try:
            self.visibility, notice = make_visibility(verts, tris, backend=request.backend,
                                                      segment_epsilon=self.settings.segment_epsilon)
        except RuntimeError as exc:
            raise BakeError(str(exc)) from None
        if notice:
            self.warnings.append(notice)
        self.backend_name = type(self.visibility).__name__
        self._check_scene(verts, tris)
        # Boxes around the occluders: points whose light frusta miss them all
        # are fully lit without a single ray (exact), and C000 blind spots show.
        self.occluder_bounds = (OccluderBounds(verts, tris, segment_epsilon=self.settings.segment_epsilon)
                                if len(tris) else None)
        self.seconds["gather_occluders"] = time.perf_counter() - t1

        self.output_dir = validation.resolve_output_dir(request.output_dir) or None
        if self.output_dir:
            validation.check_output_folder(self.output_dir, create=request.create_output_dir)
        self._plan_workers(self._point_count(), verts, tris)
        try:
            self.bands = self._plan_bands()  # [(target name, band)]
            self._plan_writes()
        except BaseException:
            self._stop_pool()  # a Dask cluster connected while planning the workers
            raise
        self.tallies: dict = {}
        self.total_steps = len(self.bands)
        self.done_steps = 0
        self._baker = None
        self._band_state = None
        self._ahead = None  # (baker, state) of the next band, sent while this one finishes
        # Each chunk is cut for the heaviest tests per point of any chunk
        # back so far (a chunk's working set grows with its tests), so a
        # heavy band after light ones cannot come in large chunks once heavy
        # work has been seen; with none seen the work is taken as heavy (the
        # smallest chunks). When results come back decides the chunks, not
        # the pixels.
        self._work = WorkSeen()
        self._t_start = time.perf_counter()
        self._t_init = self._t_start - t0

    # -- subclass: the points, their images, their outputs ----------------
    def _check_targets(self) -> None:
        """Refuse bad targets that need no evaluated scene (subclass)."""

    def _gather_targets(self, depsgraph) -> None:
        """Read what the points lie on (subclass)."""

    def _check_scene(self, vertices, triangles) -> None:
        """Refuse a scene the points cannot be made in (subclass)."""

    def _point_count(self) -> int:
        """The job's estimated total of points (subclass)."""
        raise NotImplementedError

    def _plan_bands(self) -> list:
        """[(target name, band)]: each band a slice of points bounded by
        ``self.band_points`` (subclass)."""
        raise NotImplementedError

    def _outputs(self) -> tuple[dict, list]:
        """({key: file name in the output folder}, [Blender image names])
        the job will write (subclass)."""
        raise NotImplementedError

    def _start_band(self, target: str, band):
        """(PointSet, state) for one band (subclass)."""
        raise NotImplementedError

    def _scatter(self, target: str, band, state, result) -> None:
        """Write one band's results into the images (subclass)."""
        raise NotImplementedError

    def _assemble(self) -> dict:
        """{array name: (h, w, C) float32} when every band is done (subclass)."""
        raise NotImplementedError

    def _write(self, outcome: BakeOutcome) -> None:
        """Write the Blender images and files planned in ``self.paths``
        (subclass)."""
        raise NotImplementedError

    def _stats_extra(self) -> dict:
        """Stats of this kind of job (subclass)."""
        return {}

    # -- planning ---------------------------------------------------------
    def _plan_workers(self, points: int, vertices, triangles) -> None:
        """Decide, once per job, how many worker processes bake it
        (``self.workers``; 1 = none, in this process)."""
        self.workers = worker_count(self.request, self.visibility)
        self._occluders = (vertices, triangles)
        self._use_pool = self.workers > 1 and points >= self.PROCESS_MIN_POINTS
        if self.request.dask:  # connected now: an unreachable cluster fails before any work
            from .dask_bake import connect

            self._pool = connect(self, vertices, triangles)
            self.workers, self._use_pool = self._pool.workers, True
        elif self._use_pool:
            # Started now, they load numpy and build the scene on the other
            # cores while this one plans the bands and rasterises the first.
            self._pool = self._start_pool()
        if not self._use_pool:
            self.workers = 1  # what the stats report: the processes that bake
        # Points per band: a chunk each in this process; with workers, several
        # tasks each, so a band's last task idles the others only briefly
        # and the band changes are few. On workers the job's first band is
        # a chunk per worker: they start on it while this process
        # rasterises the rest (each next band goes out before the last
        # chunks of the one before are back).
        self.band_points = self.request.chunk_points * self.workers * (
            PointBaker.TASKS_PER_WORKER if self._use_pool else 1)
        self.first_band_points = self.request.chunk_points * self.workers

    def _plan_writes(self) -> None:
        """Refuse, before any work, every write that would lose something:
        the files by ``outputs.plan_outputs`` (``self.paths``: {key: path}),
        the stats file, and Blender images Penumbra did not make."""
        import bpy

        req = self.request
        files, self.image_names = self._outputs()
        stats_name = f"{outputs.sanitize_name(self.scene.name)}{self.stats_suffix}.json"
        stats_dir = None
        if req.stats_path:
            stats_file = os.path.abspath(bpy.path.abspath(req.stats_path))
            stats_dir, stats_name = os.path.split(stats_file)
            if stats_dir != self.output_dir:
                validation.check_output_folder(stats_dir, create=req.create_output_dir)
        elif self.output_dir:
            stats_dir = self.output_dir
        groups = {}
        if self.output_dir:
            groups[self.output_dir] = dict(files)
        if stats_dir:
            groups.setdefault(stats_dir, {})["stats"] = stats_name
        self.paths = {}
        try:
            for folder, names in groups.items():
                self.paths.update(outputs.plan_outputs(folder, names, overwrite=req.overwrite,
                                                       create=req.create_output_dir))
        except (OSError, ValueError) as exc:
            raise BakeError(str(exc)) from None
        self.paths = {k: str(p) for k, p in self.paths.items()}
        self.stats_path = self.paths.pop("stats", None)
        if req.write_images and not req.overwrite:
            for name in self.image_names:
                img = bpy.data.images.get(name)
                if img is not None and not img.get(IMAGE_TAG):
                    raise BakeError(f"an image named {name!r} exists and was not made by Penumbra; "
                                    "rename it or turn on overwrite")

    # -- stepping ---------------------------------------------------------
    @property
    def current_object(self) -> str:
        if not self.bands:
            return ""
        return self.bands[min(self.done_steps, len(self.bands) - 1)][0]

    @property
    def progress(self) -> float:
        if self.total_steps == 0:
            return 1.0
        part = self._baker.progress if self._baker is not None else 0.0
        return min(1.0, (self.done_steps + part) / self.total_steps)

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

    def step(self) -> bool:
        """Bake the next chunk(s) of the current band; True once every band
        is done."""
        if self.cancelled:
            raise BakeError("the bake was cancelled")
        if self.done_steps >= self.total_steps:
            return True
        target, band = self.bands[self.done_steps]
        if self._baker is None:
            self._baker, self._band_state = self._prepare_band(self.done_steps)
        if self._baker_step(self._baker):
            baker, state = self._baker, self._band_state
            self._baker = self._band_state = None
            if not isinstance(baker, EmptyBaker):
                result = baker.result()
                self._scatter(target, band, state, result)
                self.tallies.setdefault(target, Tally()).add(result)
                self.seconds["shade"] = self.seconds.get("shade", 0.0) + result.seconds.get("shade", 0.0)
            self.done_steps += 1
            if self._ahead is not None:
                (self._baker, self._band_state), self._ahead = self._ahead, None
        elif (self._ahead is None and self._router is not None and self.done_steps + 1 < self.total_steps
              and self._baker.all_sent):
            # Every chunk of this band is out: send the next band's, so the
            # workers find them queued as this band's last chunks finish.
            self._ahead = self._prepare_band(self.done_steps + 1)
        return self.done_steps >= self.total_steps

    def _prepare_band(self, k: int):
        """(baker, state) of band k, its chunks already sent to the workers."""
        target, band = self.bands[k]
        pointset, state = self._start_band(target, band)
        baker = self._band_baker(pointset, k)
        if isinstance(baker, PointBaker) and baker.pool is not None:
            baker.send()
        return baker, state

    def _band_baker(self, pointset, k: int):
        """The baker of band k: a PointBaker on the job's worker processes
        (shared by every band and target, so each worker builds the scene
        once), or in this process; an EmptyBaker for a band with nothing in
        it (it still takes one step)."""
        if not len(pointset):
            return EmptyBaker()
        if self._pool is not None and self._router is None:
            self._router = BatchRouter(self._pool)
        return PointBaker(pointset, self.lights, self.visibility, self.settings, self.request.chunk_points,
                          occluder_bounds=self.occluder_bounds,
                          pool=None if self._router is None else self._router.channel(),
                          work=self._work, last=k == self.total_steps - 1)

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

    def _stop_pool(self, park: bool = False) -> None:
        """Stop the worker processes: killed on a cancel or an error (none is
        left running); ``park`` (a finished bake): the idle ones wait for
        the next bake (``process_pool``), which then skips their start-up."""
        if self._pool is not None:
            self._pool.close(park=park)
            self._pool = None
        self._router = None

    def cancel(self) -> None:
        """Drop the work: nothing has been written and no image was touched."""
        self.cancelled = True
        self._baker = self._band_state = self._ahead = None
        self._stop_pool()

    def run(self, report=None) -> BakeOutcome:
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

    # -- results ----------------------------------------------------------
    def finish(self) -> BakeOutcome:
        self._stop_pool(park=not self.cancelled)
        if self.cancelled:
            raise BakeError("the bake was cancelled")
        if self.done_steps < self.total_steps:
            raise BakeError("the bake is not done yet")
        t0 = time.perf_counter()
        arrays = self._assemble()
        outcome = BakeOutcome(arrays=arrays, warnings=list(self.warnings))
        self.seconds["assemble"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        if self.output_dir and not os.path.isdir(self.output_dir):
            os.makedirs(self.output_dir, exist_ok=True)  # checked creatable in __init__
        self._write(outcome)
        self.seconds["write"] = time.perf_counter() - t1
        outcome.stats = self._stats()
        if self.stats_path:
            os.makedirs(os.path.dirname(self.stats_path), exist_ok=True)  # checked in _plan_writes
            outputs.write_json(self.stats_path, outcome.stats, overwrite=self.request.overwrite)
            outcome.files.append(self.stats_path)
        self.finished = True
        return outcome

    def _store_image(self, name: str, pixels, non_color: bool):
        img = outputs.store_image_datablock(name, pixels, non_color=non_color)
        img[IMAGE_TAG] = True
        return img

    def _stats(self) -> dict:
        import bpy

        total = Tally()
        for t in self.tallies.values():
            total.points += t.points
            total.tests_sum += t.tests_sum
            total.tests_hist += t.tests_hist
            total.dominant += t.dominant
            for k, v in t.config_counts.items():
                total.config_counts[k] = total.config_counts.get(k, 0) + v
        s = self.settings
        stats = {
            "penumbra_version": PENUMBRA_VERSION,
            "blender_version": bpy.app.version_string,
            "scene": self.scene.name,
            "mode": self.mode_name or self.request.mode,
            "texels": int(total.points),
            "tests_per_texel_mean": total.tests_sum / total.points if total.points else 0.0,
            "tests_per_texel_histogram": {"bin_edges": TESTS_HISTOGRAM_EDGES[:-1], "counts": total.tests_hist.tolist()},
            "configuration_counts": dict(total.config_counts),
            "dominant_configuration_texels": {name: int(total.dominant[code]) for code, name in CONFIG_NAMES.items()},
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
            "seconds_total": round(time.perf_counter() - self._t_start + self._t_init, 4),
            "settings": {
                "quality": self.request.quality, "epsilon": s.epsilon, "nu": s.nu, "mu": s.mu,
                "chord_refinement": s.chord_refinement, "max_depth": s.max_depth,
                "subdivision_tolerance": s.subdivision_tolerance, "margin": self._margin(),
                "backend": self.backend_name, "workers": self.workers,
            },
            "seed": s.seed,
            "lights": list(self.light_names),
            # How each light is integrated (an emitter whose radiance varies is named "cubature").
            "light_kinds": {light.name: lamps.light_kind(light, light.name in self.emission_baked)
                            for light in self.lights},
            "receivers": [],
        }
        stats.update(self._stats_extra())
        stats["warnings"] = list(self.warnings)
        return stats

    def _margin(self) -> int:
        return self.request.margin

