"""Assemble the partial results of tile bakes (``tiles.py``) into the files
of a whole bake.

``MergeJob`` opens the same scene, builds the same ``BakeJob`` from the
request the tiles were baked with (so every output path, overwrite and
folder check of a one-machine bake runs, before anything is written), fills
each receiver's rows from the partials in tile order -- texels, masks,
histograms and counters, exactly what the job would hold after baking every
band itself -- and then calls that job's own ``finish``: the same margin
dilation, the same writers of ``outputs.py``, the same stats. So a merged
bake's files are byte-identical to a one-machine bake's (the stats differ
only in the timings).

Partials that do not belong together are refused, naming the file: another
split (N), a tile missing or given twice, other settings or seed, another
scene, or a scene that changed since the tiles were baked.
"""
from __future__ import annotations

import collections
import dataclasses
import glob
import os

import numpy as np

from .lightmap_job import BakeError, BakeJob, BakeOutcome
from .request import BakeRequest
from .tiles import (pixel_request, read_arrays, read_manifest, scene_digest, settings_digest, tile_rows,
                    partial_name)


def find_partials(folder: str, scene_name: str) -> list:
    """The partial files of ``scene_name`` in ``folder``, in tile order."""
    pattern = partial_name(scene_name, 0, 0).replace("_tile_0_of_0.npz", "_tile_*_of_*.npz")
    return sorted(glob.glob(os.path.join(glob.escape(folder), pattern)))


def _fields_differing(a: dict, b: dict) -> list:
    pa, pb = a["request"], b["request"]
    keys = [k for k in pixel_request(BakeRequest()) if pa.get(k) != pb.get(k)]
    return [f"{k} {pb.get(k)!r} (not {pa.get(k)!r})" for k in keys]


def check_partials(manifests: list) -> None:
    """BakeError unless ``[(path, manifest)]`` are the N tiles of one bake,
    each once."""
    if not manifests:
        raise BakeError("no partial results to merge: bake the tiles first (penumbra bake ... --tile I/N)")
    p0, m0 = manifests[0]
    n = m0["tile"][1]
    for p, m in manifests[1:]:
        if m["tile"][1] != n:
            raise BakeError(f"{p} is tile {m['tile'][0]}/{m['tile'][1]} but {p0} is tile {m0['tile'][0]}/{n}: "
                            "they come from different splits; merge the tiles of one split")
        if m["settings_digest"] != m0["settings_digest"]:
            diff = _fields_differing(m0, m)
            what = ", ".join(diff) if diff else "other settings"
            raise BakeError(f"{p} was baked with {what} than {p0}; bake every tile with the same settings and seed")
        if m["scene_digest"] != m0["scene_digest"]:
            raise BakeError(f"{p} was baked from another scene than {p0} (occluders, lights or receivers differ); "
                            "bake every tile from the same .blend")
    seen = collections.defaultdict(list)
    for p, m in manifests:
        seen[m["tile"][0]].append(p)
    twice = {i: ps for i, ps in seen.items() if len(ps) > 1}
    if twice:
        i, ps = min(twice.items())
        raise BakeError(f"tile {i}/{n} is given {len(ps)} times ({', '.join(ps)}); give each tile once")
    missing = [i for i in range(1, n + 1) if i not in seen]
    if missing:
        shown = ", ".join(f"{i}/{n}" for i in missing[:8]) + (" ..." if len(missing) > 8 else "")
        raise BakeError(f"{len(missing)} of {n} tiles missing ({shown}); bake them before merging")


class MergeJob:
    """Partials -> the maps, stats and images of a whole bake (the module
    docstring); the job interface (``step`` reads one partial)."""

    def __init__(self, context_or_scene, paths, output_dir: str | None = None, overwrite: bool | None = None,
                 stats_path: str | None = None):
        manifests = [(p, read_manifest(p)) for p in paths]
        check_partials(manifests)
        manifests.sort(key=lambda pm: pm[1]["tile"][0])
        self.paths = [p for p, _ in manifests]
        self.manifests = [m for _, m in manifests]
        m0 = self.manifests[0]
        fields = {f.name for f in dataclasses.fields(BakeRequest)}
        req = {k: v for k, v in m0["request"].items() if k in fields}
        if isinstance(req.get("tile"), list):
            req["tile"] = None
        changes = {"output_dir": output_dir, "overwrite": overwrite, "stats_path": stats_path}
        req.update({k: v for k, v in changes.items() if v is not None})
        if "tile" in fields:
            req["tile"] = None
        self.request = BakeRequest(**req)
        self.job = BakeJob(context_or_scene, self.request)  # every check of a whole bake, nothing written yet
        job = self.job
        if settings_digest(job) != m0["settings_digest"]:
            raise BakeError(f"the partials were baked with other settings than this merge resolves "
                            f"(a preset or default changed between versions?); re-bake the tiles")
        if scene_digest(job) != m0["scene_digest"]:
            raise BakeError(f"the scene in this file differs from the one the tiles were baked from "
                            f"(occluders, lights or receivers changed); re-bake the tiles")
        self.finished = False
        self.cancelled = False
        self.next = 0

    @property
    def total_steps(self):
        return len(self.paths)

    @property
    def progress(self) -> float:
        return self.next / len(self.paths)

    @property
    def eta_seconds(self):
        return None

    @property
    def current_object(self) -> str:
        return f"merging tile {min(self.next + 1, len(self.paths))}/{len(self.paths)}"

    @property
    def message(self) -> str:
        return f"{self.current_object} {self.progress:.0%}"

    @property
    def warnings(self):
        return self.job.warnings

    def step(self) -> bool:
        """Read the next partial into the receivers' rows."""
        if self.cancelled:
            raise BakeError("the merge was cancelled")
        if self.next >= len(self.paths):
            return True
        path, m = self.paths[self.next], self.manifests[self.next]
        try:
            arrays = read_arrays(path)
        except (OSError, ValueError) as exc:
            raise BakeError(f"cannot read {path}: {exc}") from None
        fill = 0.0 if self.request.mode == "irradiance" else 1.0
        tile, count = m["tile"]
        for i, (r, rec) in enumerate(zip(self.job.receivers, m["receivers"])):
            a, b = tile_rows(r.resolution, tile, count)
            keys = [key for key, _, _, _ in r.outputs]
            if rec["name"] != r.name or rec["resolution"] != r.resolution or rec["rows"] != [a, b] \
                    or rec["outputs"] != keys:
                raise BakeError(f"{path} holds receiver {rec['name']!r} at {rec['resolution']}² rows {rec['rows']}, "
                                f"the scene {r.name!r} at {r.resolution}² rows {[a, b]}; re-bake the tiles")
            if r.mask is None:  # as BakeJob's first band: untouched texels keep the fill value
                r.mask = np.zeros((r.resolution, r.resolution), dtype=bool)
                r.tests_hist = np.zeros_like(arrays[f"hist_{i}"])
                r.dominant = np.zeros(8, dtype=np.int64)
                for key, chans, _, _ in r.outputs:
                    r.images[key] = np.full((r.resolution, r.resolution, len(chans)), fill, dtype=np.float32)
            r.mask[a:b] = arrays[f"mask_{i}"]
            for j, key in enumerate(keys):
                r.images[key][a:b] = arrays[f"image_{i}_{j}"]
            r.texels += int(rec["texels"])
            r.tests_sum += int(rec["tests_sum"])
            r.tests_hist += arrays[f"hist_{i}"]
            r.dominant += arrays[f"dominant_{i}"]
            for k, v in rec["config_counts"].items():
                r.config_counts[k] = r.config_counts.get(k, 0) + v
            r.shade_seconds += float(rec["shade_seconds"])
        self.next += 1
        return self.next >= len(self.paths)

    def cancel(self) -> None:
        self.cancelled = True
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
        """The whole bake's ``finish``: dilation, files, images, stats."""
        if self.cancelled:
            raise BakeError("the merge was cancelled")
        if self.next < len(self.paths):
            raise BakeError("the merge is not done yet")
        job = self.job
        for r in job.receivers:
            r.next_band, r.baker = len(r.bands), None
        job.done_steps = job.total_steps
        # What baked the tiles, not this merge (which bakes nothing).
        job.workers = max(int(m.get("workers", 1)) for m in self.manifests)
        for m in self.manifests:
            job.warnings.extend(w for w in m.get("warnings", []) if w not in job.warnings)
        outcome = job.finish()
        self.finished = True
        return outcome
