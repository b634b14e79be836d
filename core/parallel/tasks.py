"""A chunk of shading points as a self-contained task: plain data in, plain arrays out.

A chunk's result depends only on the scene and its own points (chunks are
cut at row starts, every random draw is keyed by the point's query id), so
any process -- this one, a worker of ``process_pool``, or a cluster node
later -- can bake it. Everything crossing a process boundary is plain data
(numpy arrays, ints, floats, strings, lists, dicts) so it pickles without
importing anything of the add-on: under Blender the package is
``bl_ext.<repo>.penumbra``, a name a child process cannot import.

- The *scene payload* (``scene_payload``), sent once per process and bake: occluder
  ``vertices`` (V, 3) and ``triangles`` (T, 3), ``lights`` (a list of
  ``light_to_dict``), ``settings`` (``Settings`` fields), ``backend``
  ("embree"), ``segment_epsilon`` and ``bounds`` (None, or the
  ``segment_epsilon`` of the ``OccluderBounds`` to build), plus a ``key``
  naming it for the per-process cache.
- A *task* (``make_task``): ``index`` (the chunk's place in its point set),
  ``points``, ``normals``, ``query_ids`` and ``prev`` (local: −1 at a row
  start, else an index inside the chunk).
- A *result* (``shade_chunk``): ``index``, ``unshadowed`` and ``shadowed``
  (L, m, 3), ``tests`` (m,), ``config`` (m,) uint8, ``config_counts`` and
  ``seconds``.

``shade_chunk`` is the one shading code path: ``bake.PointBaker`` calls it
in-process, ``run_task`` calls it in a worker.
"""
from __future__ import annotations

import dataclasses
import time
import uuid

import numpy as np

from ..light import PolygonLight
from ..settings import Settings
from ..shade import shade_light, unshadowed_light
from ..soft_lights import SphereLight, SpotCone, SunLight
from ..sources.configurations import dominant_config

# Backends a bpy-free process can build (mathutils' BVHTree needs Blender).
PROCESS_BACKENDS = ("embree",)


def light_to_dict(light) -> dict:
    """A light as its constructor's arguments (numpy arrays, a tuple of
    them, str, bool, a nested dataclass as a dict) plus its kind: every
    field, so a field added later travels too."""
    d = {f.name: getattr(light, f.name) for f in dataclasses.fields(light) if f.init}
    if getattr(light, "spot", None) is not None:
        d["spot"] = dataclasses.asdict(light.spot)
    d["kind"] = type(light).__name__
    return d


def light_from_dict(d: dict):
    d = dict(d)
    kind = {c.__name__: c for c in (PolygonLight, SphereLight, SunLight)}[d.pop("kind", "PolygonLight")]
    if d.get("spot") is not None:
        d["spot"] = SpotCone(**d["spot"])
    return kind(**d)


def settings_to_dict(settings: Settings) -> dict:
    return dataclasses.asdict(settings)


def scene_payload(vertices, triangles, lights, settings: Settings, backend: str = "embree",
                  segment_epsilon: float | None = None, bounds: dict | None = None) -> dict:
    """What every process needs to bake any chunk of this scene.
    ``segment_epsilon``: the backend's trim (default: the settings');
    ``bounds``: ``OccluderBounds.params`` of the bounds to rebuild, None
    for none."""
    if backend not in PROCESS_BACKENDS:
        raise ValueError(f"worker processes need a backend they can build without Blender "
                         f"({', '.join(PROCESS_BACKENDS)}), got {backend!r}")
    eps = settings.segment_epsilon if segment_epsilon is None else float(segment_epsilon)
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    return {"key": uuid.uuid4().hex, "vertices": np.asarray(vertices, dtype=np.float64).reshape(-1, 3),
            "triangles": tris, "lights": [light_to_dict(l) for l in lights],
            "settings": settings_to_dict(settings), "backend": backend, "segment_epsilon": eps,
            "bounds": None if bounds is None or not len(tris) else dict(bounds)}


def make_task(index: int, points, normals, query_ids, prev) -> dict:
    """The task of one chunk; ``prev`` is the chunk-local predecessor (−1 at
    a row start, which every chunk begins with)."""
    return {"index": int(index), "points": points, "normals": normals, "query_ids": query_ids, "prev": prev}


def shade_chunk(task: dict, lights, visibility, settings: Settings, occluder_bounds=None) -> dict:
    """Bake one chunk against every light (the result dict of the module
    docstring); the same function whichever process runs it."""
    t0 = time.perf_counter()
    pts, nrm, qid, local_prev = task["points"], task["normals"], task["query_ids"], task["prev"]
    m, nl = len(pts), len(lights)
    unsh = np.zeros((nl, m, 3))
    shad = np.zeros((nl, m, 3))
    tests = np.zeros(m, dtype=np.int64)
    counts = {}
    # Many lights: a light whose unshadowed contribution at a point is below
    # light_threshold x the point's strongest light is not shaded there; it
    # counts as unshadowed (error <= the threshold times the strongest
    # light) and costs no test.
    keep = np.ones((nl, m), dtype=bool)
    if settings.light_threshold > 0.0 and nl > 1:
        un = np.stack([unshadowed_light(pts, nrm, light) for light in lights])  # (L, m, 3)
        w = un.mean(axis=2)
        keep = w >= settings.light_threshold * w.max(axis=0)[None, :]
    codes = []
    for li, light in enumerate(lights):
        sel = np.flatnonzero(keep[li])
        code = np.zeros(m, dtype=np.uint8)
        if sel.size < m:
            unsh[li] = un[li]
            shad[li] = un[li]
            counts["light_skipped"] = counts.get("light_skipped", 0) + int(m - sel.size)
        if sel.size:
            if sel.size < m:  # restrict the rows' sweep order to the shaded points
                pos = np.full(m, -1, dtype=np.int64)
                pos[sel] = np.arange(sel.size)
                sub_prev = np.where(local_prev[sel] >= 0, pos[np.maximum(local_prev[sel], 0)], -1)
            else:
                sub_prev = local_prev
            lr = shade_light(pts[sel], nrm[sel], light, visibility, settings, qid[sel], sub_prev,
                             occluder_bounds=occluder_bounds)
            unsh[li, sel] = lr.unshadowed
            shad[li, sel] = lr.shadowed
            tests[sel] += lr.tests
            code[sel] = lr.config
            for k, v in lr.config_counts.items():
                counts[k] = counts.get(k, 0) + int(v)
        codes.append(code)
    config = dominant_config(np.stack(codes, axis=1)) if m else np.zeros(0, dtype=np.uint8)
    return {"index": int(task["index"]), "unshadowed": unsh, "shadowed": shad, "tests": tests,
            "config": config, "config_counts": counts, "seconds": time.perf_counter() - t0}


_scenes: dict = {}  # payload key -> (lights, visibility, settings, bounds): built once per process


def prepare(scene_payload: dict):
    """(lights, visibility, settings, occluder bounds) of a payload, built
    on first use and cached in this process (a worker bakes many chunks)."""
    key = scene_payload["key"]
    if key not in _scenes:
        from ..visibility.backends import make_visibility
        from ..visibility.occluder_bounds import OccluderBounds

        p = scene_payload
        vis, _ = make_visibility(p["vertices"], p["triangles"], backend=p["backend"],
                                 segment_epsilon=p["segment_epsilon"])
        b = p["bounds"]
        bounds = None if b is None else OccluderBounds(p["vertices"], p["triangles"], **b)
        _scenes.clear()  # one scene at a time: a worker serves one job
        _scenes[key] = ([light_from_dict(d) for d in p["lights"]], vis, Settings(**p["settings"]), bounds)
    return _scenes[key]


def release() -> None:
    """Forget the cached scene (a worker parked between bakes holds none)."""
    _scenes.clear()


def run_task(scene_payload: dict, task: dict) -> dict:
    """Bake one task of a scene: a pure function of its arguments."""
    lights, vis, settings, bounds = prepare(scene_payload)
    return shade_chunk(task, lights, vis, settings, bounds)
