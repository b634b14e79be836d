"""What a receiver's lightmap depends on, as one digest, so a re-bake can
skip the receivers whose digest is unchanged (``changed_only``).

A receiver's map is a function of: its evaluated geometry in world space
(positions, normals and UVs of its triangles, so modifiers and its
transform are in), the lights (shape, placement, radiance), the occluders
that can shadow it, the settings that change pixels (mode, resolution,
tolerances, seed, margin, file format, atlas placement...) and Penumbra's
version. The occluders are taken conservatively: a shadow ray runs from a
receiver point to a point of one light, so it stays in the convex hull of
the receiver and that light; that hull lies inside the 26-sided polytope
(k-DOP) bounding both along 13 directions (the axes, the face and the body
diagonals), and a triangle whose extent along one of those directions
misses the polytope's cannot meet the hull. Every occluder triangle not
ruled out so, for some light, is in the digest. Moving an object that is
ruled out in its old and its new place leaves the digest alone.

The digests are stored in the bake's stats JSON (``objects[].digest`` and
``objects[].occluders_digest``), next to the files they describe, and the
occluder triangles in ``<scene>_occluders.npz``; the next bake reads both.
A receiver whose own digest is unchanged but whose occluders changed
re-bakes only the texels whose light frusta meet a changed triangle (its
old or new place): every other texel's rays meet the same triangles.
"""
from __future__ import annotations

import hashlib
import json
import os

import numpy as np

# Request fields that change no pixel: where things go, how the work is cut.
NOT_IN_DIGEST = frozenset({
    "objects", "lights", "output_dir", "create_output_dir", "overwrite", "write_images", "stats_path",
    "chunk_points", "workers", "dask", "tile", "changed_only", "apply", "save_blend", "unwrap", "resolutions",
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


def _update_value(h, v) -> None:
    """Any light's field: arrays by their bytes, dataclasses field by field."""
    import dataclasses

    if isinstance(v, np.ndarray):
        _update(h, v)
    elif dataclasses.is_dataclass(v) and not isinstance(v, type):
        h.update(type(v).__name__.encode())
        for f in dataclasses.fields(v):
            _update_value(h, getattr(v, f.name))
    elif isinstance(v, (tuple, list)):
        h.update(b"[")
        for x in v:
            _update_value(h, x)
        h.update(b"]")
    else:
        h.update(repr(v).encode())


def lights_digest(lights) -> str:
    """Every light, whatever its kind (polygons, spheres, suns), field by field."""
    h = hashlib.sha256()
    for light in lights:
        _update_value(h, light)
    return h.hexdigest()


def is_polygonal(light) -> bool:
    """A light with fixed world-space polygons (``core.light.PolygonLight``)."""
    return hasattr(light, "vertices") and hasattr(light, "faces")


_D = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1],
               [1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1], [0, 1, -1],
               [1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1]], dtype=np.float64)
KDOP_DIRECTIONS = _D / np.linalg.norm(_D, axis=1, keepdims=True)  # 13 directions: a 26-DOP


def occluders_in_reach(receiver_positions, lights, vertices, triangles) -> np.ndarray:
    """(T,) bool: the occluder triangles that may meet a shadow ray of the
    receiver (see the module note: per light, the 26-DOP of the receiver
    and the light, padded by a millionth of its size)."""
    if len(triangles) == 0:
        return np.zeros(0, dtype=bool)
    d = KDOP_DIRECTIONS
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(triangles)] @ d.T  # (T, 3, 13)
    tlo, thi = tri.min(axis=1), tri.max(axis=1)
    rec = np.asarray(receiver_positions, dtype=np.float64).reshape(-1, 3) @ d.T
    near = np.zeros(len(tlo), dtype=bool)
    for light in lights:
        if is_polygonal(light):
            pts = np.asarray(light.vertices, dtype=np.float64).reshape(-1, 3) @ d.T
            l_lo, l_hi = pts.min(axis=0), pts.max(axis=0)
        elif hasattr(light, "center") and hasattr(light, "radius"):  # a sphere: its extent along each direction
            c = np.asarray(light.center, dtype=np.float64) @ d.T
            l_lo, l_hi = c - float(light.radius), c + float(light.radius)
        else:  # a sun (its segments run to the scene's bounds) or a kind not known here: all in reach
            return np.ones(len(tlo), dtype=bool)
        lo, hi = np.minimum(rec.min(axis=0), l_lo), np.maximum(rec.max(axis=0), l_hi)
        pad = 1e-6 * max(float((hi - lo).max()), 1e-12)
        near |= np.all(thi >= lo - pad, axis=1) & np.all(tlo <= hi + pad, axis=1)
    return near


def receiver_digest(rm, lights, vertices, triangles, settings: str, lights_hex: str, extra=None) -> tuple:
    """The digests of one receiver (a ``gather.ReceiverMesh``): (its own:
    settings, lights, its geometry, ``extra`` (an atlas placement); the
    occluders in its reach). ``settings`` and ``lights_hex`` from
    ``settings_digest`` / ``lights_digest``. When only the second changes,
    only the texels whose light frusta meet a changed occluder can change."""
    h = hashlib.sha256()
    h.update(settings.encode())
    h.update(lights_hex.encode())
    h.update(rm.uv_map.encode())
    for a in (rm.positions, rm.normals, rm.uv):
        _update(h, np.asarray(a, dtype=np.float64))
    if extra is not None:
        h.update(json.dumps(extra, sort_keys=True, default=repr).encode())
    near = occluders_in_reach(rm.positions, lights, vertices, triangles)
    # The triangles themselves, in world space, in gathering order.
    occ = hashlib.sha256()
    _update(occ, np.asarray(vertices, dtype=np.float64)[np.asarray(triangles)[near]] if len(triangles) else np.zeros(0))
    return h.hexdigest(), occ.hexdigest()


def triangle_rows(vertices, triangles) -> np.ndarray:
    """(T, 9) float32 world-space corners of each occluder triangle: what a
    bake records to find, next time, the triangles that moved."""
    if len(triangles) == 0:
        return np.zeros((0, 9), dtype=np.float32)
    return np.asarray(vertices, dtype=np.float64)[np.asarray(triangles)].reshape(-1, 9).astype(np.float32)


def changed_triangles(old_rows, new_rows) -> np.ndarray:
    """(C, 3, 3) the triangles in one set and not the other (moved, added
    or removed: their old and their new places)."""
    def key(rows):
        rows = np.ascontiguousarray(rows, dtype=np.float32)
        return rows.view(np.dtype((np.void, rows.dtype.itemsize * 9))).ravel()

    old_rows = np.asarray(old_rows, dtype=np.float32).reshape(-1, 9)
    new_rows = np.asarray(new_rows, dtype=np.float32).reshape(-1, 9)
    gone = old_rows[~np.isin(key(old_rows), key(new_rows))] if len(old_rows) else old_rows
    came = new_rows[~np.isin(key(new_rows), key(old_rows))] if len(new_rows) else new_rows
    return np.concatenate([gone, came]).reshape(-1, 3, 3).astype(np.float64)


def previous_stats(path):
    """The stats JSON a previous bake wrote at ``path``, or None."""
    if not path or not os.path.isfile(path):
        return None
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def read_triangles(path):
    """The occluder rows a previous bake recorded, or None."""
    if not path or not os.path.isfile(path):
        return None
    try:
        with np.load(path) as data:
            return data["triangles"]
    except (OSError, ValueError, KeyError):
        return None


def write_triangles(path, rows) -> None:
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, triangles=rows)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def previous_digests(stats) -> dict:
    """{object name: {"digest", "files", "page"...}} recorded by a previous bake."""
    if not stats:
        return {}
    return {o["name"]: o for o in stats.get("objects", []) if "digest" in o}
