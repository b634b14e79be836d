"""What a receiver's lightmap depends on, as one digest, so a re-bake can
skip the receivers whose digest is unchanged (``changed_only``).

A receiver's map is a function of: its evaluated geometry in world space
(positions, normals and UVs of its triangles, so modifiers and its
transform are in), the lights (shape, placement, radiance), the occluders
that can shadow it, the settings that change pixels (mode, resolution,
tolerances, seed, margin, file format, atlas placement...) and Penumbra's
version. The occluders are taken conservatively: every occluder triangle
whose bounding box meets the box around the receiver and all the lights;
a shadow ray runs from a receiver point to a light point, so it stays in
the convex hull of the two, which that box contains. Moving an object that
never enters that box (in its old or new place) leaves the digest alone.

The digests are stored in the bake's stats JSON (``receivers[].digest``
and ``objects[].digest``), next to the files they describe, and read from
there by the next bake.
"""
from __future__ import annotations

import hashlib
import json
import os

import numpy as np

# Request fields that change no pixel: where things go, how the work is cut.
NOT_IN_DIGEST = frozenset({
    "objects", "lights", "output_dir", "create_output_dir", "overwrite", "write_images", "stats_path",
    "chunk_points", "workers", "changed_only", "apply", "save_blend", "unwrap", "resolutions",
})


def _update(h, a) -> None:
    a = np.ascontiguousarray(a)
    h.update(str(a.dtype).encode())
    h.update(str(a.shape).encode())
    h.update(a.tobytes())


def settings_digest(request, version: str, resolution=None) -> str:
    """The request's pixel-changing fields (and the version) as a digest."""
    import dataclasses

    fields = {f.name: getattr(request, f.name) for f in dataclasses.fields(request) if f.name not in NOT_IN_DIGEST}
    fields["penumbra_version"] = version
    fields["resolution_of_receiver"] = resolution
    text = json.dumps(fields, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def lights_digest(lights) -> str:
    h = hashlib.sha256()
    for light in lights:
        h.update(light.name.encode())
        _update(h, np.asarray(light.vertices, dtype=np.float64))
        for f in light.faces:
            _update(h, np.asarray(f, dtype=np.int64))
        _update(h, np.asarray(light.radiance, dtype=np.float64))
        h.update(b"1" if light.one_sided else b"2")
    return h.hexdigest()


def reach_box(receiver_positions, lights):
    """(lo, hi) of the box around the receiver and every light: any shadow
    ray of the receiver lies in it."""
    pts = [np.asarray(receiver_positions, dtype=np.float64).reshape(-1, 3)]
    pts += [np.asarray(light.vertices, dtype=np.float64).reshape(-1, 3) for light in lights]
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = 1e-6 * max(float(np.linalg.norm(hi - lo)), 1e-12)
    return lo - pad, hi + pad


def occluders_in_reach(lo, hi, vertices, triangles) -> np.ndarray:
    """(T,) bool: occluder triangles whose bounding box meets [lo, hi]."""
    if len(triangles) == 0:
        return np.zeros(0, dtype=bool)
    p = np.asarray(vertices, dtype=np.float64)[np.asarray(triangles)]
    tlo, thi = p.min(axis=1), p.max(axis=1)
    return np.all(thi >= lo, axis=1) & np.all(tlo <= hi, axis=1)


def receiver_digest(rm, lights, vertices, triangles, settings: str, lights_hex: str, extra=None) -> str:
    """The digest of one receiver (a ``gather.ReceiverMesh``); ``settings``
    and ``lights_hex`` from ``settings_digest`` / ``lights_digest``;
    ``extra``: anything else its map depends on (an atlas placement)."""
    h = hashlib.sha256()
    h.update(settings.encode())
    h.update(lights_hex.encode())
    h.update(rm.uv_map.encode())
    for a in (rm.positions, rm.normals, rm.uv):
        _update(h, np.asarray(a, dtype=np.float64))
    lo, hi = reach_box(rm.positions, lights)
    near = occluders_in_reach(lo, hi, vertices, triangles)
    # The triangles themselves, in world space, in gathering order.
    _update(h, np.asarray(vertices, dtype=np.float64)[np.asarray(triangles)[near]] if len(triangles) else np.zeros(0))
    if extra is not None:
        h.update(json.dumps(extra, sort_keys=True, default=repr).encode())
    return h.hexdigest()


def previous_stats(path):
    """The stats JSON a previous bake wrote at ``path``, or None."""
    if not path or not os.path.isfile(path):
        return None
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def previous_digests(stats) -> dict:
    """{object name: {"digest", "files", "page"...}} recorded by a previous bake."""
    if not stats:
        return {}
    return {o["name"]: o for o in stats.get("objects", []) if "digest" in o}
