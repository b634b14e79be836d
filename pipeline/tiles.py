"""One tile of a lightmap bake: its texel rows of every receiver, written as
a partial result that ``merge.py`` assembles into the files of a whole bake.

Tile I of N (1-based, as farms number tasks) owns rows
``floor((I-1)·h/N) <= y < floor(I·h/N)`` of each receiver of height h. The
rows are baked by the very ``BakeJob`` of a whole bake with its bands cut at
the tile's edges: rasterising a band of whole rows gives exactly the full
raster's texels for those rows (``raster.rasterize``), and chunks depend on
nothing but their own points (``core/parallel/tasks.py``), so a tile's
values are bit-identical to those rows of a whole bake. What is left for
the merge is what needs every row: the margin dilation and the files.

A partial is one ``.npz`` (numpy arrays only; readable without pickle):

- ``manifest``: a JSON string (``FORMAT``, ``tile`` [I, N], the
  ``request`` as a dict, ``scene_digest``, ``settings_digest``, the job's
  ``warnings``, ``workers``, ``backend`` and per receiver its ``name``,
  ``resolution``, ``rows`` [r0, r1], ``outputs`` (array keys), ``texels``,
  ``tests_sum``, ``config_counts`` and ``shade_seconds``);
- per receiver ``i``: ``mask_<i>`` (r1−r0, w) bool, ``hist_<i>`` and
  ``dominant_<i>`` (summable histograms), and per output ``j``
  ``image_<i>_<j>`` (r1−r0, w, C) float32 of those rows, before dilation.

``scene_digest`` hashes what decides the pixels -- occluder triangles,
lights, receiver triangles, UVs and normals -- and ``settings_digest`` the
resolved ``Settings`` and the request's values that change pixels; the
merge refuses partials whose digests differ from each other's or from the
scene it opens.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re

import numpy as np

from . import outputs
from .lightmap_job import BakeError, BakeJob, BakeOutcome, check_output_folder, resolve_output_dir
from .request import BakeRequest

FORMAT = "penumbra-partial-1"
MAX_TILES = 4096
# Request fields that decide where and how files are written or how the work
# is spread, never a pixel: partials may differ in them.
NOT_IN_DIGEST = ("output_dir", "create_output_dir", "overwrite", "write_images", "stats_path", "workers",
                 "chunk_points", "tile", "dask")
_TILE = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


def parse_tile(text) -> tuple:
    """``"I/N"`` -> (I, N) with 1 <= I <= N <= MAX_TILES; ValueError otherwise."""
    if isinstance(text, (tuple, list)) and len(text) == 2:
        text = f"{text[0]}/{text[1]}"
    m = _TILE.match(str(text))
    if not m:
        raise ValueError(f"a tile is I/N (tile I of N, for example 2/8), got {text!r}")
    i, n = int(m.group(1)), int(m.group(2))
    if not 1 <= n <= MAX_TILES:
        raise ValueError(f"the tile count N must be in 1..{MAX_TILES}, got {n}")
    if not 1 <= i <= n:
        raise ValueError(f"tile I/N needs 1 <= I <= N, got {i}/{n}")
    return i, n


def tile_rows(height: int, tile: int, count: int) -> tuple:
    """(r0, r1): the rows tile ``tile`` of ``count`` owns in a map ``height``
    rows high (possibly none when there are more tiles than rows)."""
    return (tile - 1) * height // count, tile * height // count


def partial_name(scene_name: str, tile: int, count: int) -> str:
    return f"{outputs.sanitize_name(scene_name)}_tile_{tile}_of_{count}.npz"


# -- digests ------------------------------------------------------------------

def _hash_arrays(h, *arrays) -> None:
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())


def scene_digest(job: BakeJob) -> str:
    """Hash of the gathered scene: occluders, lights and receivers."""
    h = hashlib.sha256()
    verts, tris = job._occluders
    _hash_arrays(h, np.asarray(verts, dtype=np.float64), np.asarray(tris, dtype=np.int64))
    for light in job.lights:
        h.update(repr((light.name, light.one_sided)).encode())
        _hash_arrays(h, light.vertices, light.radiance, *light.faces)
    for r in job.receivers:
        h.update(repr((r.name, r.resolution, r.mesh.uv_map)).encode())
        _hash_arrays(h, r.mesh.uv, r.mesh.positions, r.mesh.normals, r.islands)
    return h.hexdigest()


def pixel_request(request: BakeRequest) -> dict:
    """The request's fields that change pixels or files' contents."""
    return {k: v for k, v in dataclasses.asdict(request).items() if k not in NOT_IN_DIGEST}


def settings_digest(job: BakeJob) -> str:
    doc = {"settings": dataclasses.asdict(job.settings), "request": pixel_request(job.request),
           "margin": job.request.margin}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()).hexdigest()


def request_to_dict(request: BakeRequest) -> dict:
    d = dataclasses.asdict(request)
    return {k: v for k, v in d.items() if k in {f.name for f in dataclasses.fields(BakeRequest)}}


# -- the tile job -------------------------------------------------------------

class TileJob:
    """A ``BakeJob`` restricted to one tile's rows, finishing with a partial
    file instead of maps (same interface: ``step``, ``finish``, ``cancel``,
    ``progress``, ``message``, ``run``). ``request.output_dir`` is the
    folder the partial goes to; every check runs before any work."""

    def __init__(self, context_or_scene, request: BakeRequest, tile):
        try:
            self.tile, self.count = parse_tile(tile)
        except ValueError as exc:
            raise BakeError(str(exc)) from None
        if request.camera:
            raise BakeError("--tile splits lightmap bakes; the camera pass bakes on one machine (leave out --tile)")
        if not request.output_dir:
            raise BakeError("a tile bake needs an output folder for its partial result")
        self.request = request
        output_dir = resolve_output_dir(request.output_dir)
        check_output_folder(output_dir, create=request.create_output_dir)
        # The inner job plans no file of its own: the maps are the merge's.
        inner = dataclasses.replace(request, output_dir="", stats_path="", write_images=False)
        if hasattr(inner, "tile"):
            inner = dataclasses.replace(inner, tile=None)
        self.job = BakeJob(context_or_scene, inner)
        self.path = os.path.join(output_dir, partial_name(self.job.scene.name, self.tile, self.count))
        if not request.overwrite and os.path.lexists(self.path):
            raise BakeError(f"{self.path} already exists; turn on overwrite to replace it")
        self.output_dir = output_dir
        self.rows = []
        for r in self.job.receivers:
            a, b = tile_rows(r.resolution, self.tile, self.count)
            self.rows.append((a, b))
            r.bands = [(max(r0, a), min(r1, b)) for r0, r1 in r.bands if r0 < b and r1 > a]
        self.job.total_steps = sum(len(r.bands) for r in self.job.receivers)
        self.finished = False

    # the job's interface, delegated
    @property
    def cancelled(self):
        return self.job.cancelled

    @property
    def progress(self):
        return self.job.progress

    @property
    def eta_seconds(self):
        return self.job.eta_seconds

    @property
    def current_object(self):
        return self.job.current_object

    @property
    def message(self):
        return f"tile {self.tile}/{self.count}: {self.job.message}"

    @property
    def warnings(self):
        return self.job.warnings

    def step(self) -> bool:
        return self.job.step()

    def cancel(self) -> None:
        self.job.cancel()

    def run(self, report=None) -> BakeOutcome:
        try:
            while not self.step():
                if report:
                    report(self)
            return self.finish()
        except BaseException:
            if not self.finished:
                self.cancel()
            raise

    def finish(self) -> BakeOutcome:
        job = self.job
        job._stop_pool()
        if job.cancelled:
            raise BakeError("the bake was cancelled")
        if job.done_steps < job.total_steps:
            raise BakeError("the bake is not done yet")
        arrays, receivers = {}, []
        fill = 0.0 if self.request.mode == "irradiance" else 1.0
        for i, (r, (a, b)) in enumerate(zip(job.receivers, self.rows)):
            w = r.resolution
            mask = r.mask[a:b] if r.mask is not None else np.zeros((b - a, w), dtype=bool)
            arrays[f"mask_{i}"] = np.ascontiguousarray(mask)
            arrays[f"hist_{i}"] = (r.tests_hist if r.tests_hist is not None
                                   else np.zeros(len(_hist_edges()) - 1, dtype=np.int64))
            arrays[f"dominant_{i}"] = r.dominant if r.dominant is not None else np.zeros(8, dtype=np.int64)
            for j, (key, chans, _, _) in enumerate(r.outputs):
                img = (r.images[key][a:b] if key in r.images
                       else np.full((b - a, w, len(chans)), fill, dtype=np.float32))
                arrays[f"image_{i}_{j}"] = np.ascontiguousarray(img, dtype=np.float32)
            receivers.append({"name": r.name, "resolution": r.resolution, "rows": [a, b],
                              "outputs": [key for key, _, _, _ in r.outputs], "texels": r.texels,
                              "tests_sum": r.tests_sum, "config_counts": r.config_counts,
                              "shade_seconds": r.shade_seconds})
        manifest = {"format": FORMAT, "tile": [self.tile, self.count], "request": request_to_dict(self.request),
                    "scene": job.scene.name, "scene_digest": scene_digest(job), "settings_digest": settings_digest(job),
                    "warnings": list(job.warnings), "workers": job.workers, "backend": job.backend_name,
                    "receivers": receivers}
        write_partial(self.path, manifest, arrays, overwrite=self.request.overwrite)
        self.finished = True
        job.finished = True
        return BakeOutcome(stats=manifest, files=[self.path], warnings=list(job.warnings))


def _hist_edges():
    from .lightmap_job import TESTS_HISTOGRAM_EDGES

    return TESTS_HISTOGRAM_EDGES


# -- the partial file ---------------------------------------------------------

def write_partial(path: str, manifest: dict, arrays: dict, overwrite: bool = False) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)  # checked creatable before the bake
    text = json.dumps(manifest, default=outputs._json_default, allow_nan=False)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, manifest=np.array(text), **arrays)

    try:
        outputs._atomic_write(path, overwrite, write)
    except (OSError, ValueError) as exc:
        raise BakeError(f"cannot write the partial result {path}: {exc}") from None


def read_manifest(path: str) -> dict:
    """The manifest of a partial; BakeError naming the file when it is not one."""
    try:
        with np.load(path, allow_pickle=False) as z:
            manifest = json.loads(str(z["manifest"]))
    except FileNotFoundError:
        raise BakeError(f"no partial result {path}") from None
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
        raise BakeError(f"{path} is not a Penumbra partial result ({type(exc).__name__}: {exc})") from None
    if manifest.get("format") != FORMAT:
        raise BakeError(f"{path} is a partial result of format {manifest.get('format')!r}; "
                        f"this Penumbra reads {FORMAT!r} (bake the tiles and merge with one version)")
    return manifest


def read_arrays(path: str) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files if k != "manifest"}
