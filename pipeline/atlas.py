"""Shared lightmap atlases in a bake: receivers' maps laid out on pages
(``core/atlas_layout.py``), a page baked as one receiver, each object's
scale and offset stored on it.

A page is baked like any receiver: the triangles of the receivers on it,
their own UVs scaled and offset into the page (``page_mesh``). The
rectangles are disjoint and padded, so the rasteriser's islands and the
margin's dilation never mix two receivers.

On each object (an ID custom property, so it travels with the .blend and
needs no registered class): ``obj["penumbra_lightmap"]`` = {"page",
"scale", "offset", "atlas_size", "tile"}, and for shaders two float
vectors the Attribute node reads in Object mode,
``penumbra_lightmap_scale`` = (s, s, 1) and ``penumbra_lightmap_offset`` =
(u, v, 0), where the offset includes the page's UDIM tile (page k is tile
1001 + k, u + k % 10, v + k // 10): one tiled image holds every page, so
one material serves objects on different pages (linked duplicates, shared
materials). The third component of the scale, 1, is what tells a shader
the object has a lightmap (a missing property reads as 0).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..core import atlas_layout
from ..core.atlas_layout import AtlasError, Footprint, Placement  # noqa: F401  (re-exported for the job)

PROPERTY = "penumbra_lightmap"
SCALE_ATTRIBUTE = "penumbra_lightmap_scale"
OFFSET_ATTRIBUTE = "penumbra_lightmap_offset"
UDIM_FIRST = 1001


def tile_of(page: int) -> int:
    return UDIM_FIRST + page


def tile_shift(page: int):
    """UV shift of UDIM tile ``tile_of(page)`` from the first."""
    return float(page % 10), float(page // 10)


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def footprint(rm, density: float = 0.0, resolution: int = 0) -> Footprint:
    """The layout's view of a gathered receiver (``gather.ReceiverMesh``)."""
    p, uv = rm.positions, rm.uv
    world = 0.5 * float(np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())
    uv_area = 0.5 * float(np.abs(_cross2(uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0])).sum())
    flat = uv.reshape(-1, 2)
    return Footprint(rm.name, world, uv_area, tuple(flat.min(axis=0)), tuple(flat.max(axis=0)),
                     density=float(density), resolution=int(resolution))


def plan(receiver_meshes, size: int, density: float = 0.0, densities=None, resolutions=None) -> list:
    """Placements (in the order of ``receiver_meshes``) on ``size``² pages.
    ``densities`` / ``resolutions``: per-object overrides {name: value}."""
    densities, resolutions = densities or {}, resolutions or {}
    fps = [footprint(rm, densities.get(rm.name, 0.0), resolutions.get(rm.name, 0)) for rm in receiver_meshes]
    return atlas_layout.layout(fps, int(size), float(density))


def page_name(page: int) -> str:
    return f"atlas{page}"


def page_mesh(receiver_meshes, placements, page: int):
    """The receivers on ``page`` as one ``ReceiverMesh`` in page UVs, and
    (T,) the index into ``receiver_meshes`` of each of its triangles."""
    parts, owner = [], []
    for i, (rm, pl) in enumerate(zip(receiver_meshes, placements)):
        if pl.page != page:
            continue
        parts.append((rm, pl))
        owner.append(np.full(rm.n_triangles, i, dtype=np.int64))
    if not parts:
        raise AtlasError(f"atlas page {page} has no receivers")
    first = parts[0][0]
    uv = np.concatenate([rm.uv * pl.scale + np.asarray(pl.offset) for rm, pl in parts])
    merged = replace(
        first,
        name=page_name(page),
        uv=uv,
        positions=np.concatenate([rm.positions for rm, _ in parts]),
        normals=np.concatenate([rm.normals for rm, _ in parts]),
        polygon_index=np.concatenate([rm.polygon_index for rm, _ in parts]),
        material_index=np.concatenate([rm.material_index for rm, _ in parts]),
    )
    return merged, np.concatenate(owner)


def store(obj, placement: Placement, size: int) -> None:
    """Write the object's page, scale and offset (see the module note)."""
    du, dv = tile_shift(placement.page)
    ox, oy = placement.offset
    obj[PROPERTY] = {
        "page": int(placement.page),
        "tile": tile_of(placement.page),
        "scale": [float(placement.scale)] * 2,
        "offset": [float(ox), float(oy)],
        "atlas_size": int(size),
    }
    obj[SCALE_ATTRIBUTE] = [float(placement.scale), float(placement.scale), 1.0]
    obj[OFFSET_ATTRIBUTE] = [float(ox + du), float(oy + dv), 0.0]


def store_whole(obj, tile_index: int = 0) -> None:
    """For a receiver baked into its own image (no atlas): scale 1, offset
    0, in tile ``tile_index`` of the tiled image the hookup reads."""
    du, dv = tile_shift(tile_index)
    obj[PROPERTY] = {"page": int(tile_index), "tile": tile_of(tile_index), "scale": [1.0, 1.0],
                     "offset": [0.0, 0.0], "atlas_size": 0}
    obj[SCALE_ATTRIBUTE] = [1.0, 1.0, 1.0]
    obj[OFFSET_ATTRIBUTE] = [du, dv, 0.0]


def stored(obj):
    """(page, scale, (u, v) offset) stored on ``obj``, or None."""
    d = obj.get(PROPERTY)
    if d is None:
        return None
    return int(d["page"]), float(d["scale"][0]), (float(d["offset"][0]), float(d["offset"][1]))
