"""Assemble the partial results of tile bakes (``tiles.py``) into the files
of a whole bake.

``MergeJob`` is the ``LightmapJob`` of the request the tiles were baked
with, on the same scene (so every output path, overwrite and folder check
of a one-machine bake runs before anything is written); its steps fill
each receiver's rows from the partials in tile order -- texels, masks and
tallies, exactly what the job would hold after baking every band itself --
and its ``finish`` is the job's own: the same margin dilation, the same
writers of ``outputs.py``, the same stats. So a merged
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

from .job import BakeOutcome, Tally
from .lightmap_job import LightmapJob
from .request import BakeRequest
from .tiles import partial_name, pixel_request, read_arrays, read_manifest, scene_digest, settings_digest, tile_rows
from .validation import BakeError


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


class MergeJob(LightmapJob):
    """Partials -> the maps, stats and images of a whole bake (the module
    docstring); each step reads one partial."""

    def __init__(self, context_or_scene, paths, output_dir: str | None = None, overwrite: bool | None = None,
                 stats_path: str | None = None):
        manifests = [(p, read_manifest(p)) for p in paths]
        check_partials(manifests)
        manifests.sort(key=lambda pm: pm[1]["tile"][0])
        self.partials = [p for p, _ in manifests]
        self.manifests = [m for _, m in manifests]
        m0 = self.manifests[0]
        fields = {f.name for f in dataclasses.fields(BakeRequest)}
        req = {k: v for k, v in m0["request"].items() if k in fields}
        changes = {"output_dir": output_dir, "overwrite": overwrite, "stats_path": stats_path}
        req.update({k: v for k, v in changes.items() if v is not None})
        req.update(tile="", dask="")  # the merge bakes nothing
        super().__init__(context_or_scene, BakeRequest(**req))  # every check of a whole bake, nothing written
        if settings_digest(self) != m0["settings_digest"]:
            raise BakeError("the partials were baked with other settings than this merge resolves "
                            "(a preset or default changed between versions?); re-bake the tiles")
        if scene_digest(self) != m0["scene_digest"]:
            raise BakeError("the scene in this file differs from the one the tiles were baked from "
                            "(occluders, lights or receivers changed); re-bake the tiles")
        self.total_steps = len(self.partials)

    @property
    def current_object(self) -> str:
        return f"tile {min(self.done_steps + 1, self.total_steps)}/{self.total_steps}"

    @property
    def message(self) -> str:
        return f"merging {self.current_object} {self.progress:.0%}"

    def step(self) -> bool:
        """Read the next partial into the receivers' rows and tallies."""
        if self.cancelled:
            raise BakeError("the merge was cancelled")
        if self.done_steps >= self.total_steps:
            return True
        path, m = self.partials[self.done_steps], self.manifests[self.done_steps]
        try:
            arrays = read_arrays(path)
        except (OSError, ValueError, KeyError) as exc:
            raise BakeError(f"cannot read {path}: {exc}") from None
        tile, count = m["tile"]
        for i, (r, rec) in enumerate(zip(self.receivers, m["receivers"])):
            a, b = tile_rows(r.resolution, tile, count)
            keys = [key for key, _, _, _ in r.outputs]
            if rec["name"] != r.name or rec["resolution"] != r.resolution or rec["rows"] != [a, b] \
                    or rec["outputs"] != keys:
                raise BakeError(f"{path} holds receiver {rec['name']!r} at {rec['resolution']}² rows {rec['rows']}, "
                                f"the scene {r.name!r} at {r.resolution}² rows {[a, b]}; re-bake the tiles")
            if r.mask is None:
                self._allocate(r)
            r.mask[a:b] = arrays[f"mask_{i}"]
            for j, key in enumerate(keys):
                r.images[key][a:b] = arrays[f"image_{i}_{j}"]
            if rec["points"]:  # as a whole bake: a tally once a band had points
                t = self.tallies.setdefault(r.name, Tally())
                t.points += int(rec["points"])
                t.tests_sum += int(rec["tests_sum"])
                t.tests_hist += arrays[f"hist_{i}"]
                t.dominant += arrays[f"dominant_{i}"]
                for k, v in rec["config_counts"].items():
                    t.config_counts[k] = t.config_counts.get(k, 0) + v
        self.seconds["shade"] = self.seconds.get("shade", 0.0) + float(m.get("shade_seconds", 0.0))
        self.done_steps += 1
        return self.done_steps >= self.total_steps

    def finish(self) -> BakeOutcome:
        """The whole bake's ``finish``: dilation, files, images, stats."""
        if self.done_steps >= self.total_steps:
            # What baked the tiles, not this merge (which bakes nothing).
            self.workers = max(int(m.get("workers", 1)) for m in self.manifests)
            for m in self.manifests:
                self.warnings.extend(w for w in m.get("warnings", []) if w not in self.warnings)
        return super().finish()
