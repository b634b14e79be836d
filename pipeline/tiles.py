"""One tile of a lightmap bake: its texel rows of every receiver, written as
a partial result that ``merge.py`` assembles into the files of a whole bake.

Tile I of N (1-based, as farms number tasks) owns rows
``floor((I-1)·h/N) <= y < floor(I·h/N)`` of each receiver of height h. The
rows are baked by the very ``LightmapJob`` of a whole bake with its bands
cut at the tile's edges: rasterising a band of whole rows gives exactly the full
raster's texels for those rows (``raster.rasterize``), and chunks depend on
nothing but their own points (``core/parallel/tasks.py``), so a tile's
values are bit-identical to those rows of a whole bake. What is left for
the merge is what needs every row: the margin dilation and the files.

A partial is one ``.npz`` (numpy arrays only; readable without pickle):

- ``manifest``: a JSON string (``FORMAT``, ``tile`` [I, N], the
  ``request`` as a dict, ``scene_digest``, ``settings_digest``, the job's
  ``warnings``, ``workers``, ``backend``, ``shade_seconds`` and per
  receiver its ``name``, ``resolution``, ``rows`` [r0, r1], ``outputs``
  (array keys) and its tally's ``points``, ``tests_sum`` and
  ``config_counts``);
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
import time

import numpy as np

from . import outputs
from .job import BakeOutcome, Tally
from .lightmap_job import LightmapJob
from .request import BakeRequest
from .validation import BakeError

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


def scene_digest(job: LightmapJob) -> str:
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


def settings_digest(job: LightmapJob) -> str:
    doc = {"settings": dataclasses.asdict(job.settings), "request": pixel_request(job.request)}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()).hexdigest()


def request_to_dict(request: BakeRequest) -> dict:
    d = dataclasses.asdict(request)
    return {k: v for k, v in d.items() if k in {f.name for f in dataclasses.fields(BakeRequest)}}


# -- the tile job -------------------------------------------------------------

class TileJob(LightmapJob):
    """A lightmap job restricted to one tile's rows (``request.tile``),
    finishing with a partial file in ``request.output_dir`` instead of maps;
    every check, the partial's path included, runs before any work."""

    def __init__(self, context_or_scene, request: BakeRequest):
        try:
            self.tile, self.count = parse_tile(request.tile)
        except ValueError as exc:
            raise BakeError(str(exc)) from None
        if request.camera:
            raise BakeError("--tile splits lightmap bakes; the camera pass bakes on one machine (leave out --tile)")
        if not request.output_dir:
            raise BakeError("a tile bake needs an output folder for its partial result")
        super().__init__(context_or_scene, request)

    def _plan_bands(self) -> list:
        """The whole bake's bands, cut to this tile's rows of each receiver."""
        bands = super()._plan_bands()
        self.rows = {r.name: tile_rows(r.resolution, self.tile, self.count) for r in self.receivers}
        cut = []
        for name, (r0, r1) in bands:
            a, b = self.rows[name]
            if r0 < b and r1 > a:
                cut.append((name, (max(r0, a), min(r1, b))))
        return cut

    def _plan_writes(self) -> None:
        """The partial result is the only file (no maps, stats or images)."""
        req = self.request
        self.image_names, self.stats_path = [], None
        try:
            name = partial_name(self.scene.name, self.tile, self.count)
            plan = outputs.plan_outputs(self.output_dir, {"partial": name}, overwrite=req.overwrite,
                                        create=req.create_output_dir)
        except (OSError, ValueError) as exc:
            raise BakeError(str(exc)) from None
        self.paths = {}
        self.partial_path = str(plan["partial"])

    @property
    def message(self) -> str:
        return f"tile {self.tile}/{self.count}: {super().message}"

    def finish(self) -> BakeOutcome:
        self._stop_pool(park=not self.cancelled)
        if self.cancelled:
            raise BakeError("the bake was cancelled")
        if self.done_steps < self.total_steps:
            raise BakeError("the bake is not done yet")
        arrays, receivers = {}, []
        for i, r in enumerate(self.receivers):
            a, b = self.rows[r.name]
            if r.mask is None:  # no band of this tile touched it
                self._allocate(r)
            tally = self.tallies.get(r.name, Tally())
            arrays[f"mask_{i}"] = np.ascontiguousarray(r.mask[a:b])
            arrays[f"hist_{i}"] = tally.tests_hist
            arrays[f"dominant_{i}"] = tally.dominant
            for j, (key, _, _, _) in enumerate(r.outputs):
                arrays[f"image_{i}_{j}"] = np.ascontiguousarray(r.images[key][a:b], dtype=np.float32)
            receivers.append({"name": r.name, "resolution": r.resolution, "rows": [a, b],
                              "outputs": [key for key, _, _, _ in r.outputs], "points": tally.points,
                              "tests_sum": tally.tests_sum, "config_counts": tally.config_counts})
        manifest = {"format": FORMAT, "tile": [self.tile, self.count], "request": request_to_dict(self.request),
                    "scene": self.scene.name, "scene_digest": scene_digest(self),
                    "settings_digest": settings_digest(self), "warnings": list(self.warnings),
                    "workers": self.workers, "backend": self.backend_name,
                    "shade_seconds": self.seconds.get("shade", 0.0), "receivers": receivers}
        write_partial(self.partial_path, manifest, arrays, overwrite=self.request.overwrite)
        self.finished = True
        summary = {**manifest, "texels": sum(r["points"] for r in receivers),
                   "seconds_total": time.perf_counter() - self._t_start + self._t_init}
        return BakeOutcome(stats=summary, files=[self.partial_path], warnings=list(self.warnings))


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
